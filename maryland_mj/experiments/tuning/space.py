"""Search spaces and candidates: which parameters of a controller are searched, and where."""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from maryland_mj.controllers.base import ERROR_SIGNALS, Controller, JointController

from ...bench.registry import anchored_spec, build_controller, format_spec, parse_spec, spec_label

BOUND_MARGIN = 0.01
"""A parameter within this fraction of its search range from a bound is flagged."""

SCALES = ("log", "lin")


@dataclass(frozen=True)
class SearchSpace:
    """Bounded parameters, each searched in log10 ("log") or linearly ("lin")."""

    names: tuple[str, ...]
    scales: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]

    @classmethod
    def of(cls, controller: Controller, owner: str) -> SearchSpace:
        """The space a controller's class declares, resolved for its error signal.

        Raises
        ------
        ValueError
            No declared space, or a bound that is empty, inverted, not finite, or
            not positive on a log scale (`owner` names the controller).
        """
        declared = type(controller).search_space
        if declared and set(declared) <= set(ERROR_SIGNALS):  # keyed by error signal
            declared = declared.get(getattr(controller, "error_signal", None), {})
        if not declared:
            raise ValueError(
                f"controller {owner!r} declares no search space: give its class a "
                'search_space = {"kp": ("log", 1e-3, 1e3), ...} (see controllers.Controller)'
            )
        names, scales, lower, upper = [], [], [], []
        for name, bound in declared.items():
            try:
                scale, lo, hi = bound
                lo, hi = float(lo), float(hi)
            except (TypeError, ValueError):
                raise ValueError(
                    f"controller {owner!r}: search_space[{name!r}] must be (scale, lower, "
                    f"upper), got {bound!r}"
                ) from None
            if scale not in SCALES:
                raise ValueError(f"controller {owner!r}: {name} scale must be one of {SCALES}")
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(
                    f"controller {owner!r}: {name} bounds must be finite with lower < upper, "
                    f"got ({lo!r}, {hi!r})"
                )
            if scale == "log" and lo <= 0:
                raise ValueError(f"controller {owner!r}: {name} is log-scaled; lower must be > 0")
            names.append(name), scales.append(scale), lower.append(lo), upper.append(hi)
        return cls(tuple(names), tuple(scales), tuple(lower), tuple(upper))

    def _to_search(self, value: float, scale: str) -> float:
        return math.log10(value) if scale == "log" else float(value)

    def bounds(self) -> list[tuple[float, float]]:
        """The box in search coordinates."""
        return [
            (self._to_search(lo, s), self._to_search(hi, s))
            for s, lo, hi in zip(self.scales, self.lower, self.upper, strict=True)
        ]

    def encode(self, values: dict[str, float]) -> np.ndarray:
        """Search coordinates of parameter values, clipped into the box."""
        out = []
        for name, scale, lo, hi in zip(
            self.names, self.scales, self.lower, self.upper, strict=True
        ):
            out.append(self._to_search(min(max(float(values[name]), lo), hi), scale))
        return np.array(out)

    def decode(self, x: np.ndarray) -> dict[str, float]:
        """Parameter values of search coordinates."""
        return {
            name: float(10.0**v if scale == "log" else v)
            for name, scale, v in zip(self.names, self.scales, x, strict=True)
        }

    def at_bound(self, x: np.ndarray) -> list[str]:
        """Parameters within `BOUND_MARGIN` of their range from a bound."""
        flagged = []
        for name, v, (lo, hi) in zip(self.names, x, self.bounds(), strict=True):
            if min(v - lo, hi - v) < BOUND_MARGIN * (hi - lo):
                flagged.append(name)
        return flagged

    def to_json(self) -> dict[str, list]:
        return {
            n: [s, lo, hi]
            for n, s, lo, hi in zip(self.names, self.scales, self.lower, self.upper, strict=True)
        }


@dataclass(frozen=True)
class Candidate:
    """A controller to tune: its spec, what stays fixed, what is searched and where from."""

    label: str
    """The spec as given, e.g. "pid" or "mine.py:MyPD(kd=2)"."""
    name: str
    """Its registry name or module:Class."""
    fixed: dict[str, Any]
    """Constructor arguments that stay as given (the error signal among them)."""
    space: SearchSpace
    start: dict[str, float]
    """The spec's own values of the searched parameters (the first start)."""
    cls: type[Controller]

    def spec(self, gains: dict[str, float]) -> str:
        """The registry spec of this controller with `gains`."""
        return format_spec(self.name, {**self.fixed, **gains})

    @property
    def key(self) -> str:
        """The label as a file- and preset-name-safe word."""
        return spec_label(self.label)


def _takes_error(controller: Controller) -> bool:
    return isinstance(controller, JointController) and (
        "error" in inspect.signature(type(controller).__init__).parameters
    )


def candidate(spec: str, error: str) -> Candidate:
    """The candidate for a controller spec under the protocol's error signal.

    Raises
    ------
    ValueError
        A bad spec, or a controller class without a valid search space.
    """
    name, kwargs = parse_spec(anchored_spec(spec))  # a file by its absolute path
    controller = build_controller(spec)
    if _takes_error(controller):
        kwargs = {**kwargs, "error": error}
        controller = build_controller(format_spec(name, kwargs))
    space = SearchSpace.of(controller, spec)
    described = controller.describe()
    missing = [n for n in space.names if not isinstance(described.get(n), int | float)]
    if missing:
        raise ValueError(
            f"controller {spec!r}: searched parameter(s) {missing} are not numbers kept "
            "under their own names (self.<name>)"
        )
    fixed = {k: v for k, v in kwargs.items() if k not in space.names}
    start = {n: float(described[n]) for n in space.names}
    return Candidate(spec, name, fixed, space, start, type(controller))
