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

The package by concept: `protocol` (what the tuned controllers share, the held-out
cases), `space` (search spaces, candidates), `costs` (a point's cost from its runs,
through `bench.runs.execute_many`), `objective` (the score objective), `search` (the
training cost, the starts, one candidate's search), `evaluation` (held-out cases, the
physics check, the ratios),
`assessment` (convergence verdicts from the recorded searches), `runner` (`tune`) and
`files` (`save`, `load`).
"""

from .assessment import NESTED_SLACK, assess, assess_start
from .evaluation import physics_check
from .files import load, protocol_settings, save, tuned_entry
from .objective import SuiteCost
from .protocol import (
    COSTS,
    HELDOUT,
    LEGACY_PARAMS,
    LEGACY_PHYSICS,
    OBJECTIVES,
    PHYSICS_TOLERANCE,
    RANDOM_HELDOUT,
    RANDOM_PAYLOAD,
    REFERENCE_REFINEMENT,
    TRAIN_SPLIT,
    VALIDATION_SPLIT,
    Protocol,
    random_heldout,
)
from .runner import tune
from .search import TuningCost, TuningFailed, start_points
from .space import Candidate, SearchSpace, candidate

__all__ = [
    "COSTS",
    "HELDOUT",
    "LEGACY_PARAMS",
    "LEGACY_PHYSICS",
    "NESTED_SLACK",
    "OBJECTIVES",
    "PHYSICS_TOLERANCE",
    "RANDOM_HELDOUT",
    "RANDOM_PAYLOAD",
    "REFERENCE_REFINEMENT",
    "TRAIN_SPLIT",
    "VALIDATION_SPLIT",
    "Candidate",
    "Protocol",
    "SearchSpace",
    "SuiteCost",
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
    "start_points",
    "tune",
    "tuned_entry",
]
