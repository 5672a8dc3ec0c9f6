"""Tuned controllers on the held-out cases, at the protocol's and the reference physics."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...bench import accuracy
from ...bench.executors import batched_map
from ...bench.runs import RunConfig, execute, execute_many
from ...physics.sensors import quantises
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
    """Run one config and keep only what the tuning document needs (picklable, small)."""

    cost: str

    def __call__(self, config: RunConfig) -> dict[str, Any]:
        return self._summary(execute(config))

    def many(self, configs: list[RunConfig]) -> list[dict[str, Any]]:
        """The summaries of several configs, their runs in batches (`execute_many`)."""
        return [self._summary(record) for record in execute_many(configs)]

    def _summary(self, record) -> dict[str, Any]:
        if record.status != "ok":
            return {"status": record.status, "reason": record.reason}
        m = record.metrics
        return {
            "status": "ok",
            "cost": float(sum(m[COSTS[self.cost]])),
            "sse_torque": float(sum(m["sse_torque"])),
            "sse_angle": float(sum(m["sse_angle"])),
        }


def evaluate(entries: dict[str, dict], protocol: Protocol, pool_map: Callable) -> None:
    """Re-simulate every tuned controller on the training run and the held-out cases,
    at the protocol's physics and at the reference physics (`physics_check`)."""
    cases, configs = _case_configs(entries, protocol, protocol.physics)
    _, references = _case_configs(entries, protocol, protocol.reference_physics)
    summarise = batched_map(pool_map)  # in batches in this process, one per task on a pool
    summaries_all = iter(summarise(_CaseSummary(protocol.cost), [*configs, *references]))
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


def comparisons(entries: dict[str, dict], pairs: list[tuple[str, str]], protocol) -> list[dict]:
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
