"""The learned residual baseline: its controller, its policy files, its training.

The training test needs the ``rl`` extra (Stable-Baselines3, torch) and skips without it;
everything a score needs (the controller, the files, the committed policies' scores)
runs with NumPy alone, always.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from maryland_mj import cli, simulate
from maryland_mj.bench.policies import policy_entry, policy_path, read_policy, write_policy
from maryland_mj.bench.provenance import case_fingerprint
from maryland_mj.bench.registry import build_controller, controller_sources
from maryland_mj.controllers import PID, Observation, ResidualPolicy
from maryland_mj.controllers.residual import Network, residual_observation

STIFF = {"kp": 300.0, "ki": 3000.0, "kd": 10.0, "error": "position"}
BASE = "stiff_pid"
COMMITTED = Path(__file__).resolve().parents[1] / "maryland_mj" / "policies"


def header(**extra):
    return {"format": 1, "base": BASE, "scale": 0.2, "every": 10, **extra}


def small_network(seed=1, out_scale=0.5):
    rng = np.random.default_rng(seed)
    weights = [rng.normal(0, 0.3, (8, 18)), rng.normal(0, out_scale, (3, 8))]
    return Network(weights, [rng.normal(0, 0.1, 8), rng.normal(0, 0.1, 3)])


def test_the_network_is_a_tanh_mlp_clipped_to_the_unit_box():
    net = small_network(out_scale=5.0)
    x = np.random.default_rng(2).normal(size=(50, 18))
    h = np.tanh(x @ net.weights[0].T + net.biases[0])
    expected = np.clip(h @ net.weights[1].T + net.biases[1], -1, 1)
    np.testing.assert_array_equal(net(x), expected)
    assert (np.abs(net(x)) == 1.0).any()  # the clip acts
    np.testing.assert_array_equal(net(x[3]), expected[3])
    assert not Network.zero().__call__(x).any()


@pytest.mark.parametrize(
    "weights, biases, message",
    [
        ([], [], "one layer at least"),
        ([np.zeros((3, 15))], [np.zeros(3)], "do not take 18 inputs"),
        ([np.zeros((4, 18))], [np.zeros(4)], "end in 3 outputs"),
        ([np.full((3, 18), np.nan)], [np.zeros(3)], "non-finite"),
        ([np.zeros((3, 18))], [np.zeros(2)], "do not take"),
    ],
)
def test_a_malformed_network_is_refused(weights, biases, message):
    with pytest.raises(ValueError, match=message):
        Network(weights, biases)


def test_the_observation_scales_errors_to_millirad_and_clips():
    z = np.zeros(3)
    v = np.array([5.0, -200.0, 0.0])
    o = residual_observation(z, z, np.array([1e-3, -2e-3, 1.0]), np.array([0.01, 0, 0]), z, v)
    np.testing.assert_allclose(o[:3], [1.0, -2.0, 10.0])  # 1 rad of error: clipped
    np.testing.assert_allclose(o[3:6], [1.0, 0, 0])
    np.testing.assert_allclose(o[6:9], [1e-3, -2e-3, 1.0])
    np.testing.assert_allclose(o[15:], [0.5, -10.0, 0.0])


def test_an_untrained_residual_is_its_base_bit_for_bit():
    """The last layer starts at zero: the residual adds exactly 0 V."""
    ref = simulate(PID(**STIFF), "paper", duration=0.5)
    got = simulate(ResidualPolicy(PID(**STIFF), Network.zero()), "paper", duration=0.5)
    for name in ("theta", "voltage", "current", "platform"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)


class Counting:
    """A policy that records when it is asked and answers a fixed residual."""

    def __init__(self, action):
        self.calls, self.action = [], np.asarray(action, dtype=float)

    def __call__(self, o):
        self.calls.append(o.copy())
        return self.action


def test_the_residual_is_decided_every_few_periods_held_and_bounded():
    policy = Counting([3.0, -0.5, 0.25])  # the first beyond the bound: clipped to 1
    residual = ResidualPolicy(PID(**STIFF), policy, scale=0.1, every=4)
    base = PID(**STIFF)
    residual.reset(1e-3, 36.0)
    base.reset(1e-3, 36.0)
    obs = Observation(theta_des=np.array([0.01, 0.0, 0.0]))
    for k in range(9):
        obs.t = k * 1e-3
        np.testing.assert_allclose(
            residual.update(obs) - base.update(obs), [3.6, -1.8, 0.9], rtol=1e-12
        )
    assert len(policy.calls) == 3  # k = 0, 4, 8
    np.testing.assert_allclose(policy.calls[0][:3], [10.0, 0.0, 0.0])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"scale": 0.0}, "scale must be in"),
        ({"scale": 1.5}, "scale must be in"),
        ({"every": 0}, "every must be an integer"),
        ({"scale": True}, "scale must be a number"),
    ],
)
def test_residual_settings_are_checked(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ResidualPolicy(PID(**STIFF), Network.zero(), **kwargs)


def test_a_policy_that_answers_nonsense_stops_the_run_with_its_reason():
    residual = ResidualPolicy(PID(**STIFF), lambda o: np.array([np.nan, 0, 0]))
    residual.reset(1e-3, 36.0)
    with pytest.raises(ValueError, match="not 3 finite numbers"):
        residual.update(Observation())


def test_a_policy_file_round_trips(tmp_path):
    net = small_network()
    path = write_policy(tmp_path / "p.npz", net, header(training={"seed": 3}))
    got_header, got = read_policy(path)
    assert got_header["training"] == {"seed": 3} and got_header["base"] == BASE
    x = np.random.default_rng(0).normal(size=(5, 18))
    np.testing.assert_array_equal(got(x), net(x))


def test_damaged_policy_files_are_refused_in_one_line(tmp_path):
    net = small_network()
    cases = {}
    cases["text.npz"] = b"not a zip"
    for name, text in cases.items():
        (tmp_path / name).write_bytes(text)
    np.savez(tmp_path / "noheader.npz", weight_0=np.zeros((3, 18)), bias_0=np.zeros(3))
    np.savez(
        tmp_path / "format.npz",
        header=np.array(json.dumps(header(format=9))),
        weight_0=np.zeros((3, 18)),
        bias_0=np.zeros(3),
    )
    np.savez(
        tmp_path / "arrays.npz",
        header=np.array(json.dumps(header())),
        weight_0=np.zeros((3, 18)),
    )
    expected = {
        "text.npz": "is not a .npz file",
        "noheader.npz": "header",
        "format.npz": "format 9",
        "arrays.npz": "not weight_i, bias_i pairs",
    }
    for name, message in expected.items():
        with pytest.raises(ValueError, match=message) as info:
            read_policy(tmp_path / name)
        assert "\n" not in str(info.value) and name in str(info.value)
    with pytest.raises(ValueError, match="not a regular file"):
        read_policy(tmp_path)
    with pytest.raises(ValueError, match="needs"):
        write_policy(tmp_path / "x.npz", net, {"format": 1})


def test_a_policy_file_is_a_controller_spec_and_in_its_fingerprint(tmp_path):
    path = write_policy(tmp_path / "p.npz", small_network(), header())
    spec = f"residual(policy={str(path)!r})"
    controller = build_controller(spec)
    assert isinstance(controller, ResidualPolicy) and controller.base.name == BASE
    assert controller.describe()["policy"] == str(path)
    assert controller_sources(spec) == (path,)
    before = case_fingerprint(spec)
    write_policy(path, small_network(seed=2), header())
    assert case_fingerprint(spec) != before  # new weights: a stored result is stale
    with pytest.raises(ValueError, match="no committed policy named 'nope'"):
        build_controller("residual(policy=nope)")
    write_policy(path, small_network(), header(base="nope"))
    with pytest.raises(ValueError, match="its base controller: unknown controller 'nope'"):
        build_controller(spec)


def test_score_takes_a_policy_file_and_labels_its_entry(tmp_path, capsys):
    path = write_policy(
        tmp_path / "p.npz",
        Network.zero(),
        header(
            algorithm="PPO",
            settings={"seed": 4, "cpu_budget_s": 120.0},
            training={"split": "maryland-train-v1", "decisions": 10, "simulated_s": 1.0},
        ),
    )
    spec, entry = policy_entry(str(path))
    assert spec == f"residual(policy={str(path.resolve())!r})"
    assert entry["label"].startswith("residual PPO on stiff_pid, trained on maryland-train-v1")
    assert entry["seed"] == 4 and entry["tuning_cost"]["decisions"] == 10
    out = tmp_path / "score"
    argv = ["score", str(path), "--tasks", "circle/ideal", "--out", str(out), "--no-figures"]
    assert cli.main([*argv, "--quiet"]) == 0
    doc = json.loads((out / "score.json").read_text())
    assert doc["entry"]["label"] == entry["label"]
    # The zero residual is its base: the same score as the base controller's.
    argv = ["score", BASE, "--tasks", "circle/ideal", "--out", str(tmp_path / "b")]
    assert cli.main([*argv, "--no-figures", "--quiet"]) == 0
    base = json.loads((tmp_path / "b" / "score.json").read_text())
    assert doc["score"] == base["score"]


def test_committed_policies_are_named_by_their_stem_from_anywhere(monkeypatch, tmp_path):
    files = sorted(COMMITTED.glob("*.npz"))
    if not files:
        pytest.skip("no committed policy yet")
    monkeypatch.chdir(tmp_path)
    for path in files:
        spec, entry = policy_entry(str(path))
        assert spec == f"residual(policy={path.stem!r})"
        assert policy_path(path.stem).read_bytes() == path.read_bytes()
        assert entry["track"] == "benchmark" and entry["cpu_time_s"] > 0


def test_learn_refuses_bad_input_before_any_work(tmp_path, capsys):
    out = tmp_path / "learn"
    for argv, message in [
        (["--cpu-minutes", "0"], "--cpu-minutes must be in"),
        (["--envs", "0"], "--envs must be"),
        (["--base", "nope"], "unknown controller 'nope'"),
        (["--base", "missing.json:pid"], "tuned gains file missing.json not found"),
    ]:
        assert cli.main(["learn", *argv, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1
        assert not out.exists()


def test_training_writes_a_policy_the_validation_split_chose(tmp_path):
    """A few thousand steps of PPO (the rl extra); the exported network is the policy's
    deterministic action, and the chosen checkpoint is the best validated one."""
    pytest.importorskip("stable_baselines3", reason="the rl extra is not installed")
    from maryland_mj.experiments.learning import ResidualVecEnv, export_network, train_residual

    env = ResidualVecEnv(BASE, 2, every=5)
    env.seed(0)
    obs = env.reset()
    assert obs.shape == (2, 18)
    env.step_async(np.zeros((2, 3)))
    obs, rewards, dones, _ = env.step_wait()
    # the first samples track far better than the reference RMS: log ratios below 0
    assert env.periods == 10 and (rewards > 0).all() and not dones.any()
    env.close()

    path = train_residual(
        BASE, tmp_path, seed=0, cpu_budget_s=8.0, validate_every_s=3.0, num_envs=2
    )
    head, _ = read_policy(path)
    training = head["training"]
    scores = [h["validation_score"] for h in training["history"]]
    assert len(scores) >= 2 and training["chosen"]["validation_score"] == max(scores)
    assert training["history"][0]["decisions"] == 0  # the start (the base) is a candidate
    assert training["decisions"] > 0 and training["cpu_s"] >= 8.0

    from stable_baselines3 import PPO

    env = ResidualVecEnv(BASE, 1)
    model = PPO("MlpPolicy", env, seed=1, device="cpu")
    x = np.random.default_rng(0).normal(size=(20, 18)).astype(np.float32)
    actions, _ = model.predict(x, deterministic=True)
    np.testing.assert_allclose(export_network(model)(x), actions, atol=1e-6)
    env.close()
