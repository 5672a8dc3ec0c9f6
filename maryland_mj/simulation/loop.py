"""A run: its settings validated, references, controller's view, plant, logs and
result (`ClosedLoop`); stepped one period at a time by the Gymnasium environments.

Per control period Tc: read θ, θ̇ at t_k, call `controller.update` exactly once, clip
the voltage to ±V_max, hold it for Tc while the plant advances Tc/dt physics steps
(docs/model.md §5–§7). `simulate` and `simulate_batch` (`lockstep`) run the periods of
one or many `ClosedLoop`s as the rows of one loop, with this module's references, view,
checks (`clip_voltage`, `ClosedLoop.hold`) and result; the environments step a
`ClosedLoop` by its own `observe` and `apply` (`hold`, then `stepped` when a batch
advanced the physics), with the same numbers (tests/test_batch.py, tests/test_env.py).
What the controller is shown (the references, and the rig's sensors acting on the
plant's θ and θ̇) is `_ControllerView`'s job; the plants are in `plants`, the settings
in `settings`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from maryland_mj.controllers.base import Controller, Observation

from ..physics.disturbances import schedule
from ..physics.sensors import pwm_levels, voltage_step
from ..physics.trajectories import Trajectory, check_reachable, get_trajectory
from .plants import DecoupledPlant, MujocoPlant
from .references import Reference, reference
from .result import SimulationDiverged, SimulationResult
from .settings import EXACT, RunSettings, physics_times, sample_times

__all__ = ["ClosedLoop", "check_controller", "clip_voltage", "reachable_run_times"]


class _ControllerView:
    """What the controller is shown per sample, set up once for the loop that shows it.

    The desired motion comes from the true trajectory; the torque and feed-forward
    voltage from the controller's own (nominal) model (`references`, and for a run
    alone as lists of rows, which index faster); the measurement noise drawn from its
    seed (`noises`); the rig's encoder, speed measurement and delay (`physics.sensors`)
    as the loop's `_RowSensors` apply them to the plant's θ and θ̇.
    """

    def __init__(
        self,
        ref: Reference,
        nominal: Reference,
        noise: Mapping | None,
        sensors: Mapping[str, Any] | None = None,
    ) -> None:
        self.t = ref.t.tolist()
        self.theta, self.omega, self.alpha = list(ref.theta), list(ref.omega), list(ref.alpha)
        self.torque, self.voltage = list(nominal.torque_des), list(nominal.voltage_ff)
        # The same references as (samples, 3) arrays, by Observation field: what a batch
        # stacks over its runs.
        self.references = {
            "theta_des": ref.theta,
            "omega_des": ref.omega,
            "alpha_des": ref.alpha,
            "torque_des": nominal.torque_des,
            "voltage_ff": nominal.voltage_ff,
        }
        self.noises = None  # (θ noise, θ̇ noise), (samples, 3) each
        if noise:
            rng = np.random.default_rng(int(noise.get("seed", 0)))
            n = ref.t.size
            sd_theta, sd_omega = float(noise.get("theta", 0.0)), float(noise.get("omega", 0.0))
            self.noises = (
                sd_theta * rng.standard_normal((n, 3)),
                sd_omega * rng.standard_normal((n, 3)),
            )
        sensors = sensors or {}
        self.counts = sensors.get("encoder_counts")
        self.difference = sensors.get("velocity") == "difference"
        self.delay = sensors.get("delay_periods", 0)
        self.rig = bool(self.counts or self.difference or self.delay)


def clip_voltage(volt, obs: Observation, v_max: float, who: str) -> NDArray:
    """A controller's (or a policy's) voltage, checked and clipped to ±v_max.

    Raises
    ------
    ValueError
        Not three values, or non-finite while the observed state is finite (`who`
        names the source).
    SimulationDiverged
        Non-finite because the state already is.
    """
    if not isinstance(volt, np.ndarray) or volt.shape != (3,):
        volt = np.asarray(volt, dtype=float)
        if volt.shape != (3,):
            raise ValueError(f"{who} returned voltage of shape {volt.shape}, not (3,)")
    values = volt.tolist()  # plain floats: far cheaper than NumPy reductions on 3 items
    if not (max(values) <= v_max and min(values) >= -v_max):  # also catches NaN
        if not np.isfinite(volt).all():
            if not (np.isfinite(obs.theta).all() and np.isfinite(obs.omega).all()):
                raise SimulationDiverged(obs.t, "state became NaN/inf")
            raise ValueError(f"{who} returned non-finite voltage {values}")
        volt = np.minimum(np.maximum(volt, -v_max), v_max)
    return volt


class ClosedLoop:
    """One run: what the loop (`simulate`, a batch, an environment's `Episode`) runs as
    a row.

    Validates the settings, computes the references, builds the plant and the
    controller's view; the loop logs into the plant's logs and `voltage`, and keeps `k`
    (the sample observed last) and `theta` (the plant's angles there) for `errors` and
    `platform_error`. `hold` is the run's own check of a voltage (the loop's rare path,
    word for word), `result` the finished run.

    Parameters
    ----------
    trajectory : str or Trajectory
        As for `simulate`.
    settings : RunSettings, optional
        The run's physics and rig (default: `RunSettings()`).
    **overrides
        `RunSettings` fields that replace those of `settings`.

    Raises
    ------
    TypeError, ValueError
        As `simulate`'s, before anything is simulated.
    """

    def __init__(
        self,
        trajectory: str | Trajectory = "paper",
        settings: RunSettings | None = None,
        **overrides: Any,
    ) -> None:
        settings = RunSettings.of(settings, **overrides)
        self.trajectory = traj = get_trajectory(trajectory)
        self.settings = settings = settings.for_duration(traj.duration)
        self.params = params = settings.params
        self.control_period = control_period = settings.control_period
        self.n_sub = settings.steps_per_period
        sensors, disturbances = settings.checked_sensors, settings.checked_disturbances
        self.t = reachable_run_times(traj, settings)
        self.ref = reference(traj, self.t, params)
        nominal = settings.nominal_params
        nominal = self.ref if nominal is None else reference(traj, self.t, nominal)
        self.view = _ControllerView(self.ref, nominal, settings.noise, sensors)
        self.v_max = params.motor.v_max
        bits = sensors.get("pwm_bits")
        self.pwm_step = voltage_step(self.v_max, bits) if bits else None
        pushes = schedule(disturbances, self.t, control_period) if disturbances else None
        self.disturbance_starts = pushes.start if pushes is not None else ()
        self.started = time.perf_counter()
        self.plant = (
            MujocoPlant(settings, self.ref, pushes)
            if settings.mujoco
            else DecoupledPlant(settings, self.ref, traj, pushes)
        )
        self.voltage = np.empty((self.t.size, 3))
        self.messages: list[str] = []
        self.obs = Observation()
        self.theta: NDArray | None = None  # the plant's angles at the sample observed last
        self.k = 0
        self.last = self.t.size - 1

    def errors(self) -> tuple[NDArray, NDArray]:
        """θ_d − θ (rad) and Tm_des − Kt·i (N·m) at the sample observed last (call it after
        `observe`), from the plant's own state, without measurement noise: what the SSE
        metrics sum."""
        k = self.k - 1 if self.finished else self.k
        return (
            self.ref.theta[k] - self.theta,
            self.ref.torque_des[k] - self.params.motor.kt * self.plant.current_at(k),
        )

    def platform_error(self) -> float:
        """|p − p_d| (m) at the sample observed last, from the plant's own state: the
        summand of the platform RMS error (NaN where the plant has no platform pose)."""
        k = self.k - 1 if self.finished else self.k
        d = self.plant.platform_at(k) - self.ref.p[k]
        return math.sqrt(float(d @ d))

    def hold(self, volt, who: str = "controller") -> NDArray:
        """The voltage of control period k, checked, clipped, levelled (PWM) and logged;
        return it as applied (the loop sets it as the plant's input and steps the
        period). At the last sample the run is checked and complete (`finished`).

        Raises
        ------
        ValueError
            Not three values, or non-finite while the observed state is finite.
        SimulationDiverged
            Non-finite because the state already is (the plant's check names the cause
            where it can), or the last sample's check failed.
        """
        try:
            volt = clip_voltage(volt, self.obs, self.v_max, who)
        except SimulationDiverged:
            self.plant.check(self.k)  # names the cause when the plant can
            raise
        if self.pwm_step is not None:  # the amplifier's levels; ±V_max is one of them
            volt = pwm_levels(volt, self.pwm_step)
        k = self.k
        self.voltage[k] = volt
        if k == self.last:
            self.plant.check(k)
            self.k = k + 1
        return volt

    @property
    def finished(self) -> bool:
        """Every sample has been observed and given its voltage."""
        return self.k > self.last

    def result(self, controller: Controller) -> SimulationResult:
        """The finished run (its logs; the controller named in it)."""
        if not self.finished:
            raise RuntimeError(f"the run is at sample {self.k} of {self.t.size}: not finished")
        ref, traj, settings = self.ref, self.trajectory, self.settings
        return SimulationResult(
            t=self.t,
            theta_des=ref.theta,
            omega_des=ref.omega,
            torque_des=ref.torque_des,
            platform_des=ref.p,
            voltage=self.voltage,
            controller=controller.name,
            controller_config=controller.describe(),
            trajectory=traj.name,
            plant=settings.plant,
            motor=settings.motor if settings.mujoco else "decoupled",
            variant=settings.variant if settings.mujoco else "lumped",
            dt=settings.dt,
            control_period=self.control_period,
            params=self.params,
            switch_times=tuple(s for s in traj.switch_times if s <= settings.duration),
            physics_steps=self.last * self.n_sub,
            **self.plant.series(),
            messages=tuple(self.messages),
            wall_time_s=time.perf_counter() - self.started,
            integrator=settings.integrator if settings.mujoco else EXACT,
            disturbances=settings.checked_disturbances,
            disturbance_starts=self.disturbance_starts,
            sensors=settings.checked_sensors,
            settings=settings,
        )


def reachable_run_times(trajectory: Trajectory, settings: RunSettings) -> NDArray[np.float64]:
    """The control instants of a run (s), once its trajectory is checked to stay inside
    the workspace at every physics step (`settings` with its duration set).

    Raises
    ------
    ValueError
        The trajectory leaves the workspace of `settings.params` (`check_reachable`).
    """
    t = sample_times(settings.duration, settings.control_period)
    check_reachable(
        trajectory, physics_times(t.size, settings.steps_per_period, settings.dt), settings.params
    )
    return t


def check_controller(controller: Any) -> None:
    """Raise TypeError unless `controller` is a `maryland_mj.controllers.Controller`."""
    if not isinstance(controller, Controller):
        raise TypeError(
            f"controller must be a maryland_mj.controllers.Controller, "
            f"got {type(controller).__name__}"
        )
