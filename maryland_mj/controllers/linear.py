"""Linear controllers written as one discrete state space, run on three joints at once.

A PID or an Oustaloup PI^λD^μ is, between saturations, a linear filter from the error
e to the voltage u. Writing it as z⁺ = A z + B e, u = C z + D e (one matrix product per
update for all three joints) keeps the per-period cost to a handful of NumPy calls —
the runner's speed depends on it. One state is the integrator, I_{k−1}; u contains
I_k = I_{k−1} + ΔI_k with unit weight, so anti-windup (clamping) can hold it: while
|u| > v_max and u·e > 0, ΔI_k is removed from u and the integrator keeps its value.

In a batch (`Controller.batch`) the members' matrices are stacked, (n, ·, ·), and each
product is one stacked `np.matmul`: NumPy runs the same BLAS product on every member
as `np.dot` does on one, so the bits are those of the members' own updates.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from .base import BatchUpdate, Controller, JointController, Observation

__all__ = ["LinearBatch", "LinearController", "linear_batches", "saturated", "windup_held"]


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

    @classmethod
    def batch(cls, controllers: Sequence[Controller]) -> list[BatchUpdate]:
        """Stacked updates of controllers alike in state size, integrator, error signal,
        feed-forward and anti-windup (none for a subclass with its own `update`)."""
        if cls.update is not LinearController.update:
            return []
        return linear_batches(controllers, range(len(controllers)))


def linear_batches(controllers: Sequence, members: Sequence[int]) -> list[BatchUpdate]:
    """`LinearBatch`es of `controllers[i]`, i in `members`, grouped by what they share."""
    groups: dict[tuple, list[int]] = {}
    for i in members:
        c = controllers[i]
        key = (c._next.shape[0], c._integ, c.error_signal, c.feedforward, c.anti_windup)
        groups.setdefault(key, []).append(i)
    return [LinearBatch([controllers[i] for i in idx], idx) for idx in groups.values()]


def saturated(u: NDArray[np.float64], vmax: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Rows of u (n, 3) beyond ±vmax (n, 1), decided as `update` decides one row.

    `update` compares Python's max and min of the row, which a NaN can hide from;
    rows with a NaN are decided that way, the others at once.
    """
    out = (u > vmax).any(axis=1) | (u < -vmax).any(axis=1)
    for row in np.flatnonzero(np.isnan(u).any(axis=1)):
        values, limit = u[row].tolist(), float(vmax[row, 0])
        out[row] = max(values) > limit or min(values) < -limit
    return out


def windup_held(
    u: NDArray[np.float64], e: NDArray[np.float64], vmax: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """Where (n, 3) the clamping holds the integrator: saturated rows, |u| > vmax and u·e > 0."""
    return saturated(u, vmax)[:, None] & (np.abs(u) > vmax) & (u * e > 0)


class LinearBatch(BatchUpdate):
    """`LinearController.update` of n alike controllers at once, their matrices stacked."""

    def __init__(self, controllers: Sequence[LinearController], members: Sequence[int]) -> None:
        super().__init__(members)
        self.controllers = list(controllers)
        first = self.controllers[0]
        self.error = first.error  # the error signal is one of the group's keys
        self.feedforward, self.anti_windup, self._integ = (
            first.feedforward,
            first.anti_windup,
            first._integ,
        )
        self._next = np.stack([c._next for c in self.controllers])
        self._out = np.stack([c._out for c in self.controllers])[:, :, None]
        self._z_and_e = np.stack([c._z_and_e for c in self.controllers])
        self._z_spare = np.empty_like(self._z_and_e)
        self._vmax = np.array([[c.v_max] for c in self.controllers])
        self._vmax_min = float(self._vmax.min())

    def update(self, obs: Observation) -> NDArray[np.float64]:
        e = self.error(obs)
        z_and_e = self._z_and_e
        z_and_e[:, :, -1] = e
        u = np.matmul(z_and_e, self._out)[:, :, 0]
        z_next = np.matmul(z_and_e, self._next, out=self._z_spare)
        if self.feedforward:
            u = u + obs.voltage_ff
        # Nothing beyond the smallest ±vmax (and no NaN, which fails the comparison): no
        # clamping, decided in two NumPy calls instead of the row-wise rule's dozen.
        if self.anti_windup and not np.abs(u).max() <= self._vmax_min:
            held = windup_held(u, e, self._vmax)
            if held.any():
                i = self._integ
                u = u - np.where(held, z_next[:, :, i] - z_and_e[:, :, i], 0.0)
                z_next[:, :, i] = np.where(held, z_and_e[:, :, i], z_next[:, :, i])
        self._z_and_e, self._z_spare = z_next, z_and_e
        return u

    def keep(self, mask: NDArray[np.bool_]) -> None:
        self.finish()
        self.controllers = [c for c, k in zip(self.controllers, mask, strict=True) if k]
        self.members = [i for i, k in zip(self.members, mask, strict=True) if k]
        for name in ("_next", "_out", "_z_and_e", "_z_spare", "_vmax"):
            setattr(self, name, getattr(self, name)[mask])
        self._vmax_min = float(self._vmax.min()) if self._vmax.size else np.inf

    def finish(self) -> None:
        for c, z in zip(self.controllers, self._z_and_e, strict=True):
            c._z_and_e = z.copy()
