"""Tuned controllers on the held-out cases, at the protocol's and the reference physics."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...bench import accuracy
from ...bench.executors import Workers
from ...bench.runs import RunConfig, RunRecord, execute_many
from ...physics.sensors import quantises
from .objective import loaded_suite, split_cost
from .protocol import COSTS, PHYSICS_TOLERANCE, Protocol, random_heldout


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
    """What the tuning document keeps of a run (a `runs.RecordReducer`: picklable, small)."""

    cost: str

    def __call__(self, record: RunRecord) -> dict[str, Any]:
        if record.status != "ok":
            return {"status": record.status, "reason": record.reason}
        m = record.metrics
        return {
            "status": "ok",
            "cost": float(sum(m[COSTS[self.cost]])),
            "sse_torque": float(sum(m["sse_torque"])),
            "sse_angle": float(sum(m["sse_angle"])),
        }


def evaluate(entries: dict[str, dict], protocol: Protocol, workers: Workers) -> None:
    """Re-simulate every tuned controller on the training run and the held-out cases,
    at the protocol's physics and at the reference physics (`physics_check`); under the
    score objective, on the training and the validation split (`evaluate_on_splits`).
    All the runs go to `workers` together (`runs.execute_many`)."""
    if protocol.on_splits:
        evaluate_on_splits(entries, protocol, workers)
        return
    cases, configs = _case_configs(entries, protocol, protocol.physics)
    _, references = _case_configs(entries, protocol, protocol.reference_physics)
    summary = _CaseSummary(protocol.cost)
    summaries_all = iter(execute_many([*configs, *references], summary, workers=workers))
    for entry in entries.values():
        summaries = {case: next(summaries_all) for case in cases}
        entry["train_metrics"] = summaries.pop("train")
        entry["heldout"] = {case: s.get("cost") for case, s in summaries.items()}
        entry["heldout_metrics"] = summaries
    for entry in entries.values():
        reference = {case: next(summaries_all).get("cost") for case in cases}
        entry["physics_check"] = physics_check(entry, reference, protocol)


def evaluate_on_splits(entries: dict[str, dict], protocol: Protocol, workers: Workers) -> None:
    """The score objective's evaluation: every tuned controller on the training and the
    validation split, at the protocol's physics and at the reference physics.

    Fills per entry ``train_metrics`` (cost, score, per-task scores, failed tasks),
    ``heldout`` ({"validation": cost}), ``heldout_metrics`` and ``physics_check``.
    """
    specs = [e["controller"] for e in entries.values()]
    splits = (protocol.split, protocol.validation)
    at = {
        (split, name): split_cost(split, specs, physics, workers=workers)
        for split in splits
        for name, physics in (("protocol", None), ("reference", protocol.reference_physics))
    }
    for k, entry in enumerate(entries.values()):
        train, validation = (at[split, "protocol"][k] for split in splits)
        entry["train_metrics"] = {"status": "ok", **train}
        entry["heldout"] = {"validation": validation["cost"]}
        entry["heldout_metrics"] = {"validation": {"status": "ok", **validation}}
        costs = {
            case: at[split, "reference"][k]["cost"]
            for case, split in zip(("train", "validation"), splits, strict=True)
        }
        entry["physics_check"] = physics_check(entry, costs, protocol)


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
        "tolerance": accuracy.QUANTISED_RTOL if _quantised(protocol) else PHYSICS_TOLERANCE,
    }


def _quantised(protocol: Protocol) -> bool:
    """Whether a run of the protocol goes through an encoder or a PWM amplifier."""
    if protocol.on_splits:  # the splits as the objective loaded them (once per process)
        return any(
            quantises(t.settings.sensors)
            for name in (protocol.split, protocol.validation)
            for t in loaded_suite(name).tasks
        )
    return quantises(protocol.settings.sensors)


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


def comparisons(entries: dict[str, dict], pairs: list[tuple[str, str]], protocol) -> list[dict]:
    """Special case / nested family ratios of the torque and angle SSE, per case, and
    their median and 5–95 % range over the random held-out set."""
    if protocol.on_splits:
        return [_split_comparison(entries[a], entries[b], a, b) for a, b in pairs]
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


def _split_comparison(a: dict, b: dict, special: str, general: str) -> dict[str, Any]:
    """Special case / nested family under the score objective: the ratio of their costs
    (1 / score) on each split, and per task the ratio of their task scores."""
    tasks = {
        split: {t: _ratio(m["tasks"].get(t), b_m["tasks"].get(t)) for t in m["tasks"]}
        for split, m, b_m in (
            ("train", a["train_metrics"], b["train_metrics"]),
            ("validation", a["heldout_metrics"]["validation"], b["heldout_metrics"]["validation"]),
        )
    }
    return {
        "special_case": special,
        "general": general,
        "train_cost_ratio": _ratio(a["train_cost"], b["train_cost"]),
        "validation_cost_ratio": _ratio(a["heldout"]["validation"], b["heldout"]["validation"]),
        "task_score_ratio": tasks,
    }
