from concurrent.futures import ProcessPoolExecutor

import control
import numpy as np
import pytest

from maryland_mj import MotorParams
from maryland_mj.bench.registry import build_controller
from maryland_mj.controllers.design import (
    bode_ideal_loop,
    first_order_motor,
    fopid_frequency_response,
    loop_margins,
    motor_transfer_function,
)
from maryland_mj.experiments.optimizers import pattern_search
from maryland_mj.physics.linearize import closed_loop_spectral_radius, linearize_home

M = MotorParams()


def test_motor_transfer_functions_at_test_frequencies():
    g22, g23 = motor_transfer_function(M), motor_transfer_function(M, inductance=False)
    for w in (0.1, 1.0, 10.0, 100.0):
        s = 1j * w
        exact22 = M.kt / (s * ((M.la * s + M.ra) * (M.jm * s + M.bm) + M.kv * M.kt))
        exact23 = M.kt / (s * (M.ra * (M.jm * s + M.bm) + M.kv * M.kt))
        np.testing.assert_allclose(g22(s), exact22, rtol=1e-12)
        np.testing.assert_allclose(g23(s), exact23, rtol=1e-12)
    # The inductance matters only near its corner Ra/La = 174 rad/s.
    assert abs(g22(10j) / g23(10j) - 1) < 0.06
    assert abs(g22(300j) / g23(300j) - 1) > 0.5


def test_first_order_motor_from_constants_vs_printed_eq24():
    k_m, tau = first_order_motor(M)
    assert k_m == pytest.approx(0.8024, abs=1e-4)
    assert tau == pytest.approx(0.0513, abs=1e-4)
    # The paper prints (24) G = 1.2325/(s(0.0407 s + 1)): not what its constants give.
    assert abs(k_m - 1.2325) > 0.4 and abs(tau - 0.0407) > 0.01


def test_bode_ideal_loop_reproduces_printed_ki_not_kd():
    gains = bode_ideal_loop(1.2325, 0.0407, 45)
    assert gains["ki"] == pytest.approx(0.8114, abs=1e-4)  # as printed in (28)
    assert gains["kd"] == pytest.approx(0.0330, abs=1e-4)  # printed: 0.0502
    assert gains["lam"] == pytest.approx(0.5) and gains["mu"] == pytest.approx(0.5)
    # 0.0502 is τ·K_M (0.0407 × 1.2325), not τ/K_M.
    assert 0.0407 * 1.2325 == pytest.approx(0.0502, abs=1e-4)
    with pytest.raises(ValueError, match="phase margin"):
        bode_ideal_loop(1.0, 0.1, 95)


@pytest.mark.parametrize("pm", [30.0, 45.0, 60.0])
def test_designed_loop_has_requested_phase_margin(pm):
    k_m, tau = first_order_motor(M)
    gains = bode_ideal_loop(k_m, tau, pm)
    margins = loop_margins(gains, motor_transfer_function(M, inductance=False))
    assert margins["phase_margin_deg"] == pytest.approx(pm, abs=0.5)
    assert margins["crossover_rad_s"] == pytest.approx(1.0, rel=1e-3)  # k1 = 1/K_M sets ω_c = 1
    # With the inductance of eq. (22) the margin barely moves (it acts near 174 rad/s).
    full = loop_margins(gains, motor_transfer_function(M))
    assert full["phase_margin_deg"] == pytest.approx(pm, abs=0.5)


def test_fractional_response_is_exact():
    w = np.array([0.5, 2.0])
    c = fopid_frequency_response(w, 0.0, 0.0, 1.0, 1.0, 0.5)
    np.testing.assert_allclose(c, np.sqrt(w) * np.exp(1j * np.pi / 4), rtol=1e-14)


def test_mujoco_linearisation_is_unstable_open_loop_and_stiff_pid_stabilises_it():
    plant = linearize_home()
    assert plant.dt == 0.0005 and plant.ninputs == 3 and plant.noutputs == 6
    # Gravity on the folded mechanism is a negative stiffness: held voltage does not hold it.
    assert np.abs(np.linalg.eigvals(plant.A)).max() > 1.0
    # The joint-1 response near the motor's bandwidth carries the extra load inertia.
    g = control.frequency_response(plant[0, 0], [10.0]).complex.reshape(-1)[0]
    assert (
        0.2 * abs(motor_transfer_function(M)(10j)) < abs(g) < abs(motor_transfer_function(M)(10j))
    )
    assert closed_loop_spectral_radius(build_controller("stiff_pid")) < 1.0
    assert closed_loop_spectral_radius(build_controller("pid")) > 1.0
    assert closed_loop_spectral_radius(build_controller("fopid")) > 1.0


def sphere(x):
    return float(np.sum((x - np.array([0.3, -0.7, 1.2])) ** 2))


def booth(x):
    return float((x[0] + 2 * x[1] - 7) ** 2 + (2 * x[0] + x[1] - 5) ** 2)


@pytest.mark.parametrize(
    ("fun", "x0", "bounds", "xmin", "budget", "tol"),
    [
        (sphere, [0.0, 0.0, 0.0], [(-2, 2)] * 3, [0.3, -0.7, 1.2], 300, 0.01),
        (booth, [-5.0, 5.0], [(-10, 10)] * 2, [1.0, 3.0], 400, 0.02),
        (sphere, [0.0, 0.0, 0.0], [(-2, 0.1), (-2, 2), (-2, 2)], [0.1, -0.7, 1.2], 300, 0.02),
    ],
)
def test_pattern_search_finds_known_minima_inside_bounds(fun, x0, bounds, xmin, budget, tol):
    res = pattern_search(fun, x0, bounds, max_evaluations=budget, mesh_tol=1e-4)
    assert res.evaluations <= budget
    np.testing.assert_allclose(res.x, xmin, atol=tol)
    lo, hi = np.array(bounds).T
    for x, _ in res.history:
        assert np.all(x >= lo - 1e-12) and np.all(x <= hi + 1e-12)


def test_pattern_search_is_deterministic_and_parallel_invariant():
    a = pattern_search(booth, [-5.0, 5.0], [(-10, 10)] * 2, max_evaluations=120)
    with ProcessPoolExecutor(2) as pool:
        b = pattern_search(booth, [-5.0, 5.0], [(-10, 10)] * 2, max_evaluations=120, map=pool.map)
    np.testing.assert_array_equal(a.x, b.x)
    assert [f for _, f in a.history] == [f for _, f in b.history]
    assert "mesh size" in a.reason and a.evaluations < 120
    c = pattern_search(booth, [-5.0, 5.0], [(-10, 10)] * 2, max_evaluations=30)
    assert c.evaluations == 30 and "budget" in c.reason


def test_pattern_search_treats_failures_as_infinite():
    def bad(x):
        return float("nan") if x[0] > 0.5 else float((x[0] - 1) ** 2)

    res = pattern_search(bad, [0.0], [(-1, 1)], max_evaluations=100)
    assert res.x[0] <= 0.5 and np.isfinite(res.fun)


def test_controllers_never_import_mujoco():
    import subprocess
    import sys

    code = (
        "import sys, types; "
        "from maryland_mj import controllers; "
        "import maryland_mj.controllers.design, maryland_mj.controllers.fractional; "
        "m = types.SimpleNamespace(ra=1.4, la=0.00805, kt=0.095, kv=0.095, jm=0.00434, "
        "bm=0.07812); controllers.design.first_order_motor(m); "
        "assert 'mujoco' not in sys.modules, 'controllers imported mujoco'; "
        "assert not [n for n in sys.modules if n.startswith('maryland_mj') "
        "and n != 'maryland_mj' and not n.startswith('maryland_mj.controllers')], "
        "'controllers imported maryland_mj'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
