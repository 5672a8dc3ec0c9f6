"""Linear controllers written as one discrete state space, run on three joints at once.

A PID or an Oustaloup PI^λD^μ is, between saturations, a linear filter from the error
e to the voltage u. Writing it as z⁺ = A z + B e, u = C z + D e (one matrix product per
update for all three joints) keeps the per-period cost to a handful of NumPy calls —
the runner's speed depends on it. One state is the integrator, I_{k−1}; u contains
I_k = I_{k−1} + ΔI_k with unit weight, so anti-windup (clamping) can hold it: while
|u| > v_max and u·e > 0, ΔI_k is removed from u and the integrator keeps its value.
"""

from __future__ import annotations

from abc import abstractmethod

import numpy as np
from numpy.typing import NDArray

from .base import JointController, Observation

__all__ = ["LinearController"]


class LinearController(JointController):
    """Base of controllers realised as one discrete state space (see module docstring)."""

    anti_windup: bool = True
    feedforward: bool = False

    @abstractmethod
    def realisation(self, control_period: float) -> tuple[NDArray, NDArray, NDArray, float, int]:
        """(A, B, C, D, integrator state index) of the controller at sample period Ts (s)."""

    def reset(self, control_period: float, v_max: float) -> None:
        super().reset(control_period, v_max)
        a, b, c, d, integ = self.realisation(control_period)
        a = np.asarray(a, dtype=float)
        n = a.shape[0]
        # Work on Z = [z | e] (3, n+1): then u = Z·[C; D] and z⁺ = Z·[Aᵀ; Bᵀ], two matrix
        # products per update for all three joints.
        self._next = np.zeros((n + 1, n + 1))
        self._next[:n, :n] = a.T
        self._next[n, :n] = np.asarray(b, dtype=float).reshape(-1)
        self._out = np.append(np.asarray(c, dtype=float).reshape(-1), float(d))
        self._integ = int(integ)
        self._z_and_e = np.zeros((3, n + 1))
        self._z_spare = np.zeros((3, n + 1))  # receives z⁺; the two swap every update

    def update(self, obs: Observation) -> NDArray[np.float64]:
        e = self.error(obs)
        z_and_e = self._z_and_e
        z_and_e[:, -1] = e
        # np.dot is the same BLAS product as `@` (bit for bit) with less call overhead,
        # and writes z⁺ into the spare buffer instead of a new array.
        u = np.dot(z_and_e, self._out)
        z_next = np.dot(z_and_e, self._next, self._z_spare)
        if self.feedforward:
            u = u + obs.voltage_ff
        if self.anti_windup:
            vmax = self.v_max
            values = u.tolist()  # plain floats: far cheaper than NumPy reductions on 3 items
            if max(values) > vmax or min(values) < -vmax:
                held = (np.abs(u) > vmax) & (u * e > 0)
                i = self._integ
                u = u - np.where(held, z_next[:, i] - z_and_e[:, i], 0.0)
                z_next[:, i] = np.where(held, z_and_e[:, i], z_next[:, i])
        self._z_and_e, self._z_spare = z_next, z_and_e
        return u

    @property
    def integral(self) -> NDArray[np.float64]:
        """The integrator state I_{k−1} of each joint (V)."""
        return self._z_and_e[:, self._integ].copy()
