"""simulate_batch: every run of a batch is simulate of its controller alone, bit for bit."""

import gc

import numpy as np
import pytest

from maryland_mj import Params, SimulationDiverged, simulate
from maryland_mj.bench.metrics import compute_metrics
from maryland_mj.bench.registry import BUILTIN, build_controller
from maryland_mj.controllers import FOPID, PID, Controller, JointController, paper_fopid, paper_pid
from maryland_mj.physics.model import default_physics
from maryland_mj.simulation import Episode, RunSettings, check_controller, simulate_batch

SERIES = (
    "t",
    "theta",
    "omega",
    "voltage",
    "current",
    "torque",
    "platform",
    "closure_violation",
    "tilt",
)


class UserPD(JointController):
    """A user's controller: only `update`, no batch."""

    name = "user_pd"

    def __init__(self, kp=30.0, kd=0.5, error="position"):
        super().__init__(error=error)
        self.kp, self.kd = kp, kd

    def update(self, obs):
        return self.kp * (obs.theta_des - obs.theta) + self.kd * (obs.omega_des - obs.omega)


class Runaway(Controller):
    """Positive feedback on speed: drives the mechanism apart when the supply allows."""

    name = "runaway"

    def update(self, obs):
        return 1e4 * (obs.omega + 1.0)


class Broken(Controller):
    """Fails in its update after a few periods."""

    name = "broken"

    def update(self, obs):
        if obs.t > 0.01:
            raise ZeroDivisionError("broken on purpose")
        return np.zeros(3)


def controllers():
    """PID and FOPID of every realisation, several gains, and a user's controller."""
    return [
        paper_pid(),
        PID(40.0, 5.0, 0.5, error="position", derivative_filter=0.002, feedforward=True),
        PID(400.0, 100.0, 2.0, error="position"),  # saturates: anti-windup acts
        paper_fopid(),
        paper_fopid(kp=0.3),
        FOPID(30.0, 10.0, 0.5, 0.7, 0.4, error="position", method="refined"),
        FOPID(30.0, 10.0, 0.5, 1.0, 1.0, error="position", method="refined"),  # exact orders
        FOPID(0.3, 0.8, 0.05, 0.5, 0.5, method="gl", memory=50),
        FOPID(0.2, 0.5, 0.05, 0.5, 0.5, method="gl", memory=50, feedforward=True),
        FOPID(0.2, 0.5, 0.05, 1.0, 0.6, method="gl", memory=30),
        UserPD(),
    ]


def same_outcome(alone, batched):
    """The batch's outcome is simulate's: the same series and metrics, or the same error."""
    if isinstance(alone, Exception):
        assert type(batched) is type(alone)
        assert str(batched) == str(alone)
        if isinstance(alone, SimulationDiverged):
            assert (batched.time, batched.reason) == (alone.time, alone.reason)
            assert batched.messages == alone.messages
        return
    assert not isinstance(batched, Exception), batched
    for name in SERIES:
        assert np.array_equal(getattr(alone, name), getattr(batched, name)), name
    assert (alone.qpos is None) == (batched.qpos is None)
    if alone.qpos is not None:
        assert np.array_equal(alone.qpos, batched.qpos)
    assert batched.messages == alone.messages
    assert batched.controller_config == alone.controller_config
    assert batched.config() == alone.config()
    assert compute_metrics(batched) == compute_metrics(alone)


def stepped(controller, trajectory="paper", **settings):
    """The run stepped period by period from outside, as an environment steps it: an
    `Episode`, given its controller's voltage each period."""
    check_controller(controller)
    who = f"controller {controller.name!r}"
    episode = Episode(trajectory, RunSettings.of(None, **settings), controller, who)  # resets it
    with episode.running():
        while episode.outcome is None:
            if episode.hold(controller.update(episode.observe())):
                episode.step()
    if isinstance(episode.outcome, Exception):
        raise episode.outcome
    return episode.outcome


def alone(make, runs, run=simulate, **settings):
    out = []
    for c, own in zip(make(), runs, strict=True):
        try:
            out.append(run(c, **{**settings, **own}))
        except Exception as exc:
            out.append(exc)
    return out


def check(make, runs=None, threads=None, **settings):
    """Each run of the batch is `simulate` of it alone, and both are the run stepped
    period by period from outside (`Episode`, the environment's path)."""
    runs = runs or [{}] * len(make())
    reference = alone(make, runs, run=stepped, **settings)
    for a, b in zip(reference, alone(make, runs, **settings), strict=True):
        same_outcome(a, b)
    batched = simulate_batch(make(), runs=runs, threads=threads, **settings)
    assert len(batched) == len(reference)
    for a, b in zip(reference, batched, strict=True):
        same_outcome(a, b)
    return batched


@pytest.mark.parametrize(
    ("motor", "integrator", "dt", "threads"),
    [
        ("python", "implicitfast", 0.0005, 1),
        ("native", "implicitfast", 0.0005, 2),
        ("python", "RK4", 0.001, 2),
    ],
)
def test_every_controller_kind_equals_simulate(motor, integrator, dt, threads):
    made = controllers()
    for c in made:
        c.reset(0.001, 12.0)
    for cls in (PID, FOPID):  # the built-ins are updated in batches, not one at a time
        mine = [c for c in made if type(c) is cls]
        assert sum(len(b.members) for b in cls.batch(mine)) == len(mine)
    settings = dict(motor=motor, integrator=integrator, dt=dt, duration=0.12)
    results = check(controllers, threads=threads, trajectory="minjerk", **settings)
    assert all(not isinstance(r, Exception) for r in results)


@pytest.mark.parametrize(
    "physics",
    [{}, {"integrator": "implicitfast", "dt": 0.0005}],
    ids=["default", "implicitfast"],
)
def test_every_builtin_controller_equals_simulate(physics):
    """Every built-in name, at the physics a user gets unless told (the default,
    resolved by `simulate`, not given here: a batch must resolve it the same way) and
    at implicitfast."""

    def make():
        return [build_controller(name) for name in sorted(BUILTIN)]

    results = check(make, trajectory="paper", duration=0.15, threads=2, **physics)
    assert all(not isinstance(r, Exception) for r in results)
    want = (physics["integrator"], physics["dt"]) if physics else default_physics("python")
    assert {(r.integrator, r.dt) for r in results} == {want}


@pytest.mark.parametrize(
    "physics",
    [{}, {"integrator": "implicitfast", "dt": 0.0005}],
    ids=["default", "implicitfast"],
)
def test_a_failing_run_fails_alone_and_the_others_go_on(physics):
    wild = Params().replace(motor={"v_max": 1e6})

    def make():
        return [paper_pid(), Runaway(), Broken(), UserPD(), paper_fopid()]

    runs = [{}, {"params": wild, "trajectory": "hold"}, {}, {"duration": 0.05}, {}]
    results = check(make, runs, trajectory="paper", duration=0.4, threads=2, **physics)
    kinds = [type(r).__name__ for r in results]
    assert kinds == [
        "SimulationResult",
        "SimulationDiverged",
        "ZeroDivisionError",
        "SimulationResult",
        "SimulationResult",
    ]
    assert results[3].t[-1] == pytest.approx(0.05)


@pytest.mark.parametrize(
    "physics",
    [{}, {"integrator": "implicitfast", "dt": 0.0005}],
    ids=["default", "implicitfast"],
)
def test_a_batch_logged_and_shown_at_once_is_simulate_run_by_run(physics):
    """Built-in controllers, ideal sensors, one length, with runs that saturate, diverge
    early or late, and differ in trajectory and parameters."""
    wild = Params().replace(motor={"v_max": 1e6})

    def make():
        return [
            paper_pid(),
            PID(4000.0, 100.0, 2.0, error="position"),  # saturates: clipped alone
            PID(1e3, 0.0, -10.0),  # diverges within a few periods
            PID(-1e3, 0.0, 0.0, error="position"),  # diverges later
            paper_fopid(),
            FOPID(0.3, 0.8, 0.05, 0.5, 0.5, method="gl", memory=50),
        ]

    runs = [
        {},
        {"trajectory": "minjerk"},
        {"params": wild, "trajectory": "hold"},
        {"params": wild, "trajectory": "hold"},
        {"params": Params(m_p=2 * Params().m_p)},
        {},
    ]
    results = check(make, runs, trajectory="paper", duration=0.3, threads=2, **physics)
    kinds = [type(r).__name__ for r in results]
    assert kinds == ["SimulationResult"] * 2 + ["SimulationDiverged"] * 2 + ["SimulationResult"] * 2
    check(lambda: [paper_pid(), UserPD()], duration=0.02)  # a user's controller: its update


def test_a_batch_of_one_class_goes_on_as_its_members_stop():
    """One controller batch (a tuning's poll): members diverging early and late leave it,
    the others go on in the rows that remain, each still `simulate`'s run."""
    wild = Params().replace(motor={"v_max": 1e6})

    def make():
        return [  # one error signal: one controller batch
            PID(1e3, 0.0, -10.0),  # diverges within a few periods
            PID(20.0, 5.0, 0.1),
            PID(-1e3, 0.0, 0.0),  # diverges later
            PID(400.0, 100.0, 2.0),  # saturates: anti-windup acts
            PID(20.0, 5.0, 0.1),
        ]

    runs = [{"params": wild, "trajectory": "hold"}, {}, {"params": wild, "trajectory": "hold"}]
    runs += [{}, {"trajectory": "minjerk"}]
    results = check(make, runs, trajectory="paper", duration=0.3)
    kinds = [type(r).__name__ for r in results]
    assert kinds == ["SimulationDiverged", "SimulationResult"] * 2 + ["SimulationResult"]
    # Both stopped well before the end (MuJoCo 4.0.1 dates them apart, 4.1.0 at the same
    # check); the others went on without them.
    assert max(results[0].time, results[2].time) < 0.3 - 0.1


def test_runs_differ_in_disturbances_sensors_noise_and_parameters():
    def make():
        return [paper_pid() for _ in range(5)] + [UserPD()]

    push = [
        {"kind": "motor_torque", "shape": "step", "time": 0.04, "value": [0.05, 0.0, -0.02]},
        {"kind": "platform_force", "shape": "impulse", "time": 0.06, "value": [0.05, 0, 0]},
        {"kind": "payload", "shape": "step", "time": 0.08, "value": 0.1},
    ]
    runs = [
        {"disturbances": push},
        {"sensors": {"encoder_counts": 1024, "velocity": "difference", "delay": 0.002}},
        {"sensors": {"pwm_bits": 8}, "noise": {"theta": 1e-4, "omega": 1e-3, "seed": 3}},
        {"params": Params(m_p=2 * Params().m_p), "nominal_params": Params()},
        {"trajectory": "circle", "duration": 0.07},
        {"disturbances": push[1:], "sensors": {"encoder_counts": 4096}},
    ]
    check(make, runs, trajectory="paper", duration=0.1, motor="python")


RIG = {"encoder_counts": 2048, "velocity": "difference", "delay": 0.003, "pwm_bits": 10}
"""A real rig's sensors and amplifier: encoder, speed by difference, delay, PWM levels."""


@pytest.mark.parametrize(
    ("motor", "integrator", "dt"),
    [("python", None, None), ("native", "implicitfast", 0.0005)],
    ids=["default", "native"],
)
def test_a_batch_of_mixed_conditions_is_simulate_of_each_run_alone(motor, integrator, dt):
    """Every condition a run can have, each in rows of its own beside runs without it,
    with batched and alone controllers, runs that end early, saturate or diverge: each
    result (every array, the failures' exceptions) is `simulate` of that run alone."""
    wild = Params().replace(motor={"v_max": 1e6})
    load = {"kind": "motor_torque", "shape": "step", "time": 0.03, "value": [0.05, 0.0, -0.02]}
    push = {"kind": "platform_force", "shape": "impulse", "time": 0.05, "value": [0.05, 0, 0]}
    payload = {"kind": "payload", "shape": "step", "time": 0.04, "value": 0.2}
    noise = {"kind": "motor_torque", "shape": "noise", "time": 0.0, "value": [0.01] * 3}
    noise |= {"band": 50.0, "seed": 4}

    def make():
        return [
            paper_pid(),
            paper_pid(),
            PID(4000.0, 100.0, 2.0, error="position"),  # saturates: clipped alone
            paper_fopid(),
            FOPID(0.3, 0.8, 0.05, 0.5, 0.5, method="gl", memory=50),
            UserPD(),
            UserPD(kp=60.0),
            PID(1e3, 0.0, -10.0),  # diverges
            paper_pid(),
            Broken(),
        ]

    runs = [
        {"sensors": RIG, "noise": {"theta": 1e-4, "omega": 1e-3, "seed": 3}},
        {"disturbances": [load, push, payload], "duration": 0.07},
        {"sensors": {"pwm_bits": 6}, "trajectory": "minjerk"},
        {"params": Params(m_p=1.5 * Params().m_p), "nominal_params": Params(), "sensors": RIG},
        {"disturbances": [noise, payload], "noise": {"theta": 2e-4, "seed": 1}},
        {"sensors": {"encoder_counts": 4096}, "disturbances": [push], "duration": 0.06},
        {"sensors": {"delay": 0.002}, "params": Params(m_p=2 * Params().m_p)},
        {"params": wild, "trajectory": "hold", "sensors": RIG},
        {},
        {"noise": {"omega": 1e-3, "seed": 9}},
    ]
    physics = {"motor": motor, "integrator": integrator, "dt": dt}
    results = check(make, runs, trajectory="paper", duration=0.12, threads=2, **physics)
    kinds = [type(r).__name__ for r in results]
    assert kinds[:8] == ["SimulationResult"] * 7 + ["SimulationDiverged"]
    assert kinds[8:] == ["SimulationResult", "ZeroDivisionError"]
    assert [r.t.size for r in results[:2]] == [121, 71]


def test_decoupled_plants_are_rows_of_one_state_with_the_same_results():
    """The decoupled plant's runs are rows of one state array (`DecoupledPhysics`), each
    with its own parameters, load, disturbance and rig; a diverging run stops alone."""
    wild = Params().replace(motor={"v_max": 1e6})
    load = {"kind": "motor_torque", "shape": "step", "time": 0.03, "value": [0.05, 0.0, -0.02]}

    def make():
        return [paper_pid(), paper_fopid(), UserPD(), Runaway(), Broken()]

    runs = [
        {},
        {"params": Params(m_p=1.5 * Params().m_p), "sensors": RIG},
        {"disturbances": [load], "noise": {"theta": 1e-4, "seed": 3}, "duration": 0.07},
        {"params": wild, "trajectory": "hold"},
        {},
    ]
    results = check(make, runs, plant="decoupled", duration=0.1)
    kinds = [type(r).__name__ for r in results]
    assert kinds == ["SimulationResult"] * 4 + ["ZeroDivisionError"]
    assert np.abs(results[3].voltage).max() > 1e3  # the runaway's supply, far beyond 36 V


def test_the_interpreted_motor_runs_alone_through_the_row_loop_as_simulate():
    """No Batch steps its Python callback: each run is a loop of one on its own MjData
    (mj_step), with simulate's results, errors and MuJoCo messages."""
    wild = Params().replace(motor={"v_max": 1e6})

    def make():
        return [paper_pid(), Runaway(), Broken(), UserPD()]

    runs = [{}, {"params": wild}, {}, {"sensors": {"encoder_counts": 4096, "pwm_bits": 8}}]
    results = check(make, runs, trajectory="hold", duration=0.3, motor="python_interpreted")
    kinds = [type(r).__name__ for r in results]
    assert kinds == [
        "SimulationResult",
        "SimulationDiverged",
        "ZeroDivisionError",
        "SimulationResult",
    ]


def test_bad_settings_fail_their_run_only():
    def make():
        return [paper_pid(), "not a controller", paper_pid()]

    runs = [{}, {}, {"duration": -1.0}]
    results = check(make, runs, duration=0.02)
    assert isinstance(results[1], TypeError) and isinstance(results[2], ValueError)
    with pytest.raises(ValueError, match="a run may set only"):
        simulate_batch([paper_pid()], runs=[{"dt": 0.001}])
    with pytest.raises(ValueError, match="threads"):
        simulate_batch([paper_pid()], threads=0)


def test_controllers_end_in_the_state_their_own_updates_leave():
    def make():
        return [paper_pid(), FOPID(0.3, 0.8, 0.05, 0.5, 0.5, method="gl", memory=20)]

    one = make()
    for c in one:
        simulate(c, duration=0.05)
    many = make()
    simulate_batch(many, duration=0.05)
    for a, b in zip(one, many, strict=True):
        assert np.array_equal(a.integral, b.integral)


def test_a_subclass_with_its_own_update_is_updated_alone():
    class Doubled(PID):
        def update(self, obs):
            return 2.0 * super().update(obs)

    pids = [Doubled(1.0), PID(1.0), PID(2.0), PID(1.0, error="position")]
    for c in pids:
        c.reset(0.001, 12.0)
    assert Doubled.batch(pids[:1]) == []
    assert len(PID.batch(pids[1:])) == 2  # grouped by error signal
    check(lambda: [Doubled(0.1, 0.05), paper_pid()], duration=0.03)


def test_the_batch_is_gone_when_simulate_batch_returns():
    """MuJoCo's thread pool lives in the Batch: a process forked later (a figure, a pool
    worker) that inherited a live one would wait forever for its threads when freeing it.
    Failed runs' exceptions, kept by the caller, must not keep it either."""
    from mujoco.batch import Batch

    wild = Params().replace(motor={"v_max": 1e6})
    results = simulate_batch(
        [paper_pid(), Runaway(), Broken()],
        "hold",
        runs=[{}, {"params": wild}, {}],
        duration=0.3,
        threads=2,
    )
    assert [type(r).__name__ for r in results][1:] == ["SimulationDiverged", "ZeroDivisionError"]
    assert all(r.__traceback__ is None for r in results[1:])
    assert not any(type(o) is Batch for o in gc.get_objects())


def test_one_controller_object_twice_is_refused():
    """It gave two wrong "successful" runs: both shared, and overwrote, its state."""
    pid = PID(kp=300.0, ki=3000.0, kd=10.0, error="position")
    with pytest.raises(ValueError, match="controllers 0 and 1 are one object"):
        simulate_batch([pid, pid], "hold", duration=0.1)
