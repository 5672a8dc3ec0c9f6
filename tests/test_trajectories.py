import numpy as np
import pytest

from maryland_mj import Params
from maryland_mj.physics.trajectories import (
    TRAJECTORIES,
    Circle,
    Hold,
    PaperTrajectory,
    check_reachable,
    get_trajectory,
    joint_reference,
)


def test_paper_trajectory_values_and_jumps():
    traj = PaperTrajectory()
    p, v, a = traj(np.array([0.0, 5.0, 5.0 + 1e-12, 7.0, 10.0, 10.0 + 1e-12, 15.0]))
    np.testing.assert_allclose(p[0], [0, 0, 0.35])
    np.testing.assert_allclose(p[1], [0, 0, 0.375])
    np.testing.assert_allclose(p[2], [0.06 * np.cos(5), 0.06 * np.sin(5), 0.35], atol=1e-12)
    np.testing.assert_allclose(p[3], [0.06 * np.cos(7), 0.06 * np.sin(7), 0.35])
    np.testing.assert_allclose(p[5], [0, 0, 0.25], atol=1e-12)
    np.testing.assert_allclose(p[6], [0, 0, 0.125])
    np.testing.assert_allclose(v[0], 0.0)  # starts at rest
    np.testing.assert_allclose(a[0], [0, 0, 0.002])
    assert np.linalg.norm(p[2] - p[1]) == pytest.approx(0.0654, abs=1e-3)
    assert np.linalg.norm(p[5] - p[4]) == pytest.approx(0.1166, abs=1e-3)
    assert traj.switch_times == (5.0, 10.0) and traj.duration == 15.0


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
def test_derivatives_match_finite_differences(name):
    traj = get_trajectory(name)
    t = np.linspace(0.05, traj.duration - 0.05, 97)
    t = t[np.all(np.abs(t[:, None] - np.array(traj.switch_times or [-1.0])) > 1e-3, axis=1)]
    h = 1e-5
    p_hi, v_hi, _ = traj(t + h)
    p_lo, v_lo, _ = traj(t - h)
    _, v, a = traj(t)
    np.testing.assert_allclose((p_hi - p_lo) / (2 * h), v, atol=1e-8)
    # 1e-5: at a minimum-jerk segment boundary the jerk jumps, and the FD sees jerk·h.
    np.testing.assert_allclose((v_hi - v_lo) / (2 * h), a, atol=1e-5)


# Every trajectory but the paper's is smooth (TRAJECTORIES' docstring): a new one is tested.
@pytest.mark.parametrize("name", sorted(set(TRAJECTORIES) - {"paper"}))
def test_smooth_trajectories_start_at_rest_and_are_continuous(name):
    traj = get_trajectory(name)
    _, v, a = traj(np.array([0.0]))
    np.testing.assert_allclose(v, 0.0, atol=1e-15)
    np.testing.assert_allclose(a, 0.0, atol=1e-15)
    t = np.linspace(0, traj.duration, 20001)
    p, v, _ = traj(t)
    assert np.abs(np.diff(p, axis=0)).max() < 2 * np.abs(v).max() * (t[1] - t[0]) + 1e-12
    check_reachable(traj, t)


def test_joint_reference_shapes():
    th, thd, thdd = joint_reference(PaperTrajectory(), np.linspace(0, 15, 11))
    assert th.shape == thd.shape == thdd.shape == (11, 3)


def test_unreachable_trajectory_names_time_and_point():
    wide = Circle(radius=0.5, duration=3.0)
    with pytest.raises(
        ValueError, match=r"leaves the workspace at t=0\.\d+ s: platform position p="
    ):
        check_reachable(wide, np.linspace(0, 3, 301))
    with pytest.raises(ValueError, match="unknown trajectory 'spiral'"):
        get_trajectory("spiral")
    with pytest.raises(ValueError, match=r"t=0\.0000 s"):
        check_reachable(Hold(point=(0, 0, 0.7)), np.linspace(0, 1, 5), Params())
