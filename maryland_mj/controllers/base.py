"""The controller interface: one controller drives the three joints at once.

A controller is a small class with two methods (see `Controller`). The runner calls
`reset(control_period, v_max)` once before a run and `update(obs)` exactly once per
control period; `update` returns the three motor voltages (V). The runner clips them
to ±v_max before they reach the motors. Controllers never import MuJoCo: they see
only the `Observation`, so the same class drives the MuJoCo plant and the
decoupled one.

Writing your own::

    import numpy as np
    from maryland_mj.controllers import JointController

    class MyPD(JointController):
        def __init__(self, kp=50.0, kd=1.0, error="position"):
            super().__init__(error=error)
            self.kp, self.kd = kp, kd

        def update(self, obs):
            e = obs.theta_des - obs.theta
            return self.kp * e + self.kd * (obs.omega_des - obs.omega)

and run it with ``maryland-bench compare --controllers pid,mymodule:MyPD``.

Batches. A runner of many runs in lockstep (`maryland_mj.simulation.simulate_batch`) asks
each controller class, through the class method `Controller.batch`, which of its
instances it can update together; it gives those one `Observation` whose arrays have
shape (n, 3), a row per run, and takes back (n, 3) voltages from the `BatchUpdate`.
Every other controller is driven by `EachUpdate`, the default batch: its own
`update(obs)` row by row, as in a single run, so that a class that only writes `update`
runs in a batch unchanged and the runner speaks to every controller the same way. A
class that declares batches promises the same bits as its `update`, one instance at a
time. A subclass that overrides `update` must override `batch` too; the built-in ones
refuse (return no batch) for a class whose `update` is not theirs.
"""

from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ERROR_SIGNALS",
    "BatchUpdate",
    "Controller",
    "EachUpdate",
    "JointController",
    "Observation",
    "SearchSpace",
    "is_voltage",
]

ERROR_SIGNALS = ("speed", "position")
"""`"speed"`: e = θ̇_d − θ̇ (rad/s), the paper's; `"position"`: e = θ_d − θ (rad)."""


_MISSING = object()


def check_number(owner: str, name: str, value, *, low: float = -np.inf) -> float:
    """`value` as a finite float >= low; ValueError naming `owner.name` otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.number):
        raise ValueError(f"{owner} {name} must be a number, got {value!r}")
    value = float(value)
    if not np.isfinite(value) or value < low:
        bound = "" if low == -np.inf else f" >= {low:g}"
        raise ValueError(f"{owner} {name} must be a finite number{bound}, got {value!r}")
    return value


def check_integer(owner: str, name: str, value, *, low: int) -> int:
    """`value` as an int >= low (an integral float is no integer); ValueError otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise ValueError(f"{owner} {name} must be an integer >= {low}, got {value!r}")
    return int(value)


def check_flag(owner: str, name: str, value) -> bool:
    """`value` if it is a bool (NumPy's too); ValueError naming `owner.name` otherwise.

    No truthiness: ``"false"`` is a non-empty string, so ``bool("false")`` would switch
    the flag on.
    """
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{owner} {name} must be True or False, got {value!r}")
    return bool(value)


def _zeros() -> NDArray[np.float64]:
    return np.zeros(3)


@dataclass
class Observation:
    """What a controller sees at one control instant; arrays have shape (3,), limb order.

    The runner reuses one Observation and overwrites it in place every period: read it
    during `update`, copy what you want to keep.
    """

    t: float = 0.0
    """Time (s)."""
    theta: NDArray[np.float64] = field(default_factory=_zeros)
    """Measured input-link angles θ (rad)."""
    omega: NDArray[np.float64] = field(default_factory=_zeros)
    """Measured input-link speeds θ̇ (rad/s)."""
    theta_des: NDArray[np.float64] = field(default_factory=_zeros)
    """Desired angles θ_d (rad), from inverse kinematics of the trajectory."""
    omega_des: NDArray[np.float64] = field(default_factory=_zeros)
    """Desired speeds θ̇_d (rad/s)."""
    alpha_des: NDArray[np.float64] = field(default_factory=_zeros)
    """Desired accelerations θ̈_d (rad/s²)."""
    torque_des: NDArray[np.float64] = field(default_factory=_zeros)
    """Desired motor torque Tm_des = τ_oracle + Jm θ̈_d + Bm θ̇_d (N·m), for feed-forward."""
    voltage_ff: NDArray[np.float64] = field(default_factory=_zeros)
    """Voltage that produces Tm_des in steady electrics: Ra Tm_des/Kt + Kv θ̇_d (V)."""


SearchSpace = dict[str, tuple[str, float, float]]
"""Tunable parameters: constructor argument → (scale, lower, upper), scale "log" or "lin"."""


class BatchUpdate(ABC):
    """Updates several controllers of one class at once (see the module docstring).

    Made by `Controller.batch` from instances that have been reset; from then on the
    runner calls `update` once per control period instead of theirs, `keep` when
    runs stop, and `finish` at the end.

    Parameters
    ----------
    members : sequence of int
        The positions, in the list given to `Controller.batch`, of the controllers
        this update drives, in the order of the rows of its observations.
    """

    def __init__(self, members: Sequence[int]) -> None:
        self.members = list(members)
        self.rejected: dict[int, Any] = {}
        """After `update`: the rows whose controller gave no three float64 voltages this
        period, row → the exception it raised or what it returned (their voltage rows
        are NaN); the runner ends those runs alone, with their own checks and messages."""

    @abstractmethod
    def update(self, obs: Observation) -> NDArray[np.float64]:
        """Voltages (V), shape (n, 3), for the observation of every member, (n, 3) rows."""

    @abstractmethod
    def keep(self, mask: NDArray[np.bool_]) -> None:
        """Drive from now on only the members where `mask` (shape (n,)) is true."""

    @abstractmethod
    def finish(self) -> None:
        """Leave every controller in the state its own updates would have left it."""


_OBSERVED = tuple(f.name for f in fields(Observation) if f.name != "t")
"""The per-joint fields of an `Observation` (each a row of a batch's)."""


def is_voltage(volt: Any) -> bool:
    """Whether an update gave what a batch takes as it is: three float64 values, shape
    (3,). Anything else is `rejected` and checked by its run's own rules."""
    return isinstance(volt, np.ndarray) and volt.shape == (3,) and volt.dtype == np.float64


class EachUpdate(BatchUpdate):
    """The default batch: each controller's own `update`, one row at a time, on an
    `Observation` of its own filled with its row (views of the batch's rows).

    A controller that raises, or returns anything but a float64 array of shape (3,),
    is `rejected` for that period (its row NaN): the runner then ends its run alone.

    Parameters
    ----------
    controllers : sequence of Controller
        The instances given to `Controller.batch`.
    members : sequence of int
        The positions of those this update drives.
    """

    def __init__(self, controllers: Sequence[Controller], members: Sequence[int]) -> None:
        super().__init__(members)
        self.controllers = [controllers[i] for i in self.members]
        self.observations = [Observation() for _ in self.members]

    def update(self, obs: Observation) -> NDArray[np.float64]:
        volts = np.empty((len(self.controllers), 3))
        self.rejected = {}
        pairs = zip(self.controllers, self.observations, strict=True)
        for row, (controller, own) in enumerate(pairs):
            own.t = obs.t
            for name in _OBSERVED:
                setattr(own, name, getattr(obs, name)[row])
            try:
                volt = controller.update(own)
            except Exception as exc:  # that run's controller failed: the run ends alone
                volt = exc
            if is_voltage(volt):
                volts[row] = volt
            else:
                self.rejected[row] = volt
                volts[row] = np.nan
        return volts

    def keep(self, mask: NDArray[np.bool_]) -> None:
        self.controllers = [c for c, kept in zip(self.controllers, mask, strict=True) if kept]
        self.observations = [o for o, kept in zip(self.observations, mask, strict=True) if kept]

    def finish(self) -> None:
        """Nothing to hand back: each controller's own `update` kept its state."""


class Controller(ABC):
    """Base class of all controllers. Subclasses implement `update` (and `reset` if stateful).

    To be tunable (``maryland-bench tune``) a class declares `search_space`: the
    constructor arguments the tuning may vary, each with a scale ("log" for gains,
    "lin" otherwise) and bounds in the argument's own units. A `JointController` may key
    it by error signal (``{"speed": {...}, "position": {...}}``) when the units of its
    gains depend on it. `special_case` declares a nested family: (the simpler class,
    the fixed values of this class's extra arguments that make it that class exactly);
    the tuning then starts one search of this class from the simpler class's optimum.

    A class whose instances read files (a policy's weights, a gain table) names them in
    `data_files`: paths, absolute or relative to the file of the class's module. Their
    content enters the fingerprint of what the class's runs produce (a sweep's stored
    cases, a score), as the class's own source does: a changed file makes a resumed sweep
    run its cases again and `score --check` say that the code changed.
    """

    name: str = "controller"

    search_space: ClassVar[SearchSpace | dict[str, SearchSpace]] = {}
    special_case: ClassVar[tuple[type, dict[str, float]] | None] = None
    data_files: ClassVar[tuple[str, ...]] = ()

    control_period: float = 0.0
    v_max: float = np.inf

    def reset(self, control_period: float, v_max: float) -> None:
        """Clear every memory before a run. control_period in s, v_max in V."""
        if not control_period > 0:
            raise ValueError(f"control_period must be > 0 s, got {control_period!r}")
        self.control_period = float(control_period)
        self.v_max = float(v_max)

    @abstractmethod
    def update(self, obs: Observation) -> NDArray[np.float64]:
        """Motor voltages (V), shape (3,), for the observation at one control instant."""

    @classmethod
    def batch(cls, controllers: Sequence[Controller]) -> list[BatchUpdate]:
        """Updates of several of `controllers` at once (instances of exactly this class,
        reset); the runner drives those not in any by `EachUpdate`. Default: none."""
        return []

    def describe(self) -> dict:
        """Parameters that identify this controller (for result files).

        The class, the name, and every constructor argument that the instance keeps
        under the same name (``self.kp`` for ``kp``), in signature order. Override to
        add what that rule misses.
        """
        out = {"class": f"{type(self).__module__}.{type(self).__qualname__}", "name": self.name}
        for param in inspect.signature(type(self).__init__).parameters.values():
            if param.name == "self" or param.kind in (param.VAR_POSITIONAL, param.VAR_KEYWORD):
                continue
            value = self._setting(param.name)
            if value is not _MISSING:
                out[param.name] = value
        return out

    def _setting(self, name: str):
        """The value kept for constructor argument `name`, or _MISSING."""
        value = getattr(self, name, _MISSING)
        return _MISSING if callable(value) else value


class JointController(Controller):
    """A controller acting on an error signal per joint: `"speed"` or `"position"`."""

    def __init__(self, error: str = "speed") -> None:
        if error not in ERROR_SIGNALS:
            raise ValueError(f"error must be one of {ERROR_SIGNALS}, got {error!r}")
        self.error_signal = error

    def _setting(self, name: str):
        # `error` is the method computing the error; the argument is kept as error_signal.
        return self.error_signal if name == "error" else super()._setting(name)

    def error(self, obs: Observation) -> NDArray[np.float64]:
        """e = θ̇_d − θ̇ (speed, rad/s) or θ_d − θ (position, rad)."""
        if self.error_signal == "speed":
            return obs.omega_des - obs.omega
        return obs.theta_des - obs.theta
