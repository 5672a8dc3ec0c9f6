import mujoco
import numpy as np
import pytest

from maryland_mj import Params, kinematics, state_from_platform
from maryland_mj.physics.dynamics import closure_jacobian
from maryland_mj.physics.kinematics import forward, inverse, jacobian, limb_state


def paper_workspace(n=9):
    """Points covering the paper trajectory's workspace (docs/model.md §7) with margin.

    The circle (|xy| = 0.06 m) runs at z = 0.35 m; the vertical segments span
    z = 0.125..0.375 m on the axis. Grid: |x|, |y| <= 0.07 m for z in 0.25..0.39 m,
    |x|, |y| <= 0.005 m down to z = 0.12 m (the workspace narrows there: at z = 0.125 m
    it ends about 0.014 m off the axis).
    """
    x = np.linspace(-0.07, 0.07, n)
    upper = np.stack(np.meshgrid(x, x, np.linspace(0.25, 0.39, n), indexing="ij"), -1)
    x = np.linspace(-0.005, 0.005, n)
    lower = np.stack(np.meshgrid(x, x, np.linspace(0.12, 0.25, n), indexing="ij"), -1)
    return np.concatenate([upper.reshape(-1, 3), lower.reshape(-1, 3)])


def test_fk_inverts_ik_over_workspace():
    p = paper_workspace()
    err = np.abs(forward(inverse(p)) - p).max()
    assert err < 1e-12


def test_ik_home_matches_closed_form():
    # Symmetric pose: c = (r - h, 0, z) in every limb frame.
    params = Params()
    theta = inverse(np.array([0.0, 0.0, 0.35]))
    cx, cz = params.r - params.h, 0.35
    k = (cx**2 + cz**2 + params.a**2 - params.b**2) / (2 * params.a)
    expected = np.arctan2(cz, cx) - np.arccos(k / np.hypot(cx, cz))
    np.testing.assert_allclose(theta, expected, atol=1e-15)
    # Elbow outward: the knee lies radially outside A_i.
    assert np.all(np.cos(theta) > 0)


def test_paper_trajectory_angle_range():
    t = np.linspace(0, 15, 3001)
    z = np.where(t <= 5, 0.35 + t**2 / 1000, np.where(t <= 10, 0.35, 0.35 - t**2 / 1000))
    xy = np.where((t > 5) & (t <= 10), 0.06, 0.0)
    p = np.stack([xy * np.cos(t), xy * np.sin(t), z], axis=-1)
    theta = np.rad2deg(inverse(p))
    assert -26 < theta.min() < -22 and 48 < theta.max() < 52  # docs/model.md §2: -24.0..49.8 deg


def test_vectorised_shapes():
    p = paper_workspace(3).reshape(6, 9, 3)
    assert inverse(p).shape == (6, 9, 3)
    assert forward(inverse(p)).shape == (6, 9, 3)
    assert jacobian(p).shape == (6, 9, 3, 3)


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    p = np.array([0.02, -0.03, 0.3])
    jac = jacobian(p)
    eps = 1e-6
    fd = np.stack(
        [(inverse(p + eps * e) - inverse(p - eps * e)) / (2 * eps) for e in np.eye(3)], -1
    )
    np.testing.assert_allclose(jac, fd, rtol=1e-7, atol=1e-7)
    v = rng.normal(size=3)
    np.testing.assert_allclose(limb_state(p, v).theta_dot, jac @ v, rtol=1e-12)


def test_theta_ddot_matches_finite_differences():
    # Along p(t) = p0 + v t + a t²/2, θ̈ = d²θ/dt² at t = 0.
    p0, v, a = np.array([0.02, -0.03, 0.3]), np.array([0.1, 0.05, -0.2]), np.array([0.4, -1.0, 0.3])
    dt = 1e-4
    th = [inverse(p0 + v * t + a * t**2 / 2) for t in (-dt, 0.0, dt)]
    fd = (th[0] - 2 * th[1] + th[2]) / dt**2
    np.testing.assert_allclose(limb_state(p0, v, a).theta_ddot, fd, rtol=1e-5, atol=1e-5)


def test_unreachable_pose_names_point_and_limb():
    with pytest.raises(ValueError, match=r"p=\(0\.7, 0, 0\.35\) m is unreachable by limb 1"):
        inverse(np.array([0.7, 0.0, 0.35]))
    p = np.array([[0, 0, 0.35], [0, 0, 0.35], [0, -0.4, 0.2]])
    with pytest.raises(ValueError, match=r"\(sample \(2,\)\) is unreachable by limb"):
        inverse(p)


def test_model_sites_equal_analytical_points(model):
    params = Params()
    data = mujoco.MjData(model)
    rot = kinematics.limb_rotations()
    for p in paper_workspace(4):
        qpos, _, _ = state_from_platform(model, p)
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        theta = inverse(p)
        knees = kinematics.knee_positions(theta)
        for i in range(3):
            np.testing.assert_allclose(
                data.site(f"limb{i + 1}_knee_site").xpos, knees[i], atol=1e-9
            )
            y = rot[i][:, 1]
            c = p + params.r * rot[i][:, 0]
            for side, s in (("a", 1), ("b", -1)):
                np.testing.assert_allclose(
                    data.site(f"limb{i + 1}_platform_{side}_site").xpos,
                    c + s * params.w * y,
                    atol=1e-9,
                )
                np.testing.assert_allclose(
                    data.site(f"limb{i + 1}_rod_{side}_tip_site").xpos,
                    c + s * params.w * y,
                    atol=1e-9,
                )


def test_state_from_platform_closes_every_loop(model):
    data = mujoco.MjData(model)
    p, v, a = (
        np.array([0.03, -0.02, 0.3]),
        np.array([0.05, 0.02, -0.03]),
        np.array([0.3, -0.2, 0.5]),
    )
    qpos, qvel, qacc = state_from_platform(model, p, v, a)
    data.qpos[:], data.qvel[:] = qpos, qvel
    mujoco.mj_forward(model, data)
    jac = closure_jacobian(model, data)
    jac_dot = np.zeros_like(jac)
    tmp1, tmp2 = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    for k in range(model.neq):
        s1, s2 = model.eq_obj1id[k], model.eq_obj2id[k]
        mujoco.mj_jacDot(model, data, tmp1, None, data.site_xpos[s1], model.site_bodyid[s1])
        mujoco.mj_jacDot(model, data, tmp2, None, data.site_xpos[s2], model.site_bodyid[s2])
        jac_dot[3 * k : 3 * k + 3] = tmp1 - tmp2
    residual = data.site_xpos[model.eq_obj1id] - data.site_xpos[model.eq_obj2id]
    assert np.abs(residual).max() < 1e-12
    assert np.abs(jac @ qvel).max() < 1e-12
    assert np.abs(jac_dot @ qvel).max() > 1e-3  # the test has teeth: J̇·q̇ is not small
    assert np.abs(jac @ qacc + jac_dot @ qvel).max() < 1e-12
    # 18 closure equations, rank 15: the mechanism keeps exactly 3 DOF.
    assert np.linalg.matrix_rank(jac) == model.nv - 3
