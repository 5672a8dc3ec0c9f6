"""Learned (or any callable) policies as controllers, and the flat observation they read.

`observation_vector` is the one definition of what a policy sees: the Gymnasium
environment (`maryland_mj.env`) builds its observations with it, and `PolicyController`
feeds a policy the same vector, so a policy trained in the env is scored by
`maryland-bench compare` on exactly what it was trained on.

Layout (limbs 1, 2, 3 within each block; units before normalisation):

====  =========  ==========================  ===========  ==================
rows  symbol     meaning                     unit         scale (normalised)
====  =========  ==========================  ===========  ==================
0–2   θ          measured angles             rad          1 rad
3–5   θ̇          measured speeds             rad/s        10 rad/s
6–8   θ_d        desired angles              rad          1 rad
9–11  θ̇_d        desired speeds              rad/s        10 rad/s
12–14 θ̈_d        desired accelerations       rad/s²       100 rad/s²
15–17 Tm_des     desired motor torque        N·m          1 N·m     (feed-forward only)
18–20 V_ff       feed-forward voltage        V            V_max     (feed-forward only)
====  =========  ==========================  ===========  ==================

With ``normalize=True`` every block is divided by its scale and the action is in
[−1, 1], multiplied by V_max to give the voltage; otherwise the action is the voltage (V).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from .base import Controller, Observation, check_flag

__all__ = [
    "OBSERVATION_BLOCKS",
    "PolicyController",
    "observation_scale",
    "observation_size",
    "observation_vector",
]

OBSERVATION_BLOCKS = (
    ("theta", 1.0),
    ("omega", 10.0),
    ("theta_des", 1.0),
    ("omega_des", 10.0),
    ("alpha_des", 100.0),
)
"""(Observation field, normalising scale) of the vector's blocks, in order."""

FEEDFORWARD_BLOCKS = (("torque_des", 1.0), ("voltage_ff", None))
"""The two optional feed-forward blocks; the voltage's scale is V_max."""


def _blocks(feedforward: bool):
    return OBSERVATION_BLOCKS + (FEEDFORWARD_BLOCKS if feedforward else ())


def observation_size(feedforward: bool) -> int:
    """Length of the observation vector."""
    return 3 * len(_blocks(feedforward))


def observation_scale(feedforward: bool, v_max: float) -> NDArray[np.float64]:
    """The divisor of every entry when normalised (see the module docstring)."""
    return np.repeat([v_max if s is None else s for _, s in _blocks(feedforward)], 3)


def observation_vector(
    obs: Observation, feedforward: bool = True, scale: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """The flat observation of `obs` (layout in the module docstring).

    Parameters
    ----------
    obs : Observation
        What the runner shows a controller at one control instant.
    feedforward : bool
        Append the desired motor torque and the feed-forward voltage.
    scale : ndarray, optional
        Divide by it (`observation_scale`) to normalise; None for raw units.

    Returns
    -------
    ndarray, shape (15,) or (21,)
    """
    vector = np.concatenate([getattr(obs, name) for name, _ in _blocks(feedforward)])
    return vector if scale is None else vector / scale


class PolicyController(Controller):
    """Any callable observation → action as a controller (a trained network's `predict`).

    Parameters
    ----------
    policy : callable
        Takes the flat observation (`observation_vector`) and returns three motor
        voltages (V), or three actions in [−1, 1] with ``normalize=True``.
    feedforward : bool
        Whether the observation has the feed-forward blocks (as in the env it was
        trained in).
    normalize : bool
        Normalised observation and action, as the env's ``normalize=True``.

    Notes
    -----
    To score a trained policy, write a small subclass that loads it and name it on the
    command line, e.g. ``maryland-bench compare --controllers 'pid,mypolicy.py:Policy'``.
    """

    name = "policy"

    def __init__(
        self,
        policy: Callable[[NDArray[np.float64]], NDArray[np.float64]],
        *,
        feedforward: bool = True,
        normalize: bool = False,
    ) -> None:
        if not callable(policy):
            raise ValueError(f"PolicyController policy must be callable, got {policy!r}")
        self.policy = policy
        self.feedforward = check_flag("PolicyController", "feedforward", feedforward)
        self.normalize = check_flag("PolicyController", "normalize", normalize)
        self._scale = None

    def reset(self, control_period: float, v_max: float) -> None:
        super().reset(control_period, v_max)
        self._scale = observation_scale(self.feedforward, v_max) if self.normalize else None

    def update(self, obs: Observation) -> NDArray[np.float64]:
        action = np.asarray(
            self.policy(observation_vector(obs, self.feedforward, self._scale)), dtype=float
        )
        return action * self.v_max if self.normalize else action
