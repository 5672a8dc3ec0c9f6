"""Convergence verdicts of a tuning, from what its searches recorded (pure functions)."""

from __future__ import annotations

import math
from typing import Any

NEAR_BEST = 0.01
"""`evaluations_to_1pct`: evaluations until the best cost is within 1 % of the final best."""

FLAT_TAIL, FLAT_TOLERANCE, FLAT_MIN_TAIL = 0.25, 1e-3, 100
"""A start's curve has flattened when its last quarter — at least 100 evaluations — improved
the best cost by less than 0.1 %."""

NESTED_SLACK = 1e-3
"""A nested family may end at most 0.1 % above its special case (rounding: FOPID(λ = μ = 1)
equals the PID to ~1e-12, not bit for bit)."""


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
        best_start = next(
            (s for s in entry["starts"] if s.get("selected")),
            min(entry["starts"], key=lambda s: s["best_cost"]),
        )
        entry["spread"] = (max(costs) - min(costs)) / min(costs) if len(costs) > 1 else 0.0
        entry["starts_near_best"] = sum(1 for c in costs if c <= best * (1 + NEAR_BEST))
        entry["converged"] = bool(best_start["converged"] and math.isfinite(best))
        entry["notes"] = [] if math.isfinite(best) else ["every evaluation diverged"]
        handset = entry["starts"][0].get("start_cost")
        if handset is not None and math.isfinite(handset) and best > handset:
            entry["converged"] = False  # a tuned entry worse than its own start is a bug
            entry["notes"].append(
                f"training cost {best:.6g} is worse than its hand-set start's ({handset:.6g})"
            )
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
