"""Fair tuning: any controller, one protocol, a search that converges and says so.

Every controller named gets the same protocol (`Protocol`): the same cost (the sum over
the motors of the torque- or angle-error MSE on the coupled MuJoCo plant; a diverged run
costs +inf), the same training trajectory (`minjerk`, not the paper's), the same error
signal, the same number of starts and the same evaluation budget, split evenly over the
starts, and the same optimiser (`optimizers.OPTIMIZERS`). A controller class declares its
own search space (`Controller.search_space`: bounds per parameter, log or linear scale);
gains are searched in log10, orders linearly.

Starts: the spec's own values (the paper's gains for `pid` and `fopid`), then quasi-random
points (a scrambled Halton sequence, seeded). A nested family is searched fairly: a class
that declares `special_case` (FOPID: λ = μ = 1 is the PID) gets the tuned simpler
controller as one of its starts, so it cannot end worse than it on the training cost; if
it does anyway the result is marked not converged, never a verdict. A parameter that ends
within 1 % of a bound (in search coordinates) is flagged. The tuned gains are then
evaluated on held-out cases (`HELDOUT`) and on a seeded set of random smooth trajectories
with a payload drawn per case (`random_heldout`); the special-case/general ratios over that
set are reported as a median and a 5–95 % range (`_comparisons`).

Every tuning checks its own physics (`physics_check`): after the searches each tuned
controller's training and held-out costs are recomputed at the reference setting (RK4 at
1/8 of the protocol's physics step); a controller whose costs move by more than
`PHYSICS_TOLERANCE` is not converged, as a search that did not converge.
"""

from __future__ import annotations

import hashlib
import inspect
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from maryland_mj.controllers.base import ERROR_SIGNALS, Controller, JointController

from .. import signals
from ..batch import simulate_batch
from ..bench import accuracy
from ..bench.executors import open_map
from ..bench.metrics import compute_metrics
from ..bench.outputs import write_json
from ..bench.provenance import versions
from ..bench.registry import build_controller, format_spec, parse_spec, spec_label
from ..bench.runs import RunConfig, execute
from ..documents import read_document
from ..physics.params import Params
from ..physics.sensors import quantises
from ..physics.trajectories import RANDOM_PREFIX, get_trajectory
from ..simulation import RunSettings, SimulationDiverged, simulate
from ..simulation.settings import split_settings
from .optimizers import OPTIMIZERS, SearchResult

__all__ = [
    "COSTS",
    "HELDOUT",
    "PHYSICS_TOLERANCE",
    "Candidate",
    "Protocol",
    "SearchSpace",
    "TuningCost",
    "TuningFailed",
    "assess",
    "assess_start",
    "candidate",
    "load",
    "physics_check",
    "protocol_settings",
    "random_heldout",
    "save",
    "tune",
]

COSTS = {"torque": "mse_torque", "angle": "mse_angle"}
"""Training costs: the sum over the motors of this metric."""

HELDOUT: dict[str, dict[str, Any]] = {
    "paper": {"trajectory": "paper"},
    "circle": {"trajectory": "circle"},
    "helix": {"trajectory": "helix"},
    "paper_payload2x": {"trajectory": "paper", "params": {"m_p": 2 * Params().m_p}},
}
"""Held-out evaluation cases: RunConfig settings (the paper trajectory with 2× payload last)."""

RANDOM_HELDOUT = 20
"""Size of the seeded held-out set of random smooth trajectories (`random_heldout`)."""

RANDOM_PAYLOAD = (0.5, 1.5)
"""Range of the platform-mass factor drawn per random held-out case (uniform)."""

PHYSICS_TOLERANCE = accuracy.RTOL
"""Largest relative change of a tuned controller's costs at the reference physics (the
accuracy criterion's; `accuracy.QUANTISED_RTOL` for a rig with an encoder or PWM)."""

REFERENCE_REFINEMENT = accuracy.REFERENCE_REFINEMENT
"""The reference physics of `physics_check`: RK4 at this fraction of the protocol's step."""

LEGACY_PHYSICS = {"integrator": "implicitfast", "dt": 0.0005, "control_period": 0.001}
"""The physics of a tuning file whose protocol does not name one (written before 0.2)."""

LEGACY_PARAMS = {"closure_time_constant": 0.001}
"""The plant of such a file: the loop closures' time constant of version 0.1."""


def random_heldout(n: int) -> dict[str, dict[str, Any]]:
    """The seeded held-out set: random smooth trajectories, a payload drawn per case.

    Case k (k = 1..n) runs `trajectories.random_minimum_jerk` of seed k (waypoints inside
    the workspace, 10 s) with the platform mass scaled by a factor drawn uniformly from
    `RANDOM_PAYLOAD` with seed k: the same cases on every machine.

    Parameters
    ----------
    n : int
        Number of cases.

    Returns
    -------
    dict
        {"random<k>": RunConfig settings} like `HELDOUT`.
    """
    cases = {}
    for k in range(1, n + 1):
        factor = float(np.random.default_rng(k).uniform(*RANDOM_PAYLOAD))
        cases[f"random{k}"] = {
            "trajectory": f"{RANDOM_PREFIX}{k}",
            "params": {"m_p": factor * Params().m_p},
        }
    return cases


BOUND_MARGIN = 0.01
"""A parameter within this fraction of its search range from a bound is flagged."""

NEAR_BEST = 0.01
"""`evaluations_to_1pct`: evaluations until the best cost is within 1 % of the final best."""

FLAT_TAIL, FLAT_TOLERANCE, FLAT_MIN_TAIL = 0.25, 1e-3, 100
"""A start's curve has flattened when its last quarter — at least 100 evaluations — improved
the best cost by less than 0.1 %."""

NESTED_SLACK = 1e-3
"""A nested family may end at most 0.1 % above its special case (rounding: FOPID(λ = μ = 1)
equals the PID to ~1e-12, not bit for bit)."""

SCALES = ("log", "lin")


# ------------------------------------------------------------------------- search space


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


# ---------------------------------------------------------------------------- protocol


@dataclass(frozen=True)
class Protocol:
    """What every tuned controller shares: cost, budget, starts, optimiser, training run."""

    error: str = "speed"
    """The error signal of every controller that has one."""
    trajectory: str = "minjerk"
    cost: str = "torque"
    budget: int = 400
    """Cost evaluations per controller, split evenly over the starts."""
    starts: int = 4
    optimizer: str = "pattern"
    seed: int = 0
    heldout: tuple[str, ...] = tuple(HELDOUT)
    random_heldout: int = RANDOM_HELDOUT
    """Size of the seeded held-out set of random trajectories (`random_heldout`)."""
    settings: RunSettings = field(default_factory=RunSettings)
    """The plant, physics and rig of every run, training and held out (a held-out case's
    trajectory and payload over it); dt and integrator recorded as resolved, so that the
    file says which physics made its numbers."""

    def case_settings(self, case: dict[str, Any] | None = None) -> RunSettings:
        """The settings of a run: the protocol's, with the case's plant changes (a
        held-out payload, `Params` fields) over its parameters."""
        changes = (case or {}).get("params")
        if not changes:
            return self.settings
        return self.settings.replace(params=self.settings.params.replace(**changes))

    @property
    def physics(self) -> dict[str, Any]:
        """The runs' physics setting: {"integrator", "dt", "control_period"}."""
        s = self.settings
        return {"integrator": s.integrator, "dt": s.dt, "control_period": s.control_period}

    @property
    def reference_physics(self) -> dict[str, Any]:
        """`physics_check`'s setting: RK4 at 1/`REFERENCE_REFINEMENT` of the step."""
        return {**self.physics, "integrator": "RK4", "dt": self.settings.dt / REFERENCE_REFINEMENT}

    def to_dict(self) -> dict[str, Any]:
        """The protocol as a tuning file holds it: its own fields, then the settings'
        (flat, as `RunSettings.to_dict`)."""
        own = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "settings"}
        return {**own, "heldout": list(self.heldout), **self.settings.to_dict()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Protocol:
        """A protocol from `to_dict`'s form (or an older file's: missing settings default).

        Raises
        ------
        ValueError, TypeError
            An unknown key or a setting `RunSettings` refuses.
        """
        values, settings = split_settings(data, (f.name for f in fields(cls)))
        if "heldout" in values:
            values["heldout"] = tuple(values["heldout"])
        return cls(**values, settings=settings)

    def heldout_cases(self) -> dict[str, dict[str, Any]]:
        """Every held-out case by name: the named ones, then the random set."""
        return {**{c: HELDOUT[c] for c in self.heldout}, **random_heldout(self.random_heldout)}

    def validate(self) -> None:
        """Raise ValueError for the first bad setting."""
        if self.error not in ERROR_SIGNALS:
            raise ValueError(f"error must be one of {ERROR_SIGNALS}, got {self.error!r}")
        if self.cost not in COSTS:
            raise ValueError(f"cost must be one of {sorted(COSTS)}, got {self.cost!r}")
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(
                f"unknown optimizer {self.optimizer!r}; choose one of {sorted(OPTIMIZERS)}"
            )
        if not (isinstance(self.starts, int) and self.starts >= 1):
            raise ValueError(f"starts must be a whole number >= 1, got {self.starts!r}")
        if not (isinstance(self.budget, int) and self.budget >= self.starts):
            raise ValueError(
                f"budget must be at least one evaluation per start ({self.starts}), "
                f"got {self.budget!r}"
            )
        trajectory = get_trajectory(self.trajectory)
        if isinstance(self.random_heldout, bool) or not (
            isinstance(self.random_heldout, int) and self.random_heldout >= 0
        ):
            raise ValueError(
                f"random_heldout must be a whole number >= 0, got {self.random_heldout!r}"
            )
        if not isinstance(self.settings, RunSettings):
            raise TypeError(
                f"settings must be maryland_mj.RunSettings, got {type(self.settings).__name__}"
            )
        RunConfig(
            "pid", self.trajectory, self.settings.for_duration(trajectory.duration)
        ).validate()
        unknown = [h for h in self.heldout if h not in HELDOUT]
        if unknown:
            raise ValueError(f"unknown held-out case(s) {unknown}; choose from {sorted(HELDOUT)}")

    @property
    def per_start(self) -> int:
        return self.budget // self.starts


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
    name, kwargs = parse_spec(spec)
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


class TuningFailed(RuntimeError):
    """A cost evaluation raised (the controller's code, not its gains: those cost inf) or
    its worker process died: the tuning stops there, nothing is written."""


@dataclass(frozen=True)
class TuningCost:
    """The training cost of a point in a candidate's search space (picklable)."""

    name: str
    fixed: dict[str, Any]
    space: SearchSpace
    trajectory: str
    cost: str
    settings: RunSettings = field(default_factory=RunSettings)
    """The runs' plant, physics and rig."""

    def __call__(self, x: np.ndarray) -> float:
        try:
            result = simulate(build_controller(self._spec(x)), self.trajectory, self.settings)
        except (SimulationDiverged, ValueError):  # unstable, or gains the class refuses
            return math.inf
        except signals.STOP:
            raise
        except BaseException as exc:  # a bug is no cost: it would pass for a diverged run
            raise TuningFailed(
                f"evaluating {self._spec(x)} raised {type(exc).__name__}: {exc}"
            ) from None
        return self._cost(result)

    def many(self, xs: Sequence[np.ndarray]) -> list[float]:
        """The costs of several points, their runs in lockstep (`simulate_batch`).

        Each equals ``self(x)`` bit for bit (a batch's result is `simulate`'s);
        `bench.executors.batched_map` gives a worker its chunk of a poll or a
        generation this way.
        """
        costs, controllers, where = [math.inf] * len(xs), [], []
        for i, x in enumerate(xs):
            try:
                controllers.append(build_controller(self._spec(x)))
            except ValueError:  # gains the class refuses: inf, as __call__
                continue
            where.append(i)
        results = simulate_batch(controllers, self.trajectory, self.settings)
        for i, result in zip(where, results, strict=True):
            if isinstance(result, SimulationDiverged | ValueError):
                continue  # unstable, or gains the class refuses: inf, as __call__
            if isinstance(result, Exception):
                raise TuningFailed(
                    f"evaluating {self._spec(xs[i])} raised {type(result).__name__}: {result}"
                ) from None
            costs[i] = self._cost(result)
        return costs

    def _spec(self, x: np.ndarray) -> str:
        return format_spec(self.name, {**self.fixed, **self.space.decode(np.asarray(x))})

    def _cost(self, result) -> float:
        return float(sum(compute_metrics(result)[COSTS[self.cost]]))


# ---------------------------------------------------------------------------- searching


def _halton(space: SearchSpace, n: int, seed: int) -> list[np.ndarray]:
    if n <= 0:
        return []
    from scipy.stats import qmc  # imported when needed: scipy.stats is slow to import

    lo, hi = np.array(space.bounds()).T
    unit = qmc.Halton(d=len(space.names), scramble=True, rng=seed).random(n)
    return list(lo + unit * (hi - lo))


def start_points(
    cand: Candidate, protocol: Protocol, nested: dict[str, float] | None
) -> list[tuple[str, np.ndarray]]:
    """(label, point) of every start: the spec's values, the nested start, Halton points."""
    points = [("given", cand.space.encode(cand.start))]
    if nested is not None and protocol.starts > 1:
        points.append(("special case optimum", cand.space.encode(nested)))
    # Seeded by the protocol and the parameter names, so that a rerun draws the same points.
    digest = hashlib.sha256(",".join(cand.space.names).encode()).digest()
    seed = protocol.seed + int.from_bytes(digest[:4], "little")
    halton = _halton(cand.space, protocol.starts - len(points), seed)
    points += [(f"quasi-random {i + 1}", x) for i, x in enumerate(halton)]
    return points


def _curve(history: list[tuple[np.ndarray, float]]) -> np.ndarray:
    """Best cost so far after each evaluation."""
    return np.minimum.accumulate([f for _, f in history])


def assess_start(improvements: list[list[float]], evaluations: int, stopped_itself: bool):
    """(converged, flattened, evaluations to within 1 % of the final best) of one start.

    From the start's curve alone (its improvements: [evaluation, best cost so far]): it
    converged when the optimiser stopped on its own criterion (mesh or population
    tolerance) or when the curve flattened (`FLAT_TAIL`, `FLAT_TOLERANCE`, `FLAT_MIN_TAIL`).
    """
    final = improvements[-1][1]
    if not math.isfinite(final):
        return False, False, None
    tail_start = math.floor((1 - FLAT_TAIL) * evaluations)
    before_tail = [f for k, f in improvements if k <= tail_start]
    at_tail = before_tail[-1] if before_tail else improvements[0][1]
    flattened = evaluations - tail_start >= FLAT_MIN_TAIL and at_tail <= final * (
        1 + FLAT_TOLERANCE
    )
    near = next(k for k, f in improvements if f <= final * (1 + NEAR_BEST))
    return bool(stopped_itself or flattened), bool(flattened), int(near)


def _start_record(label: str, x0, res: SearchResult, space: SearchSpace) -> dict[str, Any]:
    """What a start did; its convergence flags are added by `assess`."""
    best = _curve(res.history)
    improvements = [[k + 1, float(f)] for k, f in enumerate(best) if k == 0 or f < best[k - 1]]
    return {
        "label": label,
        "start": space.decode(x0),
        "start_cost": float(res.history[0][1]) if res.history else None,
        "best": space.decode(res.x),
        "best_cost": float(best[-1]),
        "evaluations": res.evaluations,
        "stopped": res.reason,
        "stopped_itself": bool(res.converged),
        "improvements": improvements,
    }


def _search(
    cand: Candidate,
    protocol: Protocol,
    pool_map: Callable,
    nested: dict[str, float] | None,
    progress: Callable[[str], None] | None,
) -> tuple[SearchResult, list[dict[str, Any]]]:
    """Every start's search; the best result and the per-start records."""
    fun = TuningCost(
        cand.name, cand.fixed, cand.space, protocol.trajectory, protocol.cost, protocol.settings
    )
    optimizer = OPTIMIZERS[protocol.optimizer]
    best, records = None, []
    starts = start_points(cand, protocol, nested)
    for i, (label, x0) in enumerate(starts):
        res = optimizer(
            fun,
            x0,
            cand.space.bounds(),
            max_evaluations=protocol.per_start,
            # One run per task: batching a poll per worker (`batched_map`, the same costs bit
            # for bit) measured 0.93-1.05x in one process and 0.55-0.72x on a 2-process
            # pool under RK4, where the physics is 80 % of a period (docs/batching.md).
            map=pool_map,
            seed=protocol.seed + i,
        )
        records.append(_start_record(label, x0, res, cand.space))
        if best is None or res.fun < best.fun:
            best = res
        if progress is not None:
            progress(
                f"{cand.label}: start {i + 1}/{len(starts)} ({label}): best cost "
                f"{res.fun:.6g} after {res.evaluations} evaluations ({res.reason})"
            )
    return best, records


# -------------------------------------------------------------------------- evaluation


def _case_configs(
    entries: dict[str, dict], protocol: Protocol, physics: dict[str, Any]
) -> tuple[list[str], list[RunConfig]]:
    """The case names, and every entry's training and held-out runs at `physics`
    (integrator, dt, control_period)."""
    heldout = protocol.heldout_cases()
    cases = ["train", *heldout]
    train = protocol.settings.replace(**physics)
    settings = {case: protocol.case_settings(c).replace(**physics) for case, c in heldout.items()}
    configs = []
    for entry in entries.values():
        spec = entry["controller"]
        configs.append(RunConfig(spec, protocol.trajectory, train, name="train"))
        for case, c in heldout.items():
            configs.append(RunConfig(spec, c.get("trajectory", "paper"), settings[case], name=case))
    return cases, configs


@dataclass(frozen=True)
class _CaseSummary:
    """Run one config and keep only what the tuning document needs (picklable, small)."""

    cost: str

    def __call__(self, config: RunConfig) -> dict[str, Any]:
        record = execute(config)
        if record.status != "ok":
            return {"status": record.status, "reason": record.reason}
        m = record.metrics
        return {
            "status": "ok",
            "cost": float(sum(m[COSTS[self.cost]])),
            "sse_torque": float(sum(m["sse_torque"])),
            "sse_angle": float(sum(m["sse_angle"])),
        }


def _evaluate(entries: dict[str, dict], protocol: Protocol, pool_map: Callable) -> None:
    """Re-simulate every tuned controller on the training run and the held-out cases,
    at the protocol's physics and at the reference physics (`physics_check`)."""
    cases, configs = _case_configs(entries, protocol, protocol.physics)
    _, references = _case_configs(entries, protocol, protocol.reference_physics)
    summaries_all = iter(pool_map(_CaseSummary(protocol.cost), [*configs, *references]))
    for entry in entries.values():
        summaries = {case: next(summaries_all) for case in cases}
        entry["train_metrics"] = summaries.pop("train")
        entry["heldout"] = {case: s.get("cost") for case, s in summaries.items()}
        entry["heldout_metrics"] = summaries
    for entry in entries.values():
        reference = {case: next(summaries_all).get("cost") for case in cases}
        entry["physics_check"] = physics_check(entry, reference, protocol)


def physics_check(
    entry: dict[str, Any], reference: dict[str, float | None], protocol: Protocol
) -> dict[str, Any]:
    """A tuned controller's costs at the protocol's physics against the reference physics.

    Parameters
    ----------
    entry : dict
        The controller's tuning entry (``train_metrics`` and ``heldout`` filled in).
    reference : dict
        Cost per case ("train" and every held-out case) at `Protocol.reference_physics`;
        None where the run failed.
    protocol : Protocol
        The tuning's protocol.

    Returns
    -------
    dict
        ``reference`` (the setting), ``costs`` (at it), ``relative_error`` per case
        (|cost − reference|/reference; None where either failed), ``max_relative_error``
        and ``tolerance`` (`PHYSICS_TOLERANCE`, or `accuracy.QUANTISED_RTOL` on a rig
        that quantises: its costs are converged only to the level flips a finer step
        makes).
    """
    costs = {"train": entry["train_metrics"].get("cost"), **entry["heldout"]}
    relative = {
        case: (
            abs(costs[case] - ref) / abs(ref)
            if costs[case] is not None and ref is not None and math.isfinite(ref) and ref
            else None
        )
        for case, ref in reference.items()
    }
    known = [r for r in relative.values() if r is not None]
    return {
        "reference": protocol.reference_physics,
        "costs": reference,
        "relative_error": relative,
        "max_relative_error": max(known) if known else None,
        "tolerance": (
            accuracy.QUANTISED_RTOL if quantises(protocol.settings.sensors) else PHYSICS_TOLERANCE
        ),
    }


def _ratio(a: float | None, b: float | None) -> float | None:
    return a / b if a is not None and b else None


def _spread(ratios: list[float | None]) -> dict[str, Any]:
    """Median and 5–95 % range of the ratios over a case set (failed cases counted)."""
    known = [r for r in ratios if r is not None and math.isfinite(r)]
    if not known:
        return {"cases": len(ratios), "failed": len(ratios)}
    p5, median, p95 = np.percentile(known, [5, 50, 95])
    return {
        "cases": len(ratios),
        "failed": len(ratios) - len(known),
        "median": float(median),
        "p5": float(p5),
        "p95": float(p95),
        "min": float(min(known)),
        "max": float(max(known)),
    }


def _comparisons(entries: dict[str, dict], pairs: list[tuple[str, str]], protocol) -> list[dict]:
    """Special case / nested family ratios of the torque and angle SSE, per case, and
    their median and 5–95 % range over the random held-out set."""
    out = []
    randoms = list(random_heldout(protocol.random_heldout))
    for special, general in pairs:
        a, b = entries[special], entries[general]
        cases = {"train": (a["train_metrics"], b["train_metrics"])}
        cases.update(
            {c: (a["heldout_metrics"][c], b["heldout_metrics"][c]) for c in a["heldout_metrics"]}
        )
        over_set = {
            metric: _spread(
                [
                    _ratio(a["heldout_metrics"][c].get(key), b["heldout_metrics"][c].get(key))
                    for c in randoms
                ]
            )
            for metric, key in (("cost", "cost"), ("sse_angle", "sse_angle"))
        }
        out.append(
            {
                "special_case": special,
                "general": general,
                "train_cost_ratio": _ratio(a["train_cost"], b["train_cost"]),
                "sse_torque_ratio": {
                    c: _ratio(x.get("sse_torque"), y.get("sse_torque"))
                    for c, (x, y) in cases.items()
                },
                "sse_angle_ratio": {
                    c: _ratio(x.get("sse_angle"), y.get("sse_angle")) for c, (x, y) in cases.items()
                },
                "random_heldout_ratio": over_set,
            }
        )
    return out


# ------------------------------------------------------------------------------ tuning


def _order(cands: list[Candidate]) -> tuple[list[Candidate], dict[str, str]]:
    """Special cases first; {general label: special case label} for the nested pairs."""
    special_of: dict[str, str] = {}
    for cand in cands:
        declared = cand.cls.special_case
        if declared is None:
            continue
        simpler, _ = declared
        for other in cands:
            if other.cls is simpler and all(
                other.fixed.get(k) == v for k, v in cand.fixed.items() if k in other.fixed
            ):
                special_of[cand.label] = other.label
                break
    ordered = sorted(cands, key=lambda c: c.label in special_of)
    return ordered, special_of


def _nested_start(cand: Candidate, special_entry: dict) -> dict[str, float]:
    _, fixed_values = cand.cls.special_case
    return {**special_entry["gains"], **fixed_values}


def _entry(cand: Candidate, best: SearchResult, starts: list[dict]) -> dict[str, Any]:
    gains = cand.space.decode(best.x)
    return {
        "spec": cand.label,
        "class": f"{cand.cls.__module__}.{cand.cls.__qualname__}",
        "controller": cand.spec(gains),
        "gains": gains,
        "fixed": cand.fixed,
        "train_cost": float(best.fun),
        "evaluations": sum(s["evaluations"] for s in starts),
        "starts": starts,
        "bounds": cand.space.to_json(),
        "at_bound": cand.space.at_bound(best.x),
    }


def assess(doc: dict[str, Any]) -> dict[str, Any]:
    """Set every convergence flag of a tuning document from its recorded searches.

    A pure function of what the searches recorded (each start's curve, evaluations and
    whether its optimiser stopped on its own criterion): per start `converged`,
    `flattened` and `evaluations_to_1pct` (`assess_start`); per controller the spread
    and agreement of its starts, `converged` (its best start converged and the cost is
    finite) and the nested-family check against its special case (`NESTED_SLACK`).
    Returns `doc`, changed in place.
    """
    entries = doc["controllers"]
    for entry in entries.values():
        for start in entry["starts"]:
            start["converged"], start["flattened"], start["evaluations_to_1pct"] = assess_start(
                start["improvements"], start["evaluations"], start["stopped_itself"]
            )
        costs = [s["best_cost"] for s in entry["starts"] if math.isfinite(s["best_cost"])]
        best = entry["train_cost"]
        best_start = min(entry["starts"], key=lambda s: s["best_cost"])
        entry["spread"] = (max(costs) - min(costs)) / min(costs) if len(costs) > 1 else 0.0
        entry["starts_near_best"] = sum(1 for c in costs if c <= best * (1 + NEAR_BEST))
        entry["converged"] = bool(best_start["converged"] and math.isfinite(best))
        entry["notes"] = [] if math.isfinite(best) else ["every evaluation diverged"]
        check = entry.get("physics_check")
        if check is not None:
            worst = check["max_relative_error"]
            if worst is None or worst > check["tolerance"]:
                entry["converged"] = False
                entry["notes"].append(
                    f"its costs move by {worst:.3g} at the reference physics "
                    f"({check['reference']['integrator']}, {check['reference']['dt'] * 1e3:g} ms), "
                    f"more than {check['tolerance']:g}: the physics is not converged"
                    if worst is not None
                    else "no cost at the reference physics: the physics check failed"
                )
    for pair in doc["comparisons"]:
        special, general = pair["special_case"], pair["general"]
        a, b = entries[special]["train_cost"], entries[general]["train_cost"]
        if not b <= a * (1 + NESTED_SLACK):
            entries[general]["converged"] = False
            entries[general]["notes"].append(
                f"training cost {b:.6g} is worse than its special case {special!r} "
                f"({a:.6g}): the search did not converge"
            )
    return doc


def tune(
    specs: Sequence[str] = ("pid", "fopid"),
    protocol: Protocol | None = None,
    *,
    executor: str = "process",
    jobs: int | None = None,
    address: str | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Tune controllers under one protocol; then evaluate them on the held-out cases.

    Parameters
    ----------
    specs : sequence of str
        Controller specs (registry names, ``Class(...)``, ``module:Class``); each class
        must declare a `search_space`.
    protocol : Protocol, optional
        Cost, budget, starts, optimiser, training trajectory, error signal, held-out
        cases (default: `Protocol()`).
    executor : str
        Where cost evaluations run: one of `bench.executors.EXECUTORS`; the result does
        not depend on it.
    jobs : int, optional
        Processes of the "process" executor (default: all cores).
    address : str, optional
        Scheduler address of the "dask" executor.
    progress : callable, optional
        Called with one line of text after every start.

    Returns
    -------
    dict
        The tuning document (JSON-ready): the protocol, and per controller (by spec)
        its class, gains, training cost, evaluations, starts, bounds, parameters at a
        bound, convergence and held-out costs; the special-case/general comparisons.

    Raises
    ------
    ValueError
        Bad protocol settings or specs, before any evaluation.
    """
    protocol = Protocol() if protocol is None else protocol
    protocol.validate()
    if not specs:
        raise ValueError("no controller to tune")
    cands = [candidate(spec, protocol.error) for spec in specs]
    if len({c.label for c in cands}) != len(cands):
        raise ValueError(f"controllers to tune must be distinct, got {list(specs)}")
    ordered, special_of = _order(cands)
    _check_budget(ordered, protocol)
    start = time.perf_counter()
    entries: dict[str, dict] = {}
    doing = "starting the executor"
    try:
        with open_map(executor, jobs=jobs, address=address) as pool_map:
            for cand in ordered:
                doing = f"tuning {cand.label!r}"
                special = special_of.get(cand.label)
                nested = _nested_start(cand, entries[special]) if special else None
                best, starts = _search(cand, protocol, pool_map, nested, progress)
                entries[cand.label] = _entry(cand, best, starts)
            doing = f"evaluating the tuned {', '.join(map(repr, entries))} on the held-out cases"
            _evaluate(entries, protocol, pool_map)
    except TuningFailed as exc:
        raise TuningFailed(f"{doing}: {exc}") from None
    except _worker_lost() as exc:
        raise TuningFailed(
            f"{doing}: a worker process died ({type(exc).__name__}: {exc})"
        ) from None
    pairs = [(special, general) for general, special in special_of.items()]
    doc = {
        "protocol": protocol.to_dict(),
        "cost": f"sum over motors of {COSTS[protocol.cost]} on the {protocol.settings.plant} plant",
        "versions": versions(),
        "wall_time_s": time.perf_counter() - start,
        "executor": executor,
        "controllers": {c.label: entries[c.label] for c in cands},
        "comparisons": _comparisons(entries, pairs, protocol),
    }
    return assess(doc)


def _worker_lost() -> tuple[type[BaseException], ...]:
    """What a process pool's or a Dask cluster's map raises when a worker died."""
    from concurrent.futures.process import BrokenProcessPool

    try:
        from distributed import KilledWorker
    except ImportError:
        return (BrokenProcessPool,)
    return (BrokenProcessPool, KilledWorker)


def _check_budget(cands: list[Candidate], protocol: Protocol) -> None:
    if protocol.optimizer != "de":
        return
    from .optimizers import DE_POPULATION

    for cand in cands:
        need = DE_POPULATION * len(cand.space.names)
        if protocol.per_start < need:
            raise ValueError(
                f"budget {protocol.budget} over {protocol.starts} starts leaves "
                f"{protocol.per_start} evaluations per start; differential evolution needs "
                f"{need} for {cand.label!r} (one generation)"
            )


# ------------------------------------------------------------------------------- files


def _leaves(value: Any, change: Callable[[Any], Any]) -> Any:
    """`value` with `change` applied to every leaf of its nested dicts and lists."""
    if isinstance(value, dict):
        return {k: _leaves(v, change) for k, v in value.items()}
    if isinstance(value, list):
        return [_leaves(v, change) for v in value]
    return change(value)


def _inf_to_null(value: Any) -> Any:
    return None if isinstance(value, float) and math.isinf(value) else value


def _null_to_inf(value: Any) -> Any:
    return math.inf if value is None else value


_COST_KEYS = {"train_cost", "start_cost", "best_cost", "improvements"}
"""The fields of a controller's entry and its starts that hold costs (inf: diverged)."""


def save(doc: dict[str, Any], path: Path) -> None:
    """Write a tuning document atomically.

    A cost that is infinite (its run diverged: a start point that does not hold the
    platform, say) has no JSON number: it is written as null and read back as inf.
    """
    write_json(path, _leaves(doc, _inf_to_null))


def load(path: str | Path) -> dict[str, Any]:
    """Read a tuning document written by `tune` (or `maryland-bench tune`), checked whole.

    Everything a reader of the file uses is checked before it is returned (`_check_document`):
    the protocol (with the physics of a file from before the protocol named one,
    `LEGACY_PHYSICS`, and no random held-out set where it names none), every controller's
    spec, gains and training cost, and every comparison's pair of controllers.

    Raises
    ------
    ValueError
        Missing or unreadable file, or a document that is incomplete or inconsistent
        (the message names the file and what is wrong).
    """
    path = Path(path)
    doc = read_document(path, "tuned gains file", fmt="json")
    try:
        _check_document(doc)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"tuned gains file {path} is malformed: {exc}") from None
    for entry in doc["controllers"].values():  # null costs are diverged runs: inf again
        for record in (entry, *entry.get("starts", ())):
            for key in _COST_KEYS & record.keys():
                record[key] = _leaves(record[key], _null_to_inf)
    return doc


_PROTOCOL_KEYS = ("error", "trajectory", "cost", "budget", "starts", "optimizer", "seed", "heldout")
"""What every tuning file's protocol holds (the rest has defaults for older files)."""


def _table(value: Any, what: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ValueError(f"{what} must be a table, got {type(value).__name__}")
    return value


def _cost(value: Any, what: str) -> None:
    if value is not None and (isinstance(value, bool) or not isinstance(value, int | float)):
        raise ValueError(f"{what} must be a number or null, got {value!r}")


def _check_document(doc: dict[str, Any]) -> None:
    """Raise ValueError for the first part of a tuning document a reader cannot use;
    fill the protocol's defaults for files written before they were recorded."""
    for key in ("protocol", "controllers", "comparisons"):
        if key not in doc:
            raise ValueError(f"missing {key!r}")
    protocol = _table(doc["protocol"], "protocol")
    missing = [k for k in _PROTOCOL_KEYS if k not in protocol]
    if missing:
        raise ValueError(f"protocol: missing {', '.join(map(repr, missing))}")
    if "integrator" not in protocol:  # a file from before the protocol said
        protocol.update(LEGACY_PHYSICS)
        protocol.setdefault("params", LEGACY_PARAMS)
    protocol.setdefault("random_heldout", 0)
    protocol.setdefault("sensors", None)
    protocol.setdefault("params", None)
    if not isinstance(protocol["heldout"], list):
        raise ValueError(f"protocol: heldout must be a list, got {protocol['heldout']!r}")
    try:
        Protocol.from_dict(protocol).validate()
    except (ValueError, TypeError) as exc:
        raise ValueError(f"protocol: {exc}") from None
    controllers = _table(doc["controllers"], "controllers")
    if not controllers:
        raise ValueError("controllers names no controller")
    for label, entry in controllers.items():
        entry = _table(entry, f"controller {label!r}")
        for key in ("controller", "gains", "train_cost"):
            if key not in entry:
                raise ValueError(f"controller {label!r}: missing {key!r}")
        gains = _table(entry["gains"], f"controller {label!r}: gains")
        for name, value in gains.items():
            _cost(value, f"controller {label!r}: gain {name!r}")
        _cost(entry["train_cost"], f"controller {label!r}: train_cost")
        if not isinstance(entry["controller"], str):
            raise ValueError(f"controller {label!r}: controller must be a spec string")
        try:
            build_controller(entry["controller"])
        except ValueError as exc:
            raise ValueError(f"controller {label!r}: {exc}") from None
    if not isinstance(doc["comparisons"], list):
        raise ValueError("comparisons must be a list")
    for i, pair in enumerate(doc["comparisons"]):
        pair = _table(pair, f"comparison {i + 1}")
        for key in ("special_case", "general"):
            if pair.get(key) not in controllers:
                raise ValueError(
                    f"comparison {i + 1}: {key} {pair.get(key)!r} is not one of its "
                    f"controllers {list(controllers)}"
                )
        for metric, spread in _table(
            pair.get("random_heldout_ratio", {}), f"comparison {i + 1}: random_heldout_ratio"
        ).items():
            what = f"comparison {i + 1}: random_heldout_ratio {metric!r}"
            spread = _table(spread, what)
            keys = ("cases", "failed", "median", "p5", "p95") if "median" in spread else ()
            for key in keys:
                if key not in spread:
                    raise ValueError(f"{what}: missing {key!r}")
                _cost(spread[key], f"{what}: {key}")


def protocol_settings(doc: dict[str, Any]) -> RunSettings:
    """A tuning document's run settings: its plant, physics and rig (as `load` read it)."""
    return Protocol.from_dict(doc["protocol"]).settings
