"""What a run gives: its `SimulationResult`, or `SimulationDiverged` (no numbers)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..physics.model import DEFAULT_INTEGRATOR
from ..physics.params import Params

if TYPE_CHECKING:
    from .settings import RunSettings

__all__ = ["SimulationDiverged", "SimulationResult"]


class SimulationDiverged(RuntimeError):
    """A run that went unstable; carries the time (s) and the reason. No numbers come with it.

    `messages` are MuJoCo's own warnings of the run (they go here, not to MUJOCO_LOG.TXT).
    """

    def __init__(self, time: float, reason: str, messages: tuple[str, ...] = ()) -> None:
        detail = f" ({messages[0]})" if messages else ""
        super().__init__(f"simulation diverged at t={time:.4f} s: {reason}{detail}")
        self.time = time
        self.reason = reason
        self.messages = messages

    def with_messages(self, messages) -> SimulationDiverged:
        """The same divergence carrying the run's MuJoCo `messages` (a sequence of str)."""
        return SimulationDiverged(self.time, self.reason, tuple(messages))


@dataclass(frozen=True)
class SimulationResult:
    """One run, sampled at the control period: N samples t_k = k·Tc, both ends included.

    Per-joint series have shape (N, 3), limbs (motors) 1, 2, 3.
    """

    t: NDArray[np.float64]
    """Sample times (s), shape (N,)."""
    theta: NDArray[np.float64]
    """Input-link angles θ (rad), as the plant has them (noise-free)."""
    theta_des: NDArray[np.float64]
    """Desired angles θ_d (rad)."""
    omega: NDArray[np.float64]
    """Input-link speeds θ̇ (rad/s)."""
    omega_des: NDArray[np.float64]
    """Desired speeds θ̇_d (rad/s)."""
    voltage: NDArray[np.float64]
    """Motor voltages as applied, after clipping to ±V_max (V)."""
    current: NDArray[np.float64]
    """Armature currents i (A)."""
    torque: NDArray[np.float64]
    """Obtained motor torque Kt·i (N·m)."""
    torque_des: NDArray[np.float64]
    """Desired motor torque τ_oracle(desired motion) + Jm θ̈_d + Bm θ̇_d (N·m)."""
    platform: NDArray[np.float64]
    """Platform position (m); FK(θ) for the decoupled plant (NaN where it has none)."""
    platform_des: NDArray[np.float64]
    """Desired platform position (m)."""
    closure_violation: NDArray[np.float64]
    """Largest loop-closure residual (m), shape (N,); zero for the decoupled plant."""
    tilt: NDArray[np.float64]
    """Platform rotation angle (rad), shape (N,); zero for the decoupled plant."""
    controller: str
    """The controller's name."""
    trajectory: str
    """The trajectory's name."""
    plant: str
    """One of `PLANTS`."""
    motor: str
    """One of `MOTORS`, or "decoupled"."""
    variant: str
    """Mass distribution of the MuJoCo model ("lumped" for the decoupled plant)."""
    dt: float
    """Physics step (s)."""
    control_period: float
    """Control period Tc (s)."""
    params: Params
    """The plant's parameters."""
    switch_times: tuple[float, ...] = ()
    """Instants where the desired pose jumps (s), within the run."""
    controller_config: dict[str, Any] = field(default_factory=dict)
    """`controller.describe()`."""
    wall_time_s: float = 0.0
    """Wall time of the closed loop (s), references excluded."""
    physics_steps: int = 0
    """Physics steps taken."""
    qpos: NDArray[np.float64] | None = None
    """MuJoCo generalised positions at each sample, (N, nq); None for the decoupled plant."""
    messages: tuple[str, ...] = ()
    """MuJoCo's warnings during the run (none in a healthy run)."""
    integrator: str = DEFAULT_INTEGRATOR
    """MuJoCo's integrator (one of `INTEGRATORS`), or `EXACT` for the decoupled plant."""
    disturbances: tuple[dict[str, Any], ...] = ()
    """The run's disturbances, checked (`physics.disturbances`); empty: none."""
    disturbance_starts: tuple[int, ...] = ()
    """Per disturbance, the sample index where it starts acting."""
    sensors: dict[str, Any] = field(default_factory=dict)
    """The run's sensor setting, checked (`physics.sensors`); empty: the ideal rig."""
    settings: RunSettings | None = None
    """The `RunSettings` the run was made with (its duration filled in)."""

    def config(self) -> dict[str, Any]:
        """Everything needed to reproduce the run (JSON-serialisable)."""
        return {
            "controller": self.controller,
            "controller_config": self.controller_config,
            "trajectory": self.trajectory,
            "plant": self.plant,
            "motor": self.motor,
            "variant": self.variant,
            "dt": self.dt,
            "integrator": self.integrator,
            "control_period": self.control_period,
            "duration": float(self.t[-1]),
            "params": self.params.to_dict(),
            **({"disturbances": list(self.disturbances)} if self.disturbances else {}),
            **({"sensors": self.sensors} if self.sensors else {}),
        }
