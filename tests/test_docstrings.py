"""Every public name has a docstring; the main API's are numpydoc with every parameter.

As python-control's docstrings test does: public = listed in a module's `__all__`. For
the functions and classes a user calls first (`NUMPYDOC`), the docstring must have a
``Parameters`` section naming every argument and, for functions that return something,
a ``Returns`` section.
"""

import importlib
import inspect
import re

import pytest

PUBLIC_MODULES = [
    "maryland_mj",
    "maryland_mj.physics",
    "maryland_mj.physics.params",
    "maryland_mj.physics.kinematics",
    "maryland_mj.physics.layout",
    "maryland_mj.physics.dynamics",
    "maryland_mj.physics.actuator",
    "maryland_mj.physics.motor_callbacks",
    "maryland_mj.physics.model",
    "maryland_mj.physics.trajectories",
    "maryland_mj.physics.linearize",
    "maryland_mj.simulation",
    "maryland_mj.simulation.settings",
    "maryland_mj.simulation.plants",
    "maryland_mj.simulation.references",
    "maryland_mj.simulation.loop",
    "maryland_mj.simulation.lockstep",
    "maryland_mj.simulation.result",
    "maryland_mj.env",
    "maryland_mj.vector_env",
    "maryland_mj.bench.registry",
    "maryland_mj.bench.runs",
    "maryland_mj.bench.executors",
    "maryland_mj.bench.metrics",
    "maryland_mj.bench.outputs",
    "maryland_mj.bench.baseline",
    "maryland_mj.bench.recording",
    "maryland_mj.bench.viewing",
    "maryland_mj.experiments.sweep",
    "maryland_mj.experiments.studies",
    "maryland_mj.experiments.sweep_file",
    "maryland_mj.experiments.tuning",
    "maryland_mj.experiments.tuning.costs",
    "maryland_mj.experiments.optimizers",
    "maryland_mj.controllers",
    "maryland_mj.controllers.base",
    "maryland_mj.controllers.pid",
    "maryland_mj.controllers.fopid",
    "maryland_mj.controllers.fractional",
    "maryland_mj.controllers.design",
    "maryland_mj.controllers.presets",
    "maryland_mj.controllers.policy",
    "maryland_mj.controllers.lqr",
    "maryland_mj.controllers.residual",
    "maryland_mj.bench.policies",
]

NUMPYDOC = [
    "maryland_mj.simulate",
    "maryland_mj.SimulationResult",
    "maryland_mj.load_model",
    "maryland_mj.Params",
    "maryland_mj.MotorParams",
    "maryland_mj.state_from_platform",
    "maryland_mj.kinematics.inverse",
    "maryland_mj.kinematics.forward",
    "maryland_mj.kinematics.jacobian",
    "maryland_mj.kinematics.limb_state",
    "maryland_mj.dynamics.lagrangian",
    "maryland_mj.dynamics.inverse_dynamics",
    "maryland_mj.dynamics.mujoco_inverse_dynamics",
    "maryland_mj.physics.motor_callbacks.python_motor_callbacks",
    "maryland_mj.physics.linearize.linearize_home",
    "maryland_mj.physics.linearize.closed_loop_spectral_radius",
    "maryland_mj.physics.linearize.linearize_joint_space",
    "maryland_mj.bench.runs.run_all",
    "maryland_mj.bench.runs.execute_many",
    "maryland_mj.bench.executors.open_workers",
    "maryland_mj.experiments.tuning.costs.point_costs",
    "maryland_mj.bench.metrics.compute_metrics",
    "maryland_mj.experiments.optimizers.pattern_search",
    "maryland_mj.experiments.tuning.tune",
    "maryland_mj.controllers.PID",
    "maryland_mj.controllers.FOPID",
    "maryland_mj.controllers.fractional.oustaloup",
    "maryland_mj.controllers.fractional.refined_oustaloup",
    "maryland_mj.controllers.fractional.grunwald_letnikov_weights",
    "maryland_mj.controllers.fractional.discretize",
    "maryland_mj.controllers.fractional.GrunwaldLetnikov",
    "maryland_mj.controllers.design.motor_transfer_function",
    "maryland_mj.controllers.design.first_order_motor",
    "maryland_mj.controllers.design.bode_ideal_loop",
    "maryland_mj.controllers.design.loop_margins",
    "maryland_mj.controllers.PolicyController",
    "maryland_mj.controllers.lqr.LQR",
    "maryland_mj.controllers.lqr.lqr_gain",
    "maryland_mj.controllers.policy.observation_vector",
    "maryland_mj.controllers.ResidualPolicy",
    "maryland_mj.controllers.residual.Network",
    "maryland_mj.controllers.residual.residual_observation",
    "maryland_mj.bench.policies.read_policy",
    "maryland_mj.bench.policies.policy_entry",
    "maryland_mj.env.MarylandTrackingEnv",
    "maryland_mj.vector_env.MarylandTrackingVectorEnv",
    "maryland_mj.physics.trajectories.random_minimum_jerk",
    "maryland_mj.simulation.ClosedLoop",
    "maryland_mj.simulation.simulate",
    "maryland_mj.simulation.simulate_batch",
]


def _public():
    for module_name in PUBLIC_MODULES:
        module = importlib.import_module(module_name)
        assert module.__doc__, f"module {module_name} has no docstring"
        for name in module.__all__:
            obj = getattr(module, name)
            if inspect.isfunction(obj) or inspect.isclass(obj):
                yield f"{module_name}.{name}", obj


@pytest.mark.parametrize(
    ("name", "obj"), list(_public()), ids=lambda x: x if isinstance(x, str) else ""
)
def test_public_name_has_a_docstring(name, obj):
    assert inspect.getdoc(obj), f"{name} has no docstring"


def _resolve(path: str):
    module_name, _, attr = path.rpartition(".")
    try:
        return getattr(importlib.import_module(module_name), attr)
    except ModuleNotFoundError:  # e.g. maryland_mj.kinematics: an attribute, not a module path
        owner, _, sub = module_name.rpartition(".")
        return getattr(getattr(importlib.import_module(owner), sub), attr)


def _section(doc: str, title: str) -> str | None:
    """The body of a numpydoc section (title underlined with dashes), or None."""
    match = re.search(rf"^{title}\n-+\n(.*?)(?=^\S[^\n]*\n-+\n|\Z)", doc, re.M | re.S)
    return match.group(1) if match else None


def _documented_names(section: str) -> set[str]:
    names = set()
    for line in section.splitlines():
        if line and not line[0].isspace():
            head = line.split(" : ")[0]
            names.update(n.strip().lstrip("*") for n in head.split(","))
    return names


@pytest.mark.parametrize("path", NUMPYDOC)
def test_main_api_docstrings_are_numpydoc(path):
    obj = _resolve(path)
    doc = inspect.getdoc(obj) or ""
    target = obj.__init__ if inspect.isclass(obj) else obj
    signature = inspect.signature(target)
    params = [
        p
        for p in signature.parameters.values()
        if p.name not in ("self", "cls") and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
    ]
    if params and not (inspect.isclass(obj) and _is_dataclass_with_attribute_docs(obj)):
        section = _section(doc, "Parameters")
        assert section is not None, f"{path}: no Parameters section"
        missing = {p.name for p in params} - _documented_names(section)
        assert not missing, f"{path}: parameters not documented: {sorted(missing)}"
    if inspect.isfunction(obj) and signature.return_annotation not in (None, "None"):
        assert _section(doc, "Returns") is not None or _section(doc, "Yields") is not None, (
            f"{path}: no Returns section"
        )


def _is_dataclass_with_attribute_docs(cls) -> bool:
    """A result dataclass documents its fields one by one (attribute docstrings)."""
    import dataclasses

    return dataclasses.is_dataclass(cls) and cls.__name__.endswith("Result")
