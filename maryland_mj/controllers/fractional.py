"""Fractional-order operators s^α and their discrete realisations (docs/model.md §6).

- `oustaloup(alpha, wb, wh, n)`: Oustaloup's recursive filter, n pole/zero pairs in
  the band [ωb, ωh] (FOMCON's `oustafod(α, N, ωb, ωh)` with n = 2N + 1).
- `refined_oustaloup(alpha, wb, wh, n, b=10, d=9)`: Xue's refined filter (FOMCON's
  `new_fod`), better at the band edges.
- `grunwald_letnikov_weights(alpha, n)`: w_0 = 1, w_j = (1 − (α+1)/j) w_{j−1}.

Filters stay as zeros/poles/gain (`scipy.signal.ZerosPolesGain`) and are realised
discretely by the bilinear transform of each root (never a long polynomial), then
as a cascade of second-order sections written as one block state space. Bilinear maps
the open left half-plane into the unit disc, so the realisation is stable for any
sample period; ωh is capped at 2/Ts so that the band stays below the warping region.
"""

from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:  # SciPy's signal and python-control load when first used (2 s at start-up)
    import control
    from scipy import signal

__all__ = [
    "DiscreteStateSpace",
    "GrunwaldLetnikov",
    "cascade",
    "discretize",
    "grunwald_letnikov_weights",
    "oustaloup",
    "refined_oustaloup",
]


def _check_band(alpha: float, wb: float, wh: float, n: int, *, signed: bool) -> None:
    lo = -1.0 if signed else 0.0
    if not (lo < alpha < 1.0) or alpha == 0.0:
        allowed = "0 < |alpha| < 1" if signed else "0 < alpha < 1"
        raise ValueError(f"fractional order alpha must satisfy {allowed}, got {alpha!r}")
    if not (0.0 < wb < wh) or not math.isfinite(wh):
        raise ValueError(f"band must satisfy 0 < wb < wh < inf (rad/s), got wb={wb!r}, wh={wh!r}")
    if int(n) != n or n < 1:
        raise ValueError(f"number of pole/zero pairs n must be a positive integer, got {n!r}")


def _oustaloup_roots(alpha: float, wb: float, wh: float, n: int) -> tuple[NDArray, NDArray]:
    k = np.arange(1, n + 1)
    wu = math.sqrt(wh / wb)
    zeros = wb * wu ** ((2 * k - 1 - alpha) / n)
    poles = wb * wu ** ((2 * k - 1 + alpha) / n)
    return zeros, poles


def oustaloup(alpha: float, wb: float, wh: float, n: int) -> signal.ZerosPolesGain:
    """Oustaloup's approximation of s^α on [ωb, ωh], continuous time.

    Zeros at −ω'_k, ω'_k = ωb ω_u^((2k−1−α)/n); poles at −ω_k, ω_k = ωb ω_u^((2k−1+α)/n);
    ω_u = √(ωh/ωb); gain ωh^α; k = 1…n.

    Parameters
    ----------
    alpha : float
        Order, 0 < |α| < 1.
    wb, wh : float
        Band edges (rad/s), 0 < wb < wh.
    n : int
        Pole/zero pairs (FOMCON's N is (n − 1)/2).

    Returns
    -------
    scipy.signal.ZerosPolesGain
    """
    _check_band(alpha, wb, wh, n, signed=True)
    from scipy import signal

    zeros, poles = _oustaloup_roots(alpha, wb, wh, int(n))
    return signal.ZerosPolesGain(-zeros, -poles, wh**alpha)


def refined_oustaloup(
    alpha: float, wb: float, wh: float, n: int, b: float = 10.0, d: float = 9.0
) -> signal.ZerosPolesGain:
    """Xue's refined Oustaloup filter of s^α on [ωb, ωh] (rad/s), 0 < α < 1.

    (d ωh/b)^α · (d s² + b ωh s)/(d(1−α) s² + b ωh s + d α) · Π_k (s + ω'_k)/(s + ω_k),
    with Oustaloup's ω'_k, ω_k (docs/model.md §6, FOMCON's `new_fod`). Two properties to know:
    its DC gain is zero (the zero at s = 0), and inside the band its gain is off by the
    constant factor (d/b)^α — the product already approximates (s/ωh)^α, so the prefactor
    (d ωh/b)^α leaves (d/b)^α s^α: −0.46 dB at α = 0.5 with b = 10, d = 9. The formula is
    kept as published; `FOPID(method="refined")` divides the factor out.

    Parameters
    ----------
    alpha : float
        Order, 0 < α < 1.
    wb, wh : float
        Band edges (rad/s), 0 < wb < wh.
    n : int
        Oustaloup pole/zero pairs.
    b, d : float
        Xue's weights (> 0).

    Returns
    -------
    scipy.signal.ZerosPolesGain
    """
    _check_band(alpha, wb, wh, n, signed=False)
    if not (b > 0 and d > 0):
        raise ValueError(f"refined Oustaloup needs b > 0 and d > 0, got b={b!r}, d={d!r}")
    zeros, poles = _oustaloup_roots(alpha, wb, wh, int(n))
    quad_zeros = np.array([0.0, -b * wh / d])
    quad_poles = np.roots([d * (1.0 - alpha), b * wh, d * alpha])
    gain = (d * wh / b) ** alpha * d / (d * (1.0 - alpha))
    from scipy import signal

    return signal.ZerosPolesGain(
        np.concatenate([-zeros, quad_zeros]), np.concatenate([-poles, quad_poles]), gain
    )


def grunwald_letnikov_weights(alpha: float, n: int) -> NDArray[np.float64]:
    """The first n Grünwald–Letnikov weights of order α: w_0 = 1, w_j = (1 − (α+1)/j) w_{j−1}.

    They equal (−1)^j C(α, j) = Γ(j − α)/(Γ(−α) Γ(j + 1)).

    Parameters
    ----------
    alpha : float
        Order.
    n : int
        Number of weights, ≥ 1.

    Returns
    -------
    ndarray, shape (n,)
    """
    if int(n) != n or n < 1:
        raise ValueError(f"number of weights n must be a positive integer, got {n!r}")
    j = np.arange(1, int(n))
    return np.concatenate([[1.0], np.cumprod(1.0 - (alpha + 1.0) / j)])


def gamma_weights(alpha: float, n: int) -> NDArray[np.float64]:
    """Reference for the GL weights from the Gamma function (α not a non-negative integer)."""
    from scipy import special

    j = np.arange(int(n), dtype=float)
    log = special.gammaln(j - alpha) - special.gammaln(j + 1.0) - special.gammaln(-alpha)
    sign = special.gammasgn(j - alpha) * special.gammasgn(-alpha)
    return sign * np.exp(log)


class DiscreteStateSpace:
    """A SISO discrete filter x⁺ = A x + B u, y = C x + D u run on 3 channels at once."""

    def __init__(self, a: ArrayLike, b: ArrayLike, c: ArrayLike, d: float, dt: float) -> None:
        self.a = np.asarray(a, dtype=float)
        self.b = np.asarray(b, dtype=float).reshape(-1)
        self.c = np.asarray(c, dtype=float).reshape(-1)
        self.d = float(d)
        self.dt = float(dt)
        self._at = np.ascontiguousarray(self.a.T)
        self.x = np.zeros((3, self.a.shape[0]))

    @property
    def order(self) -> int:
        return self.a.shape[0]

    def reset(self) -> None:
        self.x = np.zeros((3, self.order))

    def step(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """Output for input u (shape (3,)), then advance the state."""
        y = self.x @ self.c + self.d * u
        self.x = self.x @ self._at + u[:, None] * self.b
        return y

    def to_control(self) -> control.StateSpace:
        """The filter as a discrete python-control `StateSpace` (one channel)."""
        import control

        return control.ss(self.a, self.b.reshape(-1, 1), self.c.reshape(1, -1), self.d, dt=self.dt)

    def frequency_response(self, w: ArrayLike) -> NDArray[np.complex128]:
        """H(e^{jωTs}) at angular frequencies w (rad/s), evaluated by python-control."""
        import control

        w = np.atleast_1d(np.asarray(w, dtype=float))
        return control.frequency_response(self.to_control(), w).complex.reshape(-1)


def cascade(first: DiscreteStateSpace, second: DiscreteStateSpace) -> DiscreteStateSpace:
    """`first` followed by `second` (same sample period), as one state space.

    The series interconnection is python-control's (`control.series`), built on the
    state-space matrices: no polynomial is ever formed.
    """
    if first.dt != second.dt:
        raise ValueError(f"cannot cascade filters sampled at {first.dt} s and {second.dt} s")
    import control

    sys = control.series(first.to_control(), second.to_control())
    return DiscreteStateSpace(sys.A, sys.B, sys.C, float(sys.D[0, 0]), first.dt)


def _sections(zpk: signal.ZerosPolesGain, dt: float) -> NDArray[np.float64]:
    from scipy import signal

    z, p, k = signal.bilinear_zpk(zpk.zeros, zpk.poles, zpk.gain, fs=1.0 / dt)
    return signal.zpk2sos(z, p, k)


def discretize(zpk: signal.ZerosPolesGain, dt: float) -> DiscreteStateSpace:
    """Bilinear (Tustin) realisation of a proper continuous ZPK filter.

    Each root is mapped on its own (z = (1 + s dt/2)/(1 − s dt/2)), the discrete roots
    are grouped into second-order sections, and the cascade is written as one block
    lower-triangular state space (each section in transposed direct form II).

    Parameters
    ----------
    zpk : scipy.signal.ZerosPolesGain
        Continuous, proper (no more zeros than poles).
    dt : float
        Sample period (s).

    Returns
    -------
    DiscreteStateSpace
    """
    if not dt > 0:
        raise ValueError(f"sample period must be > 0 s, got {dt!r}")
    if len(zpk.zeros) > len(zpk.poles):
        raise ValueError("filter is improper (more zeros than poles); cannot realise it")
    sos = _sections(zpk, dt)
    blocks = []
    for b0, b1, b2, _a0, a1, a2 in sos:
        # Transposed direct form II of (b0 + b1 q⁻¹ + b2 q⁻²)/(1 + a1 q⁻¹ + a2 q⁻²).
        a = np.array([[-a1, 1.0], [-a2, 0.0]])
        b = np.array([b1 - a1 * b0, b2 - a2 * b0])
        c = np.array([1.0, 0.0])
        blocks.append((a, b, c, b0))
    n = 2 * len(blocks)
    big_a, big_b = np.zeros((n, n)), np.zeros(n)
    big_c, big_d = np.zeros(n), 1.0
    # Cascade: u_1 = u, u_{i+1} = y_i = C_i x_i + D_i u_i.
    in_c, in_d = np.zeros(n), 1.0  # u_i = in_c · x + in_d · u
    for i, (a, b, c, d) in enumerate(blocks):
        s = slice(2 * i, 2 * i + 2)
        big_a[s] += np.outer(b, in_c)
        big_a[s, s] += a
        big_b[s] = b * in_d
        out_c = d * in_c
        out_c[s] += c
        in_c, in_d = out_c, d * in_d
    big_c, big_d = in_c, in_d
    return DiscreteStateSpace(big_a, big_b, big_c, big_d, dt)


def cap_band(wh: float, dt: float) -> float:
    """ωh limited to 2/Ts (rad/s), with a warning when the cap applies."""
    limit = 2.0 / dt
    if wh > limit:
        warnings.warn(
            f"upper band edge wh={wh:g} rad/s exceeds 2/Ts={limit:g} rad/s; capped",
            stacklevel=3,
        )
        return limit
    return wh


class GrunwaldLetnikov:
    """Short-memory Grünwald–Letnikov operator: D^α e(t_k) ≈ Ts^(−α) Σ_{j<L} w_j e_{k−j}.

    Three channels at once; per step cost O(L) with a ring buffer (no shifting).

    Parameters
    ----------
    alpha : float
        Order.
    dt : float
        Sample period Ts (s).
    memory : int
        L, the samples remembered (the "short memory principle"), ≥ 2.
    """

    def __init__(self, alpha: float, dt: float, memory: int = 1000) -> None:
        if not dt > 0:
            raise ValueError(f"sample period must be > 0 s, got {dt!r}")
        if int(memory) != memory or memory < 2:
            raise ValueError(f"GL memory must be an integer >= 2 samples, got {memory!r}")
        self.alpha, self.dt, self.memory = float(alpha), float(dt), int(memory)
        w = grunwald_letnikov_weights(alpha, self.memory) * dt ** (-alpha)
        # With the newest sample at buffer slot c, y = buf @ rev[M−1−c : 2M−1−c].
        self._rev = np.concatenate([w[::-1], w[::-1]])
        self.reset()

    def reset(self) -> None:
        self._buf = np.zeros((3, self.memory))
        self._k = 0

    def step(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        m = self.memory
        c = self._k % m
        self._buf[:, c] = u
        self._k += 1
        return self._buf @ self._rev[m - 1 - c : 2 * m - 1 - c]
