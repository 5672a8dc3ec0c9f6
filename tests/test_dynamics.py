import numpy as np
import pytest

from maryland_mj import Params, load_model
from maryland_mj.physics.dynamics import inverse_dynamics, lagrangian, mujoco_inverse_dynamics
from maryland_mj.physics.kinematics import inverse


def circle(t, radius=0.05, omega=2.0, z=0.3):
    p = np.stack([radius * np.cos(omega * t), radius * np.sin(omega * t), np.full_like(t, z)], -1)
    v = np.stack(
        [-radius * omega * np.sin(omega * t), radius * omega * np.cos(omega * t), 0 * t], -1
    )
    a = np.stack(
        [-radius * omega**2 * np.cos(omega * t), -radius * omega**2 * np.sin(omega * t), 0 * t], -1
    )
    return p, v, a


def helix(t):
    p, v, a = circle(t, radius=0.04, omega=3.0, z=0.0)
    p[:, 2] = 0.28 + 0.05 * np.sin(1.5 * t)
    v[:, 2] = 0.075 * np.cos(1.5 * t)
    a[:, 2] = -0.1125 * np.sin(1.5 * t)
    return p, v, a


def paper_segments(t):
    """The paper's three segments, each on its own time window (docs/model.md §7)."""
    ps, vs, as_ = [], [], []
    for tt in t:
        if tt <= 5:
            ps.append([0, 0, 0.35 + tt**2 / 1000])
            vs.append([0, 0, tt / 500])
            as_.append([0, 0, 1 / 500])
        elif tt <= 10:
            ps.append([0.06 * np.cos(tt), 0.06 * np.sin(tt), 0.35])
            vs.append([-0.06 * np.sin(tt), 0.06 * np.cos(tt), 0])
            as_.append([-0.06 * np.cos(tt), -0.06 * np.sin(tt), 0])
        else:
            ps.append([0, 0, 0.35 - tt**2 / 1000])
            vs.append([0, 0, -tt / 500])
            as_.append([0, 0, -1 / 500])
    return np.array(ps), np.array(vs), np.array(as_)


TRAJECTORIES = {
    "circle": circle(np.linspace(0, 3, 13)),
    "fast_circle": circle(np.linspace(0, 1, 9), radius=0.06, omega=8.0),
    "helix": helix(np.linspace(0, 4, 13)),
    "paper": paper_segments(np.linspace(0, 15, 31)),
}


@pytest.mark.parametrize("name", list(TRAJECTORIES))
def test_oracle_equals_mujoco_inverse_dynamics(model, name):
    p, v, a = TRAJECTORIES[name]
    oracle = inverse_dynamics(p, v, a)
    mj = mujoco_inverse_dynamics(model, p, v, a)
    rel = np.abs(mj - oracle).max() / np.abs(oracle).max()
    assert rel < 1e-5
    # In fact it agrees to ~1e-8: what remains is the 1e-9 kg bars and 1e-8 kg·m² axial inertias.
    assert rel < 1e-7


def test_oracle_equals_mujoco_with_custom_params():
    params = Params(a=0.22, b=0.37, m_p=0.5, i_m=1e-4, g=9.7)
    p, v, a = TRAJECTORIES["helix"]
    oracle = inverse_dynamics(p, v, a, params)
    mj = mujoco_inverse_dynamics(load_model(params), p, v, a)
    assert np.abs(mj - oracle).max() / np.abs(oracle).max() < 1e-7


def test_static_symmetric_pose_by_virtual_work():
    """Hand calculation: at p = (0, 0, z) all limbs share the platform's weight.

    Virtual work: 3 τ_p δθ = (m_p + 3 m_b) g δz gives τ_p = M g / (3 dθ/dz), plus the
    input link's and the knee masses' own gravity torque (m_a/2 + m_b) g a cos θ.
    """
    params = Params()
    z = 0.3
    tau = inverse_dynamics(np.array([0, 0, z]), np.zeros(3), np.zeros(3))
    assert tau[0] == pytest.approx(tau[1], rel=1e-13) and tau[1] == pytest.approx(tau[2], rel=1e-13)
    eps = 1e-6
    dtheta_dz = (inverse(np.array([0, 0, z + eps]))[0] - inverse(np.array([0, 0, z - eps]))[0]) / (
        2 * eps
    )
    theta = inverse(np.array([0, 0, z]))[0]
    hand = params.moving_mass * params.g / (3 * dtheta_dz) + (
        params.m_a / 2 + params.m_b
    ) * params.g * params.a * np.cos(theta)
    assert tau[0] == pytest.approx(hand, rel=1e-8)


def test_multipliers_balance_platform():
    params = Params()
    p, v, a = TRAJECTORIES["helix"]
    res = lagrangian(p, v, a)
    assert res.multipliers.shape == p.shape
    # Power balance: Σ τ θ̇ = d/dt(kinetic + potential energy) along the motion.
    power = np.sum(res.torque * res.theta_dot, axis=-1)
    dke = params.moving_mass * np.sum(v * a, -1) + params.input_inertia * np.sum(
        res.theta_dot * res.theta_ddot, -1
    )
    dpe = params.moving_mass * params.g * v[:, 2] + (
        params.m_a / 2 + params.m_b
    ) * params.g * params.a * np.sum(np.cos(res.theta) * res.theta_dot, -1)
    np.testing.assert_allclose(power, dke + dpe, rtol=1e-10, atol=1e-12)


def test_realistic_variants_differ_by_measured_amount(model):
    p, v, a = TRAJECTORIES["fast_circle"]
    oracle = inverse_dynamics(p, v, a)
    uni = mujoco_inverse_dynamics(load_model(variant="uniform"), p, v, a)
    heavy = mujoco_inverse_dynamics(load_model(variant="massive_bars"), p, v, a)
    # Uniform rods: only the rods' rotary inertia changes (b²/12 vs b²/4): a dynamic,
    # sub-percent effect. Massive bars (3 x 20 g on the knees and the platform): ~+20 %.
    d_uni = np.abs(uni - oracle).max() / np.abs(oracle).max()
    d_heavy = np.abs(heavy - oracle).max() / np.abs(oracle).max()
    assert 1e-4 < d_uni < 0.05
    assert 0.1 < d_heavy < 0.4
    # A static pose: uniform rods change nothing (same mass and centre of mass).
    static = [np.array([0.02, 0.01, 0.3]), np.zeros(3), np.zeros(3)]
    np.testing.assert_allclose(
        mujoco_inverse_dynamics(load_model(variant="uniform"), *static),
        inverse_dynamics(*static),
        rtol=1e-7,
    )


@pytest.mark.parametrize("pose", [None, (0.02, -0.01, 0.33)])
def test_the_design_model_is_the_oracles_and_mujocos_plant(pose):
    """`design_model` against two references: gravity at rest is the oracle's load torque
    and MuJoCo's inverse dynamics; the linear model's input block is (Kt/Ra) M⁻¹."""
    from maryland_mj.physics.linearize import design_model

    params = Params()
    model = design_model(pose, params)
    p = model.pose[None]
    rest = np.zeros((1, 3))
    np.testing.assert_allclose(model.gravity, inverse_dynamics(p, rest, rest, params)[0], rtol=1e-9)
    mj = mujoco_inverse_dynamics(load_model(params), p, rest, rest)[0]
    np.testing.assert_allclose(model.gravity, mj, rtol=1e-5)
    motor = params.motor
    b = np.asarray(model.linear.B)[3:]
    np.testing.assert_allclose(b, motor.kt / motor.ra * np.linalg.inv(model.inertia), rtol=1e-9)
    np.testing.assert_allclose(model.b0, motor.kt / (motor.ra * np.diag(model.inertia)))
    np.testing.assert_allclose(model.holding_voltage, motor.ra / motor.kt * model.gravity)
    assert sum(z.real > 0 for z in model.linear.poles()) == 3  # gravity: unstable when held


def test_the_plant_command_prints_and_writes_it(tmp_path, capsys, bad_input):
    import json

    from maryland_mj import cli

    out = tmp_path / "plant.json"
    assert cli.main(["plant", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert np.allclose(doc["b0_rad_s2_per_v"], 3.13, atol=0.01)
    assert np.array(doc["linear"]["A"]).shape == (6, 6) and "b0 = Kt/(Ra M_ii)" in (
        capsys.readouterr().out
    )
    bad_input(capsys, ["plant", "--pose", "0,0"], "--pose must be three numbers x,y,z in m")
    bad_input(capsys, ["plant", "--pose", "0,0,2"], "")  # outside the workspace: one line
