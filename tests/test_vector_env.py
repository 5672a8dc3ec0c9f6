"""The native vector environment: one batch for the physics, member by member the same
bits as Gymnasium's SyncVectorEnv over single environments (its independent reference)."""

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import maryland_mj.env as menv
from maryland_mj.controllers import PID
from maryland_mj.physics.params import Params
from maryland_mj.vector_env import MarylandTrackingVectorEnv

STIFF = {"kp": 300.0, "ki": 3000.0, "kd": 10.0, "error": "position"}
# v_max lifted so that saturation cannot hold an unstable loop: it diverges.
UNSATURATED = Params().replace(motor={"v_max": 1e6})


def _controllers(n: int, unstable: tuple[int, ...]) -> list[PID]:
    out = [PID(**STIFF) for _ in range(n)]
    for i in unstable:
        out[i] = PID(1e3, 0.0, -10.0) if i % 2 else PID(-1e3, 0.0, 0.0, error="position")
    return out


def _drive(vec, steps: int, unstable: tuple[int, ...] = ()) -> list[tuple]:
    """Every output of `steps` vector steps, each member driven by its own PID (a fresh
    stiff one from each new episode on) from what it observes. A member that ended is
    not updated from its last observation (a diverged state's), and gets zeros on the
    step that resets it (next-step autoreset ignores that action)."""
    members = [e.unwrapped for e in vec.envs]
    controllers = _controllers(vec.num_envs, unstable)
    next_step = vec.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    log = [vec.reset(seed=7)]
    for c, e in zip(controllers, members, strict=True):
        c.reset(e._loop.control_period, e.v_max)
    resetting = np.zeros(vec.num_envs, dtype=bool)
    for _ in range(steps):
        actions = np.array(
            [
                np.zeros(3) if resetting[i] else c.update(e.observation)
                for i, (c, e) in enumerate(zip(controllers, members, strict=True))
            ]
        )
        # A diverging member observes NaN before its next check terminates it.
        out = vec.step(np.nan_to_num(actions, nan=0.0, posinf=0.0, neginf=0.0))
        log.append(out)
        ended = out[2] | out[3]
        for i in np.flatnonzero(resetting if next_step else ended):  # a new episode
            controllers[i] = PID(**STIFF)
            controllers[i].reset(members[i]._loop.control_period, members[i].v_max)
        resetting = ended if next_step else np.zeros_like(ended)
    return log


def _assert_same(a, b, where: str = "") -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            _assert_same(a[key], b[key], f"{where}/{key}")
    elif isinstance(a, tuple | list) or (isinstance(a, np.ndarray) and a.dtype == object):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{where}[{i}]")
    else:
        x, y = np.asarray(a), np.asarray(b)
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), where


@pytest.mark.parametrize(
    ("options", "steps"),
    [
        ({"motor": "python", "autoreset_mode": "NextStep", "threads": 1}, 700),
        ({"motor": "native", "autoreset_mode": "SameStep", "threads": 2}, 650),
    ],
    ids=["python-next-step", "native-same-step"],
)
def test_the_vector_env_is_sync_vector_env_bit_for_bit(options, steps):
    """Random episodes of 0.3 s, autoreset between them, two of three members diverging
    in their first episode (one early, one later): observations, rewards, flags and
    infos (metrics and divergence messages included) equal, step by step."""
    options = dict(options)
    mode, threads = options.pop("autoreset_mode"), options.pop("threads")
    kwargs = {"trajectory": "random", "duration": 0.3, "params": UNSATURATED, **options}
    kwargs.setdefault("conditions", None)
    batched = MarylandTrackingVectorEnv(3, threads=threads, autoreset_mode=mode, **kwargs)
    reference = SyncVectorEnv([lambda: menv.MarylandTrackingEnv(**kwargs)] * 3, autoreset_mode=mode)
    got, want = _drive(batched, steps, (1, 2)), _drive(reference, steps, (1, 2))
    for k, (a, b) in enumerate(zip(got, want, strict=True)):
        _assert_same(a, b, f"step {k}")
    ended = np.sum([out[2] | out[3] for out in got[1:]], axis=0)
    terminated = np.sum([out[2] for out in got[1:]], axis=0)
    assert (ended >= 2).all()  # every member ran more than one episode
    assert terminated.tolist() == [0, 1, 1]
    # A member whose state runs away ends at its first reward that is not finite (the
    # check then, `Episode.check`), not at the loop's next periodic one: none is NaN/inf.
    rewards = np.array([out[1] for out in got[1:]])
    assert np.isfinite(rewards).all(), np.flatnonzero(~np.isfinite(rewards).all(axis=1))
    ended_infos = [out[4].get("final_info", out[4]) for out in got[1:] if out[2].any()]
    messages = [m for info in ended_infos for m in info["diverged"] if m]
    assert len(messages) == 2 and all(m.startswith("simulation diverged at t=") for m in messages)
    batched.close(), reference.close()


def test_members_with_disturbances_sensors_and_a_payload_are_sync_bit_for_bit():
    """A payload that edits a member's model mid-episode, a push, a load step and a rig
    with an encoder, delay and PWM, over two episodes of each member."""
    rig = {
        "disturbances": [
            {"kind": "motor_torque", "shape": "step", "time": 0.05, "value": [0.1, 0.0, 0.0]},
            {"kind": "platform_force", "shape": "impulse", "time": 0.1, "value": [0, 0, 0.05]},
            {"kind": "payload", "shape": "step", "time": 0.15, "value": 0.5},
        ],
        "sensors": {"encoder_counts": 4096, "delay": 0.002, "pwm_bits": 10},
    }
    kwargs = {"trajectory": "random", "duration": 0.2, "conditions": None, **rig}
    batched = MarylandTrackingVectorEnv(2, **kwargs)
    reference = SyncVectorEnv([lambda: menv.MarylandTrackingEnv(**kwargs)] * 2)
    got, want = _drive(batched, 420), _drive(reference, 420)
    for k, (a, b) in enumerate(zip(got, want, strict=True)):
        _assert_same(a, b, f"step {k}")
    assert np.sum([out[3] for out in got[1:]], axis=0).tolist() == [2, 2]
    batched.close(), reference.close()


def test_make_vec_builds_it_and_sync_mode_stays_available():
    env = gymnasium.make_vec(menv.ENV_ID, num_envs=2, trajectory="helix", duration=0.1)
    assert isinstance(env, MarylandTrackingVectorEnv) and env.num_envs == 2
    assert env.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2, env.single_observation_space.shape[0])
    obs, reward, terminated, truncated, _ = env.step(np.zeros((2, 3)))
    assert reward.shape == (2,) and not terminated.any() and not truncated.any()
    env.close()
    sync = gymnasium.make_vec(menv.ENV_ID, num_envs=2, vectorization_mode="sync", duration=2.0)
    assert isinstance(sync, SyncVectorEnv) and not isinstance(sync, MarylandTrackingVectorEnv)
    sync.close()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"num_envs": 0}, "num_envs must be a whole number >= 1"),
        ({"num_envs": 2, "threads": 0}, "threads must be a whole number >= 1"),
        ({"num_envs": 2, "plant": "decoupled"}, "vectorization_mode='sync'"),
        ({"num_envs": 2, "motor": "python_interpreted"}, "vectorization_mode='sync'"),
        ({"num_envs": 2, "trajectory": "nowhere"}, "unknown trajectory"),
    ],
)
def test_bad_settings_are_refused_at_construction(kwargs, message):
    with pytest.raises(ValueError, match=message):
        MarylandTrackingVectorEnv(**kwargs)


def test_steps_outside_an_episode_are_refused():
    env = MarylandTrackingVectorEnv(2, duration=0.002, autoreset_mode="Disabled")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((2, 3)))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]]))
    env.reset(seed=0)
    for _ in range(3):
        *_, truncated, _ = env.step(np.zeros((2, 3)))
    assert truncated.all()
    with pytest.raises(RuntimeError, match="reset"):  # autoreset disabled: the user resets
        env.step(np.zeros((2, 3)))
    env.reset(seed=1, options={"reset_mask": np.array([True, True])})
    env.step(np.zeros((2, 3)))
    with pytest.raises(RuntimeError, match="member of a vector environment"):
        env.envs[0].step(np.zeros(3))  # its physics is the batch's
    env.close()


def test_misuse_is_refused_before_any_member_moves():
    """An action refused for member k had moved members 0..k-1; a closed vector
    environment stepped on; wrong shapes gave unrelated messages."""
    env = MarylandTrackingVectorEnv(3, trajectory="hold", duration=0.1)
    env.reset(seed=0)
    before = [e._loop.k for e in env.envs]
    bad = np.zeros((3, 3))
    bad[2, 0] = np.nan
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(bad)
    assert [e._loop.k for e in env.envs] == before  # nobody moved
    with pytest.raises(ValueError, match=r"actions must have shape \(3, 3\)"):
        env.step(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="actions must be numbers"):
        env.step([["a", "b", "c"]] * 3)
    env.step(np.zeros((3, 3)))  # and it still steps
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.step(np.zeros((3, 3)))


def test_an_unknown_reset_option_is_refused():
    env = menv.MarylandTrackingEnv("hold", duration=0.1)
    with pytest.raises(ValueError, match=r"reset takes no options, got \['trajectory'\]"):
        env.reset(seed=0, options={"trajectory": "helix"})
