"""Fractional-order PI^λD^μ (paper eq. 21): V = KP e + KI D^(−λ) e + KD D^μ e."""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from .base import (
    BatchUpdate,
    Controller,
    JointController,
    Observation,
    SearchSpace,
    check_flag,
    check_integer,
    check_number,
)
from .fractional import (
    DiscreteStateSpace,
    GrunwaldLetnikov,
    cap_band,
    cascade,
    discretize,
    oustaloup,
    refined_oustaloup,
)
from .linear import LinearController, linear_batches, windup_held
from .pid import PID

__all__ = ["FOPID", "MAX_FILTER_ORDER", "MAX_GL_MEMORY", "METHODS", "ORDER_RANGE"]

METHODS = ("oustaloup", "refined", "gl")

MAX_FILTER_ORDER = 63
"""Largest Oustaloup order n (pole/zero pairs): the discrete filter is built through its
transfer function, whose coefficients stop being finite from about n = 80 at a 0.1 ms
control period (n = 100 at 1 ms); 63 is finite at 0.1–5 ms over bands up to 1e-5–1e6 rad/s."""

MAX_GL_MEMORY = 1_000_000
"""Largest Grünwald–Letnikov memory (samples, 1000 s at 1 ms): 48 MB and 3e6 multiply-adds per
control period; raise it here for longer memories."""

ORDER_RANGE = (0.0, 2.0)
"""λ and μ lie in [0, 2) (PI^λD^μ is defined for 0 < λ, μ < 2; 0 and 1 are exact)."""

# FOPID(method="refined") divides out the published refined filter's in-band gain (d/b)^α.
_REFINED_B, _REFINED_D = 10.0, 9.0


def _exact_operator(alpha: float, dt: float) -> DiscreteStateSpace | None:
    """s^0 (identity) and s^1 (backward difference) as state spaces; None otherwise."""
    if alpha == 0.0:
        return DiscreteStateSpace(np.zeros((0, 0)), np.zeros(0), np.zeros(0), 1.0, dt)
    if alpha == 1.0:
        return DiscreteStateSpace([[0.0]], [1.0], [-1.0 / dt], 1.0 / dt, dt)
    return None


def _order_ok(value: float) -> bool:
    return ORDER_RANGE[0] <= value < ORDER_RANGE[1]


class FOPID(LinearController):
    """PI^λD^μ (eq. 21) per joint, output in volts.

    The integral term is realised as s^(1−λ)/s — a fractional derivative of order
    1 − λ followed by a true (backward Euler) integrator — so integral action remains
    whatever the approximation's low band edge. Orders 0 and 1 are exact (identity;
    backward difference), so λ = μ = 1 is the `PID` exactly. Anti-windup clamps the
    integrator while the output is saturated and the error pushes further.

    Parameters
    ----------
    kp, ki, kd : float
        Gains (V per unit error, per unit error·s^λ, per unit error/s^μ).
    lam, mu : float
        Integral and derivative orders λ, μ in [0, 2) (`ORDER_RANGE`). Orders above 1
        are s^(λ−1) integrals or s·s^(μ−1) derivatives of the same realisation.
    error : {"speed", "position"}
        e = θ̇_d − θ̇ (the paper's) or e = θ_d − θ.
    method : {"oustaloup", "refined", "gl"}
        Realisation of D^μ and s^(1−λ): Oustaloup's filter (n pairs on [wb, wh]),
        Xue's refined filter (its constant (d/b)^α in-band gain error divided out; its
        zero at s = 0 would cancel the integrator, so the integral's s^(1−λ) stays
        plain Oustaloup), or Grünwald–Letnikov with `memory` samples.
    wb, wh : float
        Approximation band (rad/s); wh is capped at 2/Ts.
    n : int
        Oustaloup pole/zero pairs.
    memory : int
        Grünwald–Letnikov memory (samples).
    anti_windup : bool
        Clamp the integrator while saturated and the error pushes further.
    feedforward : bool
        Add the model-based voltage ``obs.voltage_ff`` (not in the paper).

    Raises
    ------
    ValueError
        An unknown method or error signal, an order outside [0, 2), a non-finite gain, a
        flag that is not True or False.
    """

    name = "fopid"

    # The PID's gain bounds, and orders over (nearly) all of (0, 2).
    search_space: ClassVar[dict[str, SearchSpace]] = {
        error: {**space, "lam": ("lin", 0.02, 1.98), "mu": ("lin", 0.02, 1.98)}
        for error, space in PID.search_space.items()
    }
    # λ = μ = 1 is the PID exactly (tested): the tuning starts one search from its optimum.
    special_case: ClassVar[tuple[type, dict[str, float]]] = (PID, {"lam": 1.0, "mu": 1.0})

    def __init__(
        self,
        kp: float = 0.0,
        ki: float = 0.0,
        kd: float = 0.0,
        lam: float = 1.0,
        mu: float = 1.0,
        *,
        error: str = "speed",
        method: str = "oustaloup",
        wb: float = 1e-2,
        wh: float = 1e3,
        n: int = 11,
        memory: int = 1000,
        anti_windup: bool = True,
        feedforward: bool = False,
    ) -> None:
        super().__init__(error=error)
        if method not in METHODS:
            raise ValueError(f"FOPID method must be one of {METHODS}, got {method!r}")
        self.kp, self.ki, self.kd = (
            check_number("FOPID", k, v)
            for k, v in zip("kp ki kd".split(), (kp, ki, kd), strict=True)
        )
        self.lam, self.mu = (check_number("FOPID", k, v) for k, v in (("lam", lam), ("mu", mu)))
        for label, value in (("lam", self.lam), ("mu", self.mu)):
            if not _order_ok(value):
                raise ValueError(f"FOPID {label} must lie in [0, 2), got {value!r}")
        self.wb = check_number("FOPID", "wb", wb, low=0.0)
        self.wh = check_number("FOPID", "wh", wh, low=0.0)
        if not 0 < self.wb < self.wh:
            raise ValueError(
                f"FOPID band must satisfy 0 < wb < wh (rad/s), got wb={wb!r}, wh={wh!r}"
            )
        self.n = check_integer("FOPID", "n", n, low=1)
        if self.n > MAX_FILTER_ORDER:
            raise ValueError(
                f"FOPID n={self.n} exceeds the limit of {MAX_FILTER_ORDER} "
                "(controllers.fopid.MAX_FILTER_ORDER; a higher order gives no finite filter)"
            )
        self.memory = check_integer("FOPID", "memory", memory, low=2)
        if self.memory > MAX_GL_MEMORY:
            raise ValueError(
                f"FOPID memory={self.memory} samples exceeds the limit of {MAX_GL_MEMORY} "
                "(controllers.fopid.MAX_GL_MEMORY; each sample costs 3 x 16 bytes and "
                "3 multiply-adds per control period)"
            )
        self.method = method
        self.anti_windup = check_flag("FOPID", "anti_windup", anti_windup)
        self.feedforward = check_flag("FOPID", "feedforward", feedforward)

    def operator(self, alpha: float, dt: float, *, refined: bool = False):
        """The discrete realisation of s^α, −1 < α < 2, used by this controller.

        Orders 0 and 1 are exact; Grünwald–Letnikov takes any order directly; for the
        filters, 1 < α < 2 is s · s^(α−1), a backward difference in series with the
        fractional part.

        Parameters
        ----------
        alpha : float
            The order (negative: a fractional integral).
        dt : float
            Sample period (s).
        refined : bool
            Use the refined Oustaloup filter (0 < α < 1 part only).

        Returns
        -------
        DiscreteStateSpace or GrunwaldLetnikov
        """
        exact = _exact_operator(alpha, dt)
        if exact is not None:
            return exact
        if self.method == "gl":
            return GrunwaldLetnikov(alpha, dt, self.memory)
        if alpha > 1.0:
            fraction = self.operator(alpha - 1.0, dt, refined=refined)
            return cascade(_exact_operator(1.0, dt), fraction)
        wh = cap_band(self.wh, dt)
        if not refined:
            return discretize(oustaloup(alpha, self.wb, wh, self.n), dt)
        zpk = refined_oustaloup(alpha, self.wb, wh, self.n, _REFINED_B, _REFINED_D)
        zpk.gain *= (_REFINED_B / _REFINED_D) ** alpha
        return discretize(zpk, dt)

    def realisation(self, control_period: float):
        ts = control_period
        dop = self.operator(self.mu, ts, refined=self.method == "refined")
        iop = self.operator(1.0 - self.lam, ts)
        n1, n2 = dop.order, iop.order
        n = n1 + n2 + 1
        ki_ts = self.ki * ts
        # z = (x_D, x_I, I): u = KP e + I_k + KD y_D,  I_k = I_{k−1} + KI Ts y_I.
        a, b, c = np.zeros((n, n)), np.zeros(n), np.zeros(n)
        a[:n1, :n1], a[n1 : n1 + n2, n1 : n1 + n2] = dop.a, iop.a
        a[-1, n1 : n1 + n2], a[-1, -1] = ki_ts * iop.c, 1.0
        b[:n1], b[n1 : n1 + n2], b[-1] = dop.b, iop.b, ki_ts * iop.d
        c[:n1], c[n1 : n1 + n2], c[-1] = self.kd * dop.c, ki_ts * iop.c, 1.0
        d = self.kp + ki_ts * iop.d + self.kd * dop.d
        if not (np.isfinite(a).all() and np.isfinite(b).all() and np.isfinite(c).all()):
            raise ValueError(  # a band and period the order limit did not foresee
                f"FOPID n={self.n}: its {self.method} filter is not finite at a control "
                f"period of {ts:g} s (band {self.wb:g}-{self.wh:g} rad/s); lower n"
            )
        return a, b, c, d, n - 1

    def reset(self, control_period: float, v_max: float) -> None:
        if self.method != "gl":
            super().reset(control_period, v_max)
            return
        # Grünwald–Letnikov: an FIR of `memory` taps, run with ring buffers, not a state space.
        JointController.reset(self, control_period, v_max)
        self._dop = self.operator(self.mu, control_period)
        self._iop = self.operator(1.0 - self.lam, control_period)
        self._dop.reset()
        self._iop.reset()
        self._integral = [0.0, 0.0, 0.0]
        self._ki_ts = self.ki * self.control_period

    def update(self, obs: Observation) -> NDArray[np.float64]:
        if self.method != "gl":
            return super().update(obs)
        e = self.error(obs)
        previous, ki_ts, kp, kd = self._integral, self._ki_ts, self.kp, self.kd
        # Three joints as plain floats: the same IEEE operations in the same order as
        # I + KI·Ts·y_I and KP·e + I + KD·y_D on arrays, without their call overhead.
        y_i = self._iop.step(e).tolist()
        integral = [i + ki_ts * y for i, y in zip(previous, y_i, strict=True)]
        terms = zip(e.tolist(), integral, self._dop.step(e).tolist(), strict=True)
        u = np.array([kp * a + i + kd * y for a, i, y in terms])
        if self.feedforward:
            u = u + obs.voltage_ff
        if self.anti_windup:
            vmax = self.v_max
            values = u.tolist()
            if max(values) > vmax or min(values) < -vmax:
                held = (np.abs(u) > vmax) & (u * e > 0)
                new, old = np.array(integral), np.array(previous)
                u = u - np.where(held, new - old, 0.0)
                integral = np.where(held, old, new).tolist()
        self._integral = integral
        return u

    @property
    def integral(self) -> NDArray[np.float64]:
        if self.method == "gl":
            return np.array(self._integral)
        return super().integral

    @classmethod
    def batch(cls, controllers: Sequence[Controller]) -> list[BatchUpdate]:
        """Stacked updates: the state-space realisations as `LinearController`s, the
        Grünwald–Letnikov ones alike in operators, error signal, feed-forward and
        anti-windup together (none for a subclass with its own `update`)."""
        if cls.update is not FOPID.update:
            return []
        gl = [i for i, c in enumerate(controllers) if c.method == "gl"]
        ss = [i for i, c in enumerate(controllers) if c.method != "gl"]
        groups: dict[tuple, list[int]] = {}
        for i in gl:
            c = controllers[i]
            key = (_shape(c._dop), _shape(c._iop), c.error_signal, c.feedforward, c.anti_windup)
            groups.setdefault(key, []).append(i)
        return linear_batches(controllers, ss) + [
            _GrunwaldLetnikovBatch([controllers[i] for i in idx], idx) for idx in groups.values()
        ]


def _shape(op) -> tuple:
    """What operators must share to be stepped as one stack."""
    if isinstance(op, GrunwaldLetnikov):
        return ("gl", op.memory, op._k)
    return ("ss", op.order)


class _StackedOperators:
    """n operators of one shape (`_shape`) stepped at once; `put` gives their states back."""

    def __init__(self, ops: Sequence) -> None:
        self.ops = list(ops)
        self.gl = isinstance(ops[0], GrunwaldLetnikov)
        if self.gl:
            self.memory, self.k = ops[0].memory, ops[0]._k
            self.buf = np.stack([op._buf for op in ops])
            self.rev = np.stack([op._rev for op in ops])
        else:
            self.x = np.stack([op.x for op in ops])
            self.c = np.stack([op.c for op in ops])[:, :, None]
            self.d = np.array([[op.d] for op in ops])
            self.at = np.stack([op._at for op in ops])
            self.b = np.stack([op.b for op in ops])[:, None, :]

    def step(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """Each operator's `step` on its row of u (n, 3), the same products stacked."""
        if self.gl:
            m = self.memory
            c = self.k % m
            self.buf[:, :, c] = u
            self.k += 1
            return np.matmul(self.buf, self.rev[:, m - 1 - c : 2 * m - 1 - c, None])[:, :, 0]
        y = np.matmul(self.x, self.c)[:, :, 0] + self.d * u
        self.x = np.matmul(self.x, self.at) + u[:, :, None] * self.b
        return y

    def keep(self, mask: NDArray[np.bool_]) -> None:
        self.put()
        self.ops = [op for op, k in zip(self.ops, mask, strict=True) if k]
        names = ("buf", "rev") if self.gl else ("x", "c", "d", "at", "b")
        for name in names:
            setattr(self, name, getattr(self, name)[mask])

    def put(self) -> None:
        for i, op in enumerate(self.ops):
            if self.gl:
                op._buf, op._k = self.buf[i].copy(), self.k
            else:
                op.x = self.x[i].copy()


class _GrunwaldLetnikovBatch(BatchUpdate):
    """`FOPID.update` of n alike Grünwald–Letnikov FOPIDs at once (same operations)."""

    def __init__(self, controllers: Sequence[FOPID], members: Sequence[int]) -> None:
        super().__init__(members)
        self.controllers = list(controllers)
        first = self.controllers[0]
        self.error, self.feedforward, self.anti_windup = (
            first.error,
            first.feedforward,
            first.anti_windup,
        )
        self._dop = _StackedOperators([c._dop for c in self.controllers])
        self._iop = _StackedOperators([c._iop for c in self.controllers])
        self._integral = np.array([c._integral for c in self.controllers])
        self._gains = {
            name: np.array([[getattr(c, name)] for c in self.controllers])
            for name in ("_ki_ts", "kp", "kd", "v_max")
        }

    def update(self, obs: Observation) -> NDArray[np.float64]:
        e = self.error(obs)
        g, previous = self._gains, self._integral
        integral = previous + g["_ki_ts"] * self._iop.step(e)
        u = g["kp"] * e + integral + g["kd"] * self._dop.step(e)
        if self.feedforward:
            u = u + obs.voltage_ff
        if self.anti_windup:
            held = windup_held(u, e, g["v_max"])
            if held.any():
                u = u - np.where(held, integral - previous, 0.0)
                integral = np.where(held, previous, integral)
        self._integral = integral
        return u

    def keep(self, mask: NDArray[np.bool_]) -> None:
        self.finish()
        self.controllers = [c for c, k in zip(self.controllers, mask, strict=True) if k]
        self.members = [i for i, k in zip(self.members, mask, strict=True) if k]
        self._dop.keep(mask)
        self._iop.keep(mask)
        self._integral = self._integral[mask]
        self._gains = {name: value[mask] for name, value in self._gains.items()}

    def finish(self) -> None:
        self._dop.put()
        self._iop.put()
        for c, integral in zip(self.controllers, self._integral, strict=True):
            c._integral = integral.tolist()
