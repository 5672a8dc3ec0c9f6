"""The paper's controllers (Section IV) as ready-made presets."""

from __future__ import annotations

from .fopid import FOPID
from .pid import PID

__all__ = ["PAPER_FOPID_GAINS", "PAPER_PID_GAINS", "paper_fopid", "paper_pid"]

PAPER_PID_GAINS = {"kp": 0.15, "ki": 0.05, "kd": 0.04}
"""Eq. (20), pattern-search tuned in the paper, on the speed error."""

PAPER_FOPID_GAINS = {"kp": 0.125, "ki": 0.8114, "kd": 0.0502, "lam": 0.5, "mu": 0.5}
"""Eq. (28) (KI, KD, λ = μ = 0.5 from Bode's ideal loop) plus KP = 0.125 by pattern search."""


def paper_pid(**overrides) -> PID:
    """The paper's PID: KP = 0.15, KI = 0.05, KD = 0.04 on the speed error θ̇_d − θ̇."""
    pid = PID(**{**PAPER_PID_GAINS, "error": "speed", **overrides})
    pid.name = "paper_pid"
    return pid


def paper_fopid(**overrides) -> FOPID:
    """The paper's PI^0.5 D^0.5: KP = 0.125, KI = 0.8114, KD = 0.0502 on the speed error."""
    fopid = FOPID(**{**PAPER_FOPID_GAINS, "error": "speed", **overrides})
    fopid.name = "paper_fopid"
    return fopid
