"""The Gymnasium environment: Gymnasium's own checks, determinism, and the runner's physics
bit for bit (one code path with `simulate`)."""

import json
import os
import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import maryland_mj.env as menv
from maryland_mj import cli, simulate
from maryland_mj.bench.metrics import compute_metrics
from maryland_mj.controllers import PID, PolicyController
from maryland_mj.controllers.policy import observation_vector
from maryland_mj.physics.params import Params
from maryland_mj.physics.trajectories import get_trajectory

STIFF = {"kp": 300.0, "ki": 3000.0, "kd": 10.0, "error": "position"}


def drive(env, controller):
    """Run an episode with `controller` acting on env.unwrapped.observation."""
    u = env.unwrapped
    controller.reset(u.settings.control_period, u.v_max)
    steps, rewards = 0, []
    while True:
        _, reward, terminated, truncated, info = env.step(controller.update(u.observation))
        steps += 1
        rewards.append(reward)
        if terminated or truncated:
            return steps, rewards, terminated, info


def test_gymnasium_env_checker_passes():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # advice on the box's range, not failures
        check_env(menv.MarylandTrackingEnv("random", duration=0.1, conditions=None))
        check_env(menv.MarylandTrackingEnv("hold", duration=0.1, normalize=True))


def test_make_by_id_after_import():
    env = gymnasium.make("maryland_mj/MarylandTracking-v0", trajectory="hold", duration=0.05)
    obs, info = env.reset(seed=3)
    assert obs.shape == (21,) and info["samples"] == 1
    assert env.observation_space.contains(obs)
    assert env.action_space.high.tolist() == [36.0, 36.0, 36.0]


@pytest.mark.parametrize("plant", ["mujoco", "decoupled"])
def test_a_pid_through_the_env_is_simulate_bit_for_bit(plant):
    weights = {"platform_weight": 0.0, "angle_weight": 1e4, "torque_weight": 1.0}
    env = gymnasium.make(menv.ENV_ID, trajectory="paper", duration=6.0, plant=plant, **weights)
    env.reset(seed=0)
    steps, rewards, terminated, info = drive(env, PID(**STIFF))
    ref = simulate(PID(**STIFF), "paper", duration=6.0, plant=plant)
    got = env.unwrapped.result()
    assert steps == ref.t.size and not terminated
    for name in ("theta", "omega", "current", "voltage", "torque", "platform"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)
    assert compute_metrics(got) == compute_metrics(ref) == info["metrics"]
    # The rewards are the per-sample SSE terms: they add up to the metrics (weights 1e4, 1).
    m = info["metrics"]
    total = -(1e4 * sum(m["sse_angle"]) + sum(m["sse_torque"]))
    e0 = 1e4 * np.sum((ref.theta_des[0] - ref.theta[0]) ** 2)
    e0 += np.sum((ref.torque_des[0] - ref.torque[0]) ** 2)
    assert sum(rewards) == pytest.approx(total + e0, rel=1e-12)  # sample 0 earns no reward
    assert rewards[-1] == 0.0
    np.testing.assert_allclose(info["sse_angle"], m["sse_angle"], rtol=1e-12)


@pytest.mark.parametrize("plant", ["mujoco", "decoupled"])
def test_the_default_reward_is_the_platform_error_the_suite_scores(plant):
    env = gymnasium.make(menv.ENV_ID, trajectory="circle", duration=2.0, plant=plant)
    env.reset(seed=0)
    steps, rewards, _, info = drive(env, PID(**STIFF))
    result = env.unwrapped.result()
    error_mm = 1e3 * np.linalg.norm(result.platform - result.platform_des, axis=1)
    # the rewards are the per-sample squares (sample 0 earns none), summing to -N RMS^2
    assert sum(rewards) == pytest.approx(-np.sum(error_mm[1:] ** 2), rel=1e-12)
    rms_mm = 1e3 * info["metrics"]["platform_rms_error_m"]
    assert info["sse_platform_mm2"] == pytest.approx(steps * rms_mm**2, rel=1e-12)
    assert -rewards[0] == pytest.approx(error_mm[1] ** 2, rel=1e-12)  # step 1: sample 1


def test_same_seed_same_episode_and_other_seed_another():
    def episode(seed):
        env = menv.MarylandTrackingEnv("random", duration=0.3, conditions=None)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for _ in range(50):
            out.append(env.step(np.full(3, 5.0))[0])
        return np.array(out), env._loop.trajectory.waypoints

    a, wa = episode(7)
    b, wb = episode(7)
    c, wc = episode(8)
    assert not np.array_equal(a, c)
    np.testing.assert_array_equal(a, b)
    assert wa == wb and wa != wc


def test_vector_envs_keep_their_own_motor_callbacks():
    fns = [
        lambda: gymnasium.make(menv.ENV_ID, trajectory="helix", duration=0.5),
        lambda: gymnasium.make(menv.ENV_ID, trajectory="circle", duration=0.5),
    ]
    envs = gymnasium.vector.SyncVectorEnv(fns)
    envs.reset(seed=1)
    controllers = [PID(**STIFF), PID(**STIFF)]
    for c in controllers:
        c.reset(0.001, 36.0)
    singles = [e.unwrapped for e in envs.envs]
    for _ in range(501):
        actions = np.stack(
            [c.update(u.observation) for c, u in zip(controllers, singles, strict=True)]
        )
        _, _, terminated, truncated, _ = envs.step(actions)
        assert not terminated.any()
    assert truncated.all()
    for u, trajectory in zip(singles, ("helix", "circle"), strict=True):
        ref = simulate(PID(**STIFF), trajectory, duration=0.5)
        np.testing.assert_array_equal(u._loop.voltage, ref.voltage)
        np.testing.assert_array_equal(u._loop.plant.current, ref.current)


def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown trajectory 'moon'"):
        menv.MarylandTrackingEnv("moon")
    with pytest.raises(ValueError, match="unknown plant 'steam'"):
        menv.MarylandTrackingEnv("hold", plant="steam")
    env = menv.MarylandTrackingEnv("hold", duration=0.05)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be finite"):
        env.step([0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match=r"action must have shape \(3,\)"):
        env.step([1.0, 2.0])
    with pytest.raises(RuntimeError, match="call reset"):
        menv.MarylandTrackingEnv("hold").step(np.zeros(3))


def test_actions_outside_the_box_are_clipped_as_the_runner_clips():
    env = menv.MarylandTrackingEnv("hold", duration=0.01)
    env.reset(seed=0)
    env.step([100.0, -100.0, 3.0])
    np.testing.assert_array_equal(env._loop.voltage[0], [36.0, -36.0, 3.0])
    normalized = menv.MarylandTrackingEnv("hold", duration=0.01, normalize=True)
    normalized.reset(seed=0)
    normalized.step([2.0, -0.5, 0.0])
    np.testing.assert_array_equal(normalized._loop.voltage[0], [36.0, -18.0, 0.0])


def test_divergence_terminates_the_episode():
    from maryland_mj import Params

    params = Params().replace(motor={"v_max": 1e7})
    env = menv.MarylandTrackingEnv("hold", params=params, duration=0.5)
    env.reset(seed=0)
    for _ in range(500):
        *_, terminated, truncated, info = env.step(np.full(3, 1e7))
        if terminated:
            break
    assert terminated and not truncated and "diverged" in info["diverged"]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3))


def test_policy_controller_reads_the_env_observation():
    env = menv.MarylandTrackingEnv("helix", duration=0.2, normalize=True)
    obs, _ = env.reset(seed=0)
    seen = []
    policy = PolicyController(lambda x: seen.append(x) or np.zeros(3), normalize=True)
    policy.reset(0.001, 36.0)
    policy.update(env.unwrapped.observation)
    np.testing.assert_array_equal(seen[0], obs)
    assert observation_vector(env.unwrapped.observation, feedforward=False).shape == (15,)


POLICY = """
import numpy as np
from maryland_mj.controllers import PolicyController

class Policy(PolicyController):
    '''A position PD with feed-forward, written as a policy on the flat observation.'''

    def __init__(self, kp=300.0, kd=3.0):
        def act(x):
            theta, omega, theta_des, omega_des = x[0:3], x[3:6], x[6:9], x[9:12]
            return kp * (theta_des - theta) + kd * (omega_des - omega) + x[18:21]

        super().__init__(act)
"""


def test_a_policy_is_scored_by_compare(tmp_path):
    path = tmp_path / "mypolicy.py"
    path.write_text(POLICY)
    out = tmp_path / "out"
    rc = cli.main(
        [
            "compare",
            "--controllers",
            f"pid,{path}:Policy",
            "--trajectory",
            "circle",
            "--duration",
            "2",
            "--out",
            str(out),
            "--quiet",
            "--no-figures",
        ]
    )
    assert rc == 0
    runs = {r["name"]: r for r in json.loads((out / "metrics.json").read_text())["runs"]}
    tracked = runs["circle_Policy_mujoco"]["metrics"]
    assert max(tracked["max_abs_angle_error"]) < 0.05


RENDER = """
import numpy as np
import maryland_mj.env as menv
env = menv.MarylandTrackingEnv("hold", duration=0.05, render_mode="rgb_array", width=96, height=64)
env.reset(seed=0)
frame = env.render()
assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8
assert frame.std() > 5, frame.std()
print("rendered")
"""


def test_render_rgb_array_where_opengl_is_available():
    for backend in ("egl", "osmesa"):
        proc = subprocess.run(
            [sys.executable, "-c", RENDER],
            env={**os.environ, "MUJOCO_GL": backend},
            capture_output=True,
            text=True,
            timeout=120,
        )
        if proc.returncode == 0:
            assert "rendered" in proc.stdout
            return
    pytest.skip(f"no OpenGL backend (MUJOCO_GL=egl or osmesa) here: {proc.stderr[-200:]}")


CHECK_MADE = """
import gymnasium
from gymnasium.utils.env_checker import check_env
import maryland_mj.env
check_env(gymnasium.make("maryland_mj/MarylandTracking-v0", duration=2.0))
print("checked")
"""

RENDER_TWICE = """
import maryland_mj.env as menv
env = menv.MarylandTrackingEnv("hold", duration=0.05, render_mode="rgb_array")
env.reset(seed=0)
for _ in range(2):
    try:
        env.render()
    except RuntimeError as exc:
        print(exc)
"""


def test_the_made_environment_passes_gymnasiums_checker_without_a_screen():
    """Gymnasium's checker renders a made environment in each of its render modes."""
    screenless = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "MUJOCO_GL")}
    proc = subprocess.run(
        [sys.executable, "-c", CHECK_MADE],
        env=screenless,
        capture_output=True,
        text=True,
        timeout=300,
    )
    if proc.returncode != 0 and "cannot render: MuJoCo found no OpenGL context" in proc.stderr:
        pytest.skip("no EGL on this machine (Debian: libegl-mesa0)")
    assert proc.returncode == 0 and "checked" in proc.stdout, proc.stderr[-2000:]


def test_rendering_without_opengl_fails_cleanly_twice():
    broken = {**os.environ, "MUJOCO_GL": "osmesa"}  # no OSMesa here: no context
    proc = subprocess.run(
        [sys.executable, "-c", RENDER_TWICE],
        env=broken,
        capture_output=True,
        text=True,
        timeout=120,
    )
    if "Traceback" not in proc.stderr and proc.stdout.count("cannot render") == 0:
        pytest.skip("OSMesa renders on this machine: no failure to check")
    assert proc.returncode == 0, proc.stderr[-2000:]  # not 134: MuJoCo did not abort
    assert proc.stdout.count("cannot render: MuJoCo found no OpenGL context") == 2


def test_the_env_forwards_disturbances_sensors_and_integrator_bit_for_bit():
    rig = {
        "integrator": "RK4",
        "disturbances": [
            {"kind": "motor_torque", "shape": "step", "time": 0.2, "value": [0.1, 0.0, 0.0]},
            {"kind": "platform_force", "shape": "impulse", "time": 0.4, "value": [0, 0, 0.05]},
        ],
        "sensors": {"encoder_counts": 4096, "delay": 0.002, "pwm_bits": 10},
    }
    env = gymnasium.make(menv.ENV_ID, trajectory="hold", duration=0.6, **rig)
    env.reset(seed=0)
    drive(env, PID(**STIFF))
    ref = simulate(PID(**STIFF), "hold", duration=0.6, **rig)
    got = env.unwrapped.result()
    for name in ("theta", "omega", "current", "voltage", "closure_violation"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)
    assert got.integrator == ref.integrator == "RK4"
    with pytest.raises(ValueError, match="outside the run"):
        menv.MarylandTrackingEnv("hold", duration=0.1, disturbances=rig["disturbances"])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"normalize": "no"}, "normalize must be True or False, got 'no'"),
        ({"feedforward": 1}, "feedforward must be True or False, got 1"),
        ({"angle_weight": float("inf")}, "angle_weight must be a finite number >= 0"),
        ({"torque_weight": -1.0}, "torque_weight must be a finite number >= 0"),
        ({"width": 0}, "width must be an integer >= 1, got 0"),
        ({"height": 2.5}, "height must be an integer >= 1, got 2.5"),
    ],
)
def test_env_settings_are_typed(kwargs, message):
    """Strings do not switch flags on; weights and image sizes are checked."""
    with pytest.raises(ValueError, match=message):
        gymnasium.make("maryland_mj/MarylandTracking-v0", **kwargs)


def test_policy_controller_flags_are_typed():
    with pytest.raises(ValueError, match="PolicyController feedforward must be True or False"):
        PolicyController(lambda x: np.zeros(3), feedforward="False")


def test_random_episodes_check_rig_times_against_their_own_length():
    # A random episode lasts 10 s (not minjerk's 8 s): a load at 9.2 s is inside every one.
    late = {"kind": "platform_force", "shape": "impulse", "time": 9.2, "value": [0, 0, 0.01]}
    env = menv.MarylandTrackingEnv("random", disturbances=[late], duration=None)
    env.reset(seed=3)
    assert env._loop is not None
    with pytest.raises(ValueError, match=r"time 10.2 s is outside the run \[0, 10\) s"):
        menv.MarylandTrackingEnv("random", disturbances=[{**late, "time": 10.2}])


def test_episodes_draw_the_training_conditions_never_a_test_or_validation_task():
    from maryland_mj.bench.suite import available_suites, load_suite

    suite = load_suite(menv.TRAIN_SPLIT, check_reachable=False)
    env = menv.MarylandTrackingEnv("random", conditions=menv.TRAIN_SPLIT, duration=3.5)
    seen = {}
    for seed in range(24):
        _, info = env.reset(seed=seed)
        loop = env.unwrapped._loop
        seen.setdefault(info["condition"], loop.settings)
        held_out = [
            get_trajectory(t.trajectory).waypoints
            for name in available_suites()
            if load_suite(name, check_reachable=False).split != "train"
            for t in load_suite(name, check_reachable=False).tasks
            if t.trajectory.startswith("random:")
        ]
        assert not any(np.array_equal(loop.trajectory.waypoints, w) for w in held_out)
    assert set(seen) == set(suite.conditions)  # 24 draws of 7: every one (seeded)
    assert seen["rig"].sensors == {"encoder_counts": 2048, "delay": 0.002, "pwm_bits": 10}
    assert seen["payload"].params.m_p == 1.5 * Params().m_p
    assert seen["payload"].nominal_params == Params()  # a payload the model does not know
    assert seen["mismatch_weak"].nominal_params == Params()
    assert seen["load_step"].disturbances[0]["kind"] == "motor_torque"
    assert seen["ideal"] == env.unwrapped.settings
    again = menv.MarylandTrackingEnv("random", conditions=menv.TRAIN_SPLIT, duration=3.5)
    _, info = again.reset(seed=5)
    _, first = env.reset(seed=5)
    assert info["condition"] == first["condition"]  # seeded


def test_a_suites_conditions_need_random_trajectories_and_a_training_suite():
    with pytest.raises(ValueError, match="trajectory must be 'random'"):
        menv.MarylandTrackingEnv("paper", conditions=menv.TRAIN_SPLIT)
    for split in ("maryland-v1", "maryland-validation-v1"):
        with pytest.raises(ValueError, match="conditions must come from a train suite"):
            menv.MarylandTrackingEnv("random", conditions=split)


def test_the_registered_environment_is_the_training_distribution():
    env = gymnasium.make(menv.ENV_ID, duration=2.0)
    _, info = env.reset(seed=3)
    assert env.unwrapped.trajectory_name == "random"
    assert info["condition"] in load_suite_conditions(menv.TRAIN_SPLIT)
    env.close()


def load_suite_conditions(name):
    from maryland_mj.bench.suite import load_suite

    return load_suite(name, check_reachable=False).conditions
