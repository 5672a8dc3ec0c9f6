"""The closed-loop runner: a controller, a trajectory, a plant (docs/model.md §5–§7).

`simulate` is the one place where control laws and physics meet. Per control period
Tc: read θ, θ̇ at t_k, call `controller.update` exactly once, clip the voltage to
±V_max, hold it for Tc while the plant advances Tc/dt physics steps.

By concept:

- `settings` — `RunSettings`, a run's physics and rig, validated once; the registries
  of plants (`PLANTS`) and motors (`MOTORS`); the default physics (`resolve_physics`);
- `plants` — the `Plant` interface and its two plants: "mujoco", the coupled mechanism
  in MuJoCo (loop closures, full dynamics), motors as the Python callback ("python") or
  MuJoCo's ``<dcmotor>`` ("native"); "decoupled", the paper's independent-joint model,
  each motor alone with the oracle's load along the *desired* motion, exact ZOH;
- `references` — the desired motion and what it asks of the motors;
- `loop` — `ClosedLoop`, a run: its references, the controller's view, its plant, its
  rare checks (`clip_voltage`, `hold`) and result; what the Gymnasium environment steps
  one period at a time;
- `lockstep` — the loop over rows: `simulate` (one run), `simulate_batch` (many), each
  run still `simulate`'s bit for bit, every condition of a run (noise, sensors, PWM,
  disturbances, parameters, length) an operation on its rows; its physics one seam
  with three backends (`PhysicsBatch`: the rows of one `mujoco.batch.Batch`, which the
  vector environment steps too; `StepPhysics`: one MjData; `DecoupledPhysics`);
  `Episode`, the loop of one run given its voltage period by period (what the
  environments step); `lockstep_key`, what runs share to go in one batch;
- `result` — `SimulationResult` and `SimulationDiverged`.

A real rig's imperfections are settings, all off by default: disturbances (load torques,
pushes on the platform, payload steps; `physics.disturbances`) and sensors (encoder,
measurement delay, PWM levels; `physics.sensors`). Coulomb friction comes with `Params`.
"""

from .lockstep import (
    BATCHED_MOTORS,
    PER_RUN,
    SHARED,
    BatchRow,
    DecoupledPhysics,
    Episode,
    PhysicsBatch,
    StepPhysics,
    lockstep_key,
    simulate,
    simulate_batch,
)
from .loop import ClosedLoop, check_controller, clip_voltage, reachable_run_times
from .plants import CLOSURE_LIMIT_M, DecoupledPlant, MujocoPlant, Plant, mujoco_messages
from .result import SimulationDiverged, SimulationResult
from .settings import (
    DEFAULT_CONTROL_PERIOD,
    EXACT,
    INTEGRATORS,
    MOTORS,
    NOISE_KEYS,
    PLANTS,
    RunSettings,
    check_integrator,
    check_model_compiles,
    check_noise,
    check_plant_params,
    physics_times,
    resolve_physics,
    sample_times,
    steps_per_period,
)

__all__ = [
    "BATCHED_MOTORS",
    "CLOSURE_LIMIT_M",
    "DEFAULT_CONTROL_PERIOD",
    "EXACT",
    "INTEGRATORS",
    "MOTORS",
    "NOISE_KEYS",
    "PER_RUN",
    "PLANTS",
    "SHARED",
    "BatchRow",
    "ClosedLoop",
    "DecoupledPhysics",
    "DecoupledPlant",
    "Episode",
    "MujocoPlant",
    "PhysicsBatch",
    "Plant",
    "RunSettings",
    "SimulationDiverged",
    "SimulationResult",
    "StepPhysics",
    "check_controller",
    "check_integrator",
    "check_model_compiles",
    "check_noise",
    "check_plant_params",
    "clip_voltage",
    "lockstep_key",
    "mujoco_messages",
    "physics_times",
    "reachable_run_times",
    "resolve_physics",
    "sample_times",
    "simulate",
    "simulate_batch",
    "steps_per_period",
]
