"""The searches: the training cost, the starts, one candidate's multi-start search."""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...bench.executors import Workers
from ...bench.registry import ControllerSpec, format_spec
from ...bench.runs import RunConfig, RunRecord
from ...simulation import RunSettings
from ..optimizers import OPTIMIZERS, SearchResult
from .costs import cost_map, point_costs
from .objective import SuiteCost
from .protocol import COSTS, Protocol
from .space import Candidate, SearchSpace


class TuningFailed(RuntimeError):
    """A cost evaluation raised (the controller's code, not its gains: those cost inf) or
    its worker process died: the tuning stops there, nothing is written."""


@dataclass(frozen=True)
class TuningCost:
    """The training cost of a point in a candidate's search space (picklable; a
    `costs.PointCost`): the sum over the motors of the protocol's cost metric on one run
    of the training trajectory. A run that diverges, or gains the class refuses (a
    ValueError), cost inf; a run that raises anything else stops the tuning
    (`TuningFailed`), as does one whose worker process dies."""

    name: str
    fixed: dict[str, Any]
    space: SearchSpace
    trajectory: str
    cost: str
    settings: RunSettings = field(default_factory=RunSettings)
    """The runs' plant, physics and rig."""

    def __call__(self, x: np.ndarray) -> float:
        """The cost of one point, its run in this process (`costs.point_costs`)."""
        return point_costs(self, [x])[0]

    def configs(self, x: np.ndarray) -> list[RunConfig]:
        """The training run at `x`; none for keywords the class refuses (inf)."""
        try:
            spec = ControllerSpec.parse(self._spec(x))
        except ValueError:
            return []
        return [RunConfig(spec, self.trajectory, self.settings, name="train")]

    def value(self, record: RunRecord) -> float:
        """The run's cost (inf: diverged, refused, not finite), or `TuningFailed`."""
        if record.status == "ok":
            return float(sum(record.metrics[COSTS[self.cost]]))
        if record.cause in ("diverged", "refused", "not finite"):
            return math.inf
        # A bug is no cost: it would pass for a diverged run.
        how = ":" if record.cause == "lost" else " raised"
        raise TuningFailed(f"evaluating {record.config.controller}{how} {record.reason}")

    def point_cost(self, values: list[float]) -> float:
        """The cost of the point's one run."""
        return values[0]

    def _spec(self, x: np.ndarray) -> str:
        return format_spec(self.name, {**self.fixed, **self.space.decode(np.asarray(x))})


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


def reusable_starts(
    previous: dict[str, Any] | None, protocol: Protocol, source: str
) -> dict[str, list[dict[str, Any]]]:
    """{controller label: start records} of an earlier tuning whose searches this one
    would repeat: the same protocol but for the seed and the budget, a deterministic
    optimiser and the same engine (`provenance.engine_differences`). Empty when nothing
    can be reused.

    A deterministic search (pattern search) from the same point, over the same space, on
    the same objective, makes the same evaluations whatever the seed: the hand-set start
    of every seed repeats the first tuning's. So does a search under another budget when
    neither budget bound it (it stopped on its own mesh criterion before either was
    reached). `search_candidate` takes such a start's record instead of searching again
    (`_replay`), once two of its costs (its first and best points) re-evaluate to the
    recorded values bit for bit. Each record kept names ``source`` in ``reused_from``;
    its evaluations count in the tuning cost as if made.
    """
    from ...bench.provenance import engine_differences

    if previous is None or protocol.optimizer != "pattern":
        return {}
    free = ("seed", "budget")
    mine = {k: v for k, v in protocol.to_dict().items() if k not in free}
    theirs = {k: v for k, v in previous["protocol"].items() if k not in free}
    if mine != theirs or engine_differences(previous.get("versions")):
        return {}
    budget = Protocol.from_dict(previous["protocol"]).per_start
    return {
        label: [
            {**start, "reused_from": source, "bounds": entry["bounds"], "per_start": budget}
            for start in entry["starts"]
        ]
        for label, entry in previous["controllers"].items()
    }


def _replay(
    fun: TuningCost | SuiteCost,
    label: str,
    x0: np.ndarray,
    cand: Candidate,
    reusable: Sequence[dict],
    per_start: int,
    evaluate: Callable,
) -> tuple[SearchResult, dict[str, Any]] | None:
    """A reusable start of the same label, point and bounds, made under this budget per
    start or bound by neither, whose first and best costs re-evaluate bit for bit, as
    (result, record); None when there is none."""
    start, bounds = cand.space.decode(x0), json.loads(json.dumps(cand.space.to_json()))
    for record in reusable:
        if record["label"] != label or record["start"] != start or record["bounds"] != bounds:
            continue
        spent = record["evaluations"]
        # Pattern search checks its mesh before its budget: a search that stopped itself
        # with budget to spare made complete polls only, under any budget it stays inside.
        unbound = record["stopped_itself"] and spent < record["per_start"] and spent <= per_start
        if record["per_start"] != per_start and not unbound:
            continue
        best = cand.space.encode(record["best"])
        if evaluate(fun, [x0, best]) != [record["start_cost"], record["best_cost"]]:
            continue  # the objective changed since: search again
        result = SearchResult(
            best,
            record["best_cost"],
            record["evaluations"],
            record["stopped"],
            record["stopped_itself"],
        )
        kept = ("label", "start", "start_cost", "best", "best_cost", "evaluations")
        kept += ("stopped", "stopped_itself", "improvements", "reused_from")
        return result, {k: record[k] for k in kept}
    return None


def search_candidate(
    cand: Candidate,
    protocol: Protocol,
    workers: Workers,
    nested: dict[str, float] | None,
    progress: Callable[[str], None] | None,
    reusable: Sequence[dict[str, Any]] = (),
) -> tuple[SearchResult, list[dict[str, Any]]]:
    """Every start's search; the best result and the per-start records.

    The best start is the one of lowest training cost; under the score objective, the
    one of lowest validation cost among the starts that end no worse on the training
    split than the first (the spec's own, hand-set values): selection reads the
    validation split, and a tuning never ends worse than its hand-set start. A start
    found in ``reusable`` (`reusable_starts`) is taken from there, not searched again.
    The costs' runs go to `workers` through `runs.execute_many`, a poll or a generation
    at a time (`costs.cost_map`).
    """
    fun = cost_function(cand, protocol)
    # A poll or a generation in batches where one worker runs it, one run per task on a
    # pool (the same costs bit for bit, docs/batching.md).
    evaluate = cost_map(workers)
    optimizer = OPTIMIZERS[protocol.optimizer]
    results, records = [], []
    starts = start_points(cand, protocol, nested)
    for i, (label, x0) in enumerate(starts):
        replayed = _replay(fun, label, x0, cand, reusable, protocol.per_start, evaluate)
        if replayed is not None:
            res, record = replayed
        else:
            res = optimizer(
                fun,
                x0,
                cand.space.bounds(),
                max_evaluations=protocol.per_start,
                map=evaluate,
                seed=protocol.seed + i,
            )
            record = _start_record(label, x0, res, cand.space)
        records.append(record)
        validation = ""
        if protocol.on_splits:
            records[-1]["validation_cost"] = _validation_cost(fun, res.x, protocol, evaluate)
            validation = f", validation cost {records[-1]['validation_cost']:.6g}"
        if progress is not None:
            reused = f", reused from {record['reused_from']}" if "reused_from" in record else ""
            progress(
                f"{cand.label}: start {i + 1}/{len(starts)} ({label}): best cost "
                f"{res.fun:.6g} after {res.evaluations} evaluations ({res.reason})"
                f"{validation}{reused}"
            )
        results.append(res)
    chosen = _choose(results, records, protocol)
    for k, record in enumerate(records):
        record["selected"] = k == chosen
    return results[chosen], records


def cost_function(cand: Candidate, protocol: Protocol) -> TuningCost | SuiteCost:
    """The protocol's cost of a candidate's points: the score objective on the training
    split (`objective.SuiteCost`) or a paper cost on the training trajectory."""
    if protocol.on_splits:
        return SuiteCost(cand.name, cand.fixed, cand.space, protocol.split)
    return TuningCost(
        cand.name, cand.fixed, cand.space, protocol.trajectory, protocol.cost, protocol.settings
    )


def _validation_cost(
    fun: SuiteCost, x: np.ndarray, protocol: Protocol, evaluate: Callable
) -> float:
    (cost,) = evaluate(SuiteCost(fun.name, fun.fixed, fun.space, protocol.validation), [x])
    return cost


def _choose(results: list[SearchResult], records: list[dict], protocol: Protocol) -> int:
    """The index of the best start (`search_candidate`)."""
    if not protocol.on_splits:
        return min(range(len(results)), key=lambda k: (results[k].fun, k))
    handset = records[0]["start_cost"]
    eligible = [k for k, r in enumerate(results) if handset is None or r.fun <= handset]
    return min(eligible or [0], key=lambda k: (records[k]["validation_cost"], k))


def order_nested(cands: list[Candidate]) -> tuple[list[Candidate], dict[str, str]]:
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


def nested_start(cand: Candidate, special_entry: dict) -> dict[str, float]:
    _, fixed_values = cand.cls.special_case
    return {**special_entry["gains"], **fixed_values}


def check_budget(cands: list[Candidate], protocol: Protocol) -> None:
    if protocol.optimizer != "de":
        return
    from ..optimizers import DE_POPULATION

    for cand in cands:
        need = DE_POPULATION * len(cand.space.names)
        if protocol.per_start < need:
            raise ValueError(
                f"budget {protocol.budget} over {protocol.starts} starts leaves "
                f"{protocol.per_start} evaluations per start; differential evolution needs "
                f"{need} for {cand.label!r} (one generation)"
            )
