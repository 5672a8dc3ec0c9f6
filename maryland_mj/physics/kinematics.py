"""Kinematics of the Maryland manipulator (paper eqs. 1–5, docs/model.md §1, §3).

Pure NumPy, vectorised over leading axes: `p` has shape (..., 3) in metres, `theta`
shape (..., 3) in radians (θ_i of limbs 1, 2, 3 at φ_i = 0°, 120°, 240°, in that order
along the last axis). The MuJoCo state of a platform pose is `model.state_from_platform`.

Conventions: limb frame i has x_i radially outward through A_i, z_i = z and
y_i = z × x_i. In it, c_i = C_i − A_i = R_iᵀ p + (r − h, 0, 0). The paper prints
`h − r` (eqs. 3, 14–16); with h the base radius the geometry gives `r − h`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .params import Params

__all__ = [
    "LIMB_ANGLES",
    "LimbGeometry",
    "LimbState",
    "forward",
    "inverse",
    "jacobian",
    "limb_geometry",
    "limb_rotations",
    "limb_state",
]

LIMB_ANGLES = np.deg2rad([0.0, 120.0, 240.0])
"""φ_i, the limbs' angles about the vertical axis (rad)."""

# Tolerance on the IK's cosine: beyond it the pose is unreachable.
_REACH_EPS = 1e-12


def limb_rotations() -> NDArray[np.float64]:
    """R_i (3, 3, 3): columns are x_i, y_i, z_i of limb frame i in world coordinates."""
    c, s = np.cos(LIMB_ANGLES), np.sin(LIMB_ANGLES)
    rot = np.zeros((3, 3, 3))
    rot[:, 0, 0], rot[:, 1, 0] = c, s
    rot[:, 0, 1], rot[:, 1, 1] = -s, c
    rot[:, 2, 2] = 1.0
    return rot


_ROT = limb_rotations()
# (3 limbs · 3, 3): stacked so that one matrix product maps world vectors to all limb frames.
_TO_LIMBS = np.ascontiguousarray(_ROT.transpose(1, 0, 2).reshape(3, 9))


def to_limb_frames(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """World vectors (..., 3) expressed in each limb frame: (..., 3 limbs, 3) = R_iᵀ v."""
    return (v @ _TO_LIMBS).reshape(*v.shape[:-1], 3, 3)


def to_world(u: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-limb vectors (..., 3 limbs, 3) in limb frames back to world coordinates: R_i u_i."""
    out = np.empty_like(u)
    for i in range(3):
        out[..., i, :] = u[..., i, :] @ _ROT[i].T
    return out


def _params(params: Params | None) -> Params:
    return Params() if params is None else params


def limb_vectors(p: ArrayLike, params: Params | None = None) -> NDArray[np.float64]:
    """c_i = C_i − A_i in limb frame i (eq. 3 with the sign fixed), shape (..., 3 limbs, 3)."""
    params = _params(params)
    p = np.asarray(p, dtype=float)
    c = to_limb_frames(p)
    c[..., 0] += params.r - params.h
    return c


def _unreachable(p: NDArray, bad: NDArray, what: str) -> ValueError:
    idx = np.argwhere(bad)[0]
    point = p[tuple(idx[:-1])]
    limb = int(idx[-1]) + 1  # limbs are numbered 1, 2, 3 (docs/model.md)
    where = f" (sample {tuple(int(i) for i in idx[:-1])})" if idx.size > 1 else ""
    return ValueError(
        f"platform position p=({point[0]:.6g}, {point[1]:.6g}, {point[2]:.6g}) m{where} is "
        f"unreachable by limb {limb}: {what}"
    )


def _solve_inverse(p: NDArray[np.float64], params: Params) -> tuple[NDArray, NDArray]:
    """θ (..., 3) and c_i (..., 3, 3) for a checked position array p (m)."""
    if p.shape[-1:] != (3,):
        raise ValueError(f"platform position must have shape (..., 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("platform position contains NaN or inf")
    c = limb_vectors(p, params)
    cx, cz = c[..., 0], c[..., 2]
    k = (np.sum(c * c, axis=-1) + params.a**2 - params.b**2) / (2.0 * params.a)
    rho = np.hypot(cx, cz)
    with np.errstate(divide="ignore", invalid="ignore"):
        cosine = k / rho
    bad = ~(np.abs(cosine) <= 1.0 - _REACH_EPS)
    if np.any(bad):
        raise _unreachable(
            p, bad, f"|C_i - B_i| = b = {params.b} m has no solution for the input angle"
        )
    return np.arctan2(cz, cx) - np.arccos(cosine), c


def inverse(p: ArrayLike, params: Params | None = None) -> NDArray[np.float64]:
    """Input-link angles θ_i for a platform position, eqs. 2–5, elbow outward.

    Per limb, |c_i − a(cos θ, 0, sin θ)| = b gives c_x cos θ + c_z sin θ = K with
    K = (|c|² + a² − b²)/(2a); the outward branch has the knee B_i outside the line
    A_i C_i, i.e. c_x sin θ − c_z cos θ < 0.

    Parameters
    ----------
    p : array_like, shape (..., 3)
        Platform position (m).
    params : Params, optional
        Geometry (default: `Params()`).

    Returns
    -------
    ndarray, shape (..., 3)
        θ_i (rad), limbs 1, 2, 3.

    Raises
    ------
    ValueError
        p has the wrong shape, is not finite, or is unreachable (the message names the
        point, the sample and the limb).
    """
    return _solve_inverse(np.asarray(p, dtype=float), _params(params))[0]


def knee_positions(theta: ArrayLike, params: Params | None = None) -> NDArray[np.float64]:
    """B_i in world coordinates (m), shape (..., 3 limbs, 3)."""
    params = _params(params)
    theta = np.asarray(theta, dtype=float)
    local = np.stack(
        [params.h + params.a * np.cos(theta), np.zeros_like(theta), params.a * np.sin(theta)],
        axis=-1,
    )
    return to_world(local)


def forward(
    theta: ArrayLike,
    params: Params | None = None,
    *,
    tol: float = 1e-14,
    max_iter: int = 50,
    invalid: str = "raise",
) -> NDArray[np.float64]:
    """Platform position for input angles: the intersection of three spheres.

    |p + r e_i − B_i| = b for the three limbs; the solution above the knees is taken
    (the manipulator's working branch). Closed form, refined by Newton to `tol`.

    Parameters
    ----------
    theta : array_like, shape (..., 3)
        Input-link angles θ_i (rad).
    params : Params, optional
        Geometry (default: `Params()`).
    tol : float
        Newton stops once every residual ½(|p − centre_i|² − b²) is below tol·b (m²).
    max_iter : int
        Newton iterations at most.
    invalid : {"raise", "nan"}
        What angles the rods cannot join give: ValueError, or NaN positions.

    Returns
    -------
    ndarray, shape (..., 3)
        Platform position p (m).
    """
    params = _params(params)
    theta = np.asarray(theta, dtype=float)
    if theta.shape[-1:] != (3,):
        raise ValueError(f"input angles must have shape (..., 3), got {theta.shape}")
    # Shift each knee inward by r: then |p − centre_i| = b.
    centres = knee_positions(theta, params) - params.r * _ROT[:, :, 0]
    c1, c2, c3 = centres[..., 0, :], centres[..., 1, :], centres[..., 2, :]
    ex = c2 - c1
    d = np.linalg.norm(ex, axis=-1, keepdims=True)
    ex = ex / d
    i = np.sum(ex * (c3 - c1), axis=-1, keepdims=True)
    ey = c3 - c1 - i * ex
    j = np.linalg.norm(ey, axis=-1, keepdims=True)
    ey = ey / j
    ez = np.cross(ex, ey)
    x = d / 2.0
    y = (i**2 + j**2 - 2.0 * i * x) / (2.0 * j)
    z2 = params.b**2 - x**2 - y**2
    bad = ~(z2 >= 0)
    if np.any(bad):
        if invalid == "raise":
            raise ValueError("input angles admit no platform position: the three rods cannot meet")
        z2 = np.where(bad, np.nan, z2)
    z = np.sqrt(z2)
    # Pick the branch with the larger world height.
    sign = np.where(ez[..., 2:3] >= 0, 1.0, -1.0)
    p = c1 + x * ex + y * ey + sign * z * ez
    good = ~bad[..., 0]
    for _ in range(max_iter):
        diff = p[..., None, :] - centres
        resid = 0.5 * (np.sum(diff * diff, axis=-1) - params.b**2)
        if not np.any(good) or np.max(np.abs(resid[good])) < tol * params.b:
            break
        diff = np.where(good[..., None, None], diff, np.eye(3))
        resid = np.where(good[..., None], resid, 0.0)
        p = p - np.linalg.solve(diff, resid[..., None])[..., 0]
    return p


@dataclass(frozen=True)
class LimbGeometry:
    """The closure vectors of every limb at a platform position, in limb frames.

    Arrays have shape (..., 3 limbs, 3) except `theta` (..., 3 limbs). With
    Γ_i = |u_i|² − b² = 0 they give the Jacobian, the joint rates and the oracle's
    constraint gradients.
    """

    theta: NDArray[np.float64]
    """Input-link angles θ_i (rad)."""
    c: NDArray[np.float64]
    """c_i = C_i − A_i (m)."""
    e: NDArray[np.float64]
    """Unit vector along the input link, (cos θ, 0, sin θ)."""
    de: NDArray[np.float64]
    """de/dθ = (−sin θ, 0, cos θ)."""
    u: NDArray[np.float64]
    """The rod vector u_i = C_i − B_i = c_i − a e_i (m)."""


def limb_geometry(p: ArrayLike, params: Params | None = None) -> LimbGeometry:
    """θ, c, e, e′ and u of every limb at platform position p (m), shape (..., 3)."""
    params = _params(params)
    theta, c = _solve_inverse(np.asarray(p, dtype=float), params)
    zero = np.zeros_like(theta)
    e = np.stack([np.cos(theta), zero, np.sin(theta)], axis=-1)
    de = np.stack([-np.sin(theta), zero, np.cos(theta)], axis=-1)
    return LimbGeometry(theta=theta, c=c, e=e, de=de, u=c - params.a * e)


def jacobian(p: ArrayLike, params: Params | None = None) -> NDArray[np.float64]:
    """The Jacobian J(p) with θ̇ = J ṗ, from Γ_i = |u_i|² − b² = 0.

    Parameters
    ----------
    p : array_like, shape (..., 3)
        Platform position (m).
    params : Params, optional
        Geometry (default: `Params()`).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        J (rad/m); row i maps ṗ to θ̇_i.
    """
    params = _params(params)
    g = limb_geometry(p, params)
    # u·ċ = a θ̇ (u·e'), ċ = R_iᵀ ṗ  =>  row i of J is R_i u_i / (a u_i·e'_i).
    return to_world(g.u) / (params.a * np.sum(g.u * g.de, axis=-1))[..., None]


@dataclass(frozen=True)
class LimbState:
    """Every joint of every limb at a platform state: angles (rad), rates, accelerations.

    Arrays have shape (..., 3 limbs). `rod` is the rods' hinge angle β = π/2 − θ_3
    (paper's θ_3i measured from y_i); `bar` is the paper's θ_2i (B_i hinge).
    """

    theta: NDArray[np.float64]
    bar: NDArray[np.float64]
    rod: NDArray[np.float64]
    theta_dot: NDArray[np.float64]
    bar_dot: NDArray[np.float64]
    rod_dot: NDArray[np.float64]
    theta_ddot: NDArray[np.float64]
    bar_ddot: NDArray[np.float64]
    rod_ddot: NDArray[np.float64]
    geometry: LimbGeometry
    """The closure vectors at p that the rates were computed from."""


def limb_state(
    p: ArrayLike,
    v: ArrayLike | None = None,
    a: ArrayLike | None = None,
    params: Params | None = None,
) -> LimbState:
    """Angles, rates and accelerations of every limb joint for a level platform motion.

    From Γ_i = |u_i|² − b², u_i = c_i − a e(θ_i): differentiating u·u = b² twice gives
    θ̇ = u·ċ/(a u·e') and θ̈ = (|u̇|² + u·c̈ + a θ̇² u·e)/(a u·e'). The rod direction
    d = u/b gives the passive angles: ψ = θ_1 + θ_2 = atan2(d_z, d_x), β = asin(d_y).

    Parameters
    ----------
    p, v, a : array_like, shape (..., 3)
        Platform position (m), velocity (m/s) and acceleration (m/s²); v and a
        default to zero.
    params : Params, optional
        Geometry (default: `Params()`).

    Returns
    -------
    LimbState
        Arrays of shape (..., 3 limbs).
    """
    params = _params(params)
    p = np.asarray(p, dtype=float)
    v = np.zeros_like(p) if v is None else np.broadcast_to(np.asarray(v, dtype=float), p.shape)
    acc = np.zeros_like(p) if a is None else np.broadcast_to(np.asarray(a, dtype=float), p.shape)
    g = limb_geometry(p, params)
    theta, e, de, u = g.theta, g.e, g.de, g.u
    cd = to_limb_frames(v)
    cdd = to_limb_frames(acc)
    ude = params.a * np.sum(u * de, axis=-1)
    thd = np.sum(u * cd, axis=-1) / ude
    ud = cd - params.a * de * thd[..., None]
    thdd = (
        np.sum(ud * ud, axis=-1)
        + np.sum(u * cdd, axis=-1)
        + params.a * thd**2 * np.sum(u * e, axis=-1)
    ) / ude
    udd = cdd - params.a * de * thdd[..., None] + params.a * e * (thd**2)[..., None]
    d, dd, ddd = u / params.b, ud / params.b, udd / params.b
    # ψ = atan2(d_z, d_x)
    s = d[..., 0] ** 2 + d[..., 2] ** 2
    n = d[..., 0] * dd[..., 2] - d[..., 2] * dd[..., 0]
    nd = d[..., 0] * ddd[..., 2] - d[..., 2] * ddd[..., 0]
    sd = 2.0 * (d[..., 0] * dd[..., 0] + d[..., 2] * dd[..., 2])
    psi = np.arctan2(d[..., 2], d[..., 0])
    psid = n / s
    psidd = (nd * s - n * sd) / s**2
    # β = asin(d_y)
    beta = np.arcsin(np.clip(d[..., 1], -1.0, 1.0))
    cb = np.cos(beta)
    betad = dd[..., 1] / cb
    betadd = (ddd[..., 1] + np.sin(beta) * betad**2) / cb
    return LimbState(
        theta=theta,
        bar=psi - theta,
        rod=beta,
        theta_dot=thd,
        bar_dot=psid - thd,
        rod_dot=betad,
        theta_ddot=thdd,
        bar_ddot=psidd - thdd,
        rod_ddot=betadd,
        geometry=g,
    )
