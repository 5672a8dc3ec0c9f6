"""A classical controller plus a learned, bounded residual voltage (residual policy learning).

The residual baseline of the benchmark (Silver et al., "Residual Policy Learning", 2018;
Johannink et al., ICRA 2019): a committed classical controller runs every control period,
and a small network adds a voltage to it,

    V = V_base(obs) + scale · V_max · π(o),      π(o) ∈ [−1, 1]³,

where π is evaluated every `every` control periods and its output held in between. The
network's last layer starts at zero, so the untrained policy *is* the classical
controller, and the residual can never be more than ``scale · V_max`` per motor.

The policy's observation `o` (`residual_observation`, 18 numbers) is what a tracking
correction needs at the scale it acts on; each block divided by its scale and clipped to
±`OBSERVATION_CLIP`:

====  ==========  ===========================  ==========
rows  symbol      meaning                      scale
====  ==========  ===========================  ==========
0–2   θ_d − θ     angle error                  1 mrad
3–5   θ̇_d − θ̇     speed error                  10 mrad/s
6–8   θ_d         desired angles               1 rad
9–11  θ̇_d         desired speeds               1 rad/s
12–14 θ̈_d         desired accelerations        10 rad/s²
15–17 V_ff        feed-forward voltage         10 V
====  ==========  ===========================  ==========

The errors are scaled to the millirad the tuned controllers leave (normalised by 1 rad,
as `policy.observation_vector` does, they would be 1e-3 and invisible to a network). The
angles and speeds are measured (the rig's encoders, delay), as any controller sees them;
V_ff is the observation's feed-forward voltage of the nominal model
(`Observation.voltage_ff`), which the PID does not use: the residual may learn how much of
it to add, and where.

This module is NumPy only: a trained network is a `Network` of weight arrays (a ``.npz``
file), run without the library that trained it.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from .base import Controller, Observation, check_integer, check_number

__all__ = [
    "OBSERVATION_CLIP",
    "RESIDUAL_BLOCKS",
    "Network",
    "ResidualPolicy",
    "residual_observation",
]

RESIDUAL_BLOCKS = (
    ("angle_error", 1e-3),
    ("speed_error", 1e-2),
    ("theta_des", 1.0),
    ("omega_des", 1.0),
    ("alpha_des", 10.0),
    ("voltage_ff", 10.0),
)
"""(Block, scale in its unit: rad, rad/s, rad, rad/s, rad/s², V) of the policy's
observation."""

OBSERVATION_CLIP = 10.0
"""Every normalised entry is clipped to ±this: a diverging run shows the network numbers
of the size it was trained on."""

_SCALE = np.repeat([s for _, s in RESIDUAL_BLOCKS], 3)


def residual_observation(
    theta: NDArray[np.float64],
    omega: NDArray[np.float64],
    theta_des: NDArray[np.float64],
    omega_des: NDArray[np.float64],
    alpha_des: NDArray[np.float64],
    voltage_ff: NDArray[np.float64],
) -> NDArray[np.float64]:
    """The policy's observation (module docstring): shape (..., 18) from (..., 3) arrays.

    Parameters
    ----------
    theta, omega : ndarray
        Measured angles (rad) and speeds (rad/s), last axis the three joints.
    theta_des, omega_des, alpha_des : ndarray
        Desired angles (rad), speeds (rad/s) and accelerations (rad/s²).
    voltage_ff : ndarray
        The nominal model's feed-forward voltage (V).

    Returns
    -------
    ndarray
        The normalised, clipped observation (dimensionless), the blocks of
        `RESIDUAL_BLOCKS` in order on the last axis.
    """
    raw = np.concatenate(
        [theta_des - theta, omega_des - omega, theta_des, omega_des, alpha_des, voltage_ff],
        axis=-1,
    )
    return np.clip(raw / _SCALE, -OBSERVATION_CLIP, OBSERVATION_CLIP)


class Network:
    """A multilayer perceptron: tanh hidden layers, a linear output clipped to [−1, 1].

    Parameters
    ----------
    weights : sequence of ndarray
        Per layer, the matrix of shape (outputs, inputs) (as ``torch.nn.Linear.weight``).
    biases : sequence of ndarray
        Per layer, shape (outputs,).

    Raises
    ------
    ValueError
        No layer, shapes that do not chain from 18 inputs to 3 outputs, non-finite values.
    """

    def __init__(
        self, weights: Sequence[NDArray[np.float64]], biases: Sequence[NDArray[np.float64]]
    ) -> None:
        self.weights = [np.array(w, dtype=float) for w in weights]
        self.biases = [np.array(b, dtype=float) for b in biases]
        if not self.weights or len(self.weights) != len(self.biases):
            raise ValueError("a network needs one bias per weight matrix, and one layer at least")
        inputs = 3 * len(RESIDUAL_BLOCKS)
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if w.ndim != 2 or w.shape[1] != inputs or b.shape != (w.shape[0],):
                raise ValueError(
                    f"layer {i}: weights {w.shape} and bias {b.shape} do not take {inputs} inputs"
                )
            if not (np.isfinite(w).all() and np.isfinite(b).all()):
                raise ValueError(f"layer {i} has non-finite weights")
            inputs = w.shape[0]
        if inputs != 3:
            raise ValueError(f"the network must end in 3 outputs (one per motor), got {inputs}")

    def __call__(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """π(x) ∈ [−1, 1]³ for an observation of shape (18,) (or (n, 18) → (n, 3))."""
        h = np.asarray(x, dtype=float)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ w.T + b
            if i < last:
                h = np.tanh(h)
        return np.clip(h, -1.0, 1.0)

    @classmethod
    def zero(cls, hidden: Sequence[int] = (64, 64), seed: int = 0) -> Network:
        """An untrained network whose output is exactly zero (its last layer zero)."""
        rng = np.random.default_rng(seed)
        sizes = [3 * len(RESIDUAL_BLOCKS), *hidden, 3]
        weights = [rng.normal(0, 1 / np.sqrt(n), (m, n)) for n, m in itertools.pairwise(sizes)]
        weights[-1][:] = 0.0
        return cls(weights, [np.zeros(m) for m in sizes[1:]])


class ResidualPolicy(Controller):
    """A classical controller plus a bounded, learned residual voltage (module docstring).

    Parameters
    ----------
    base : Controller
        The classical controller, updated every control period.
    network : callable
        The residual policy: the observation of `residual_observation` → three numbers in
        [−1, 1] (a `Network`).
    scale : float
        The residual's bound as a fraction of V_max, in (0, 1].
    every : int
        Control periods per policy decision (≥ 1); the residual is held in between.
    """

    name = "residual"

    def __init__(
        self,
        base: Controller,
        network: Callable[[NDArray[np.float64]], NDArray[np.float64]],
        *,
        scale: float = 0.2,
        every: int = 10,
    ) -> None:
        if not isinstance(base, Controller):
            raise ValueError(f"ResidualPolicy base must be a Controller, got {base!r}")
        if not callable(network):
            raise ValueError(f"ResidualPolicy network must be callable, got {network!r}")
        self.base = base
        self.network = network
        self.scale = check_number("ResidualPolicy", "scale", scale, low=0.0)
        if not 0.0 < self.scale <= 1.0:
            raise ValueError(f"ResidualPolicy scale must be in (0, 1] (of V_max), got {scale!r}")
        self.every = check_integer("ResidualPolicy", "every", every, low=1)
        self._k = 0
        self._residual = np.zeros(3)

    def reset(self, control_period: float, v_max: float) -> None:
        super().reset(control_period, v_max)
        self.base.reset(control_period, v_max)
        self._k = 0
        self._residual = np.zeros(3)

    def update(self, obs: Observation) -> NDArray[np.float64]:
        voltage = self.base.update(obs)
        if self._k % self.every == 0:
            o = residual_observation(
                obs.theta, obs.omega, obs.theta_des, obs.omega_des, obs.alpha_des, obs.voltage_ff
            )
            action = np.asarray(self.network(o), dtype=float)
            if action.shape != (3,) or not np.isfinite(action).all():
                raise ValueError(f"the residual policy returned {action!r}, not 3 finite numbers")
            self._residual = self.scale * self.v_max * np.clip(action, -1.0, 1.0)
        self._k += 1
        return voltage + self._residual

    def describe(self) -> dict:
        out = super().describe()
        out["base"] = self.base.describe()
        return out
