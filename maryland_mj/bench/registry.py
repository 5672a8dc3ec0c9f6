"""Controllers by name: built-in presets and classes, or a user's `module:Class`.

A controller spec is `NAME` or `NAME(key=value, ...)`:

- presets: `pid` and `fopid` (the paper's gains and loops), `pid_ff` and `fopid_ff` (the
  same plus the oracle's feed-forward voltage), `stiff_pid` (a position PID that tracks
  the paper trajectory: KP = 300, KI = 3000, KD = 10) and `model_based` (it plus the
  feed-forward), `tuned_{pid,fopid}_{speed,position}` (the committed fair tuning);
- model-based baselines: `ctc` (computed torque), `adrc` (linear ADRC), `lqr` (discrete
  LQR with integral action on the oracle's linearisation at home), and `tuned_ctc`,
  `tuned_adrc`, `tuned_lqr` (the same tuned by the fair protocol);
- a learned baseline: `residual(policy=NAME_OR_FILE)`, a residual policy on a classical
  controller (`bench.policies`; ``maryland-bench learn`` trains one);
- classes: `PID`, `FOPID` (keywords are their constructor arguments);
- a user's class: `package.module:Class` or `path/to/file.py:Class`, a subclass of
  `maryland_mj.controllers.Controller`, with its constructor's keywords.

Values are Python literals (numbers, strings, True/False); a bare word is a string,
so `PID(kp=300, error=position)` works. Several specs are separated by commas at the
top level: `pid,fopid(method=gl),mymod:MyPD(kp=50)`.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib
import importlib.util
import inspect
import os
import re
import sys
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from maryland_mj.controllers import FOPID, PID, Controller, paper_fopid, paper_pid
from maryland_mj.controllers.adrc import ADRC
from maryland_mj.controllers.base import ERROR_SIGNALS
from maryland_mj.controllers.ctc import ComputedTorque
from maryland_mj.controllers.lqr import LQR
from maryland_mj.controllers.residual import ResidualPolicy

from ..documents import read_document, shipped_file

__all__ = [
    "BUILTIN",
    "TUNINGS",
    "ControllerSpec",
    "anchored_spec",
    "build_controller",
    "controller_spec",
    "format_spec",
    "parse_spec",
    "spec_label",
    "split_specs",
    "tuned_file",
]


def stiff_pid(**overrides: Any) -> PID:
    """A stiff position PID that tracks the paper trajectory (reference, not the paper's)."""
    pid = PID(**{"kp": 300.0, "ki": 3000.0, "kd": 10.0, "error": "position", **overrides})
    pid.name = "stiff_pid"
    return pid


def ctc(**overrides: Any) -> ComputedTorque:
    """Computed-torque control with the Lagrangian oracle of the nominal plant as its model.

    The model is built here, outside `maryland_mj.controllers` (which never imports the plant): the
    joint-space M(θ), h(θ, θ̇) of `physics.dynamics.joint_space_voltage` for `Params()`,
    the nominal design every suite task and preset assumes.
    """
    from ..physics.dynamics import joint_space_voltage

    controller = ComputedTorque(**{"model": joint_space_voltage(), **overrides})
    controller.name = "ctc"
    return controller


@functools.cache
def _home_joint_model() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(A, B) of `physics.linearize.linearize_joint_space` for `Params()` (computed once)."""
    from ..physics.linearize import linearize_joint_space

    plant = linearize_joint_space()
    return np.array(plant.A), np.array(plant.B)


def lqr(**overrides: Any) -> LQR:
    """Discrete LQR tracking on the oracle's joint-space model of the nominal plant, at home.

    The model is built here, outside `maryland_mj.controllers`: the joint-space oracle in
    volts (`physics.dynamics.joint_space_voltage`, the model `ctc` uses and the one that
    makes the feed-forward voltage) linearised about the home pose for `Params()`, on the
    state (θ, θ̇) and the three voltages.
    """
    # Why this model and not `linearize_home` (MuJoCo's own, by mjd_transitionFD): the
    # controller measures θ and θ̇ of the three input joints and commands their voltages.
    # MuJoCo's linearisation has 39 states — every passive hinge's angle and speed and
    # the three motor currents — that it does not see (state feedback on it would need
    # an observer), its fast modes are the soft loop closures (a modelling choice, ~4 ms)
    # and the electrics (−Ra/La ≈ −174 1/s), and it is sampled at implicitfast's 0.5 ms,
    # not the control period. Its six slow poles are this model's to 1e-3, and the
    # electrical pole lies about 4x beyond the loop's (|s| ≈ 40–45 1/s with the default
    # weights), so steady electrics (V = Ra/Kt·T + Kv θ̇, the feed-forward's own
    # convention) is a fair model: closed around MuJoCo's full linearisation the gain
    # stays stable, damping 0.68 instead of the design's 0.74 (tests/test_lqr.py). The
    # model keeps the joints' coupling (off-diagonal inertia, gravity's stiffness), so
    # the gain is 3 x 9 (its cross-joint terms 0.1–5 % of the joint's own).
    a, b = _home_joint_model()
    controller = LQR(**{"model": (a, b), **overrides})
    controller.name = "lqr"
    return controller


class TrainedResidual(ResidualPolicy):
    """A residual policy file (`bench.policies`) as a controller: its base controller
    (a spec in the file, built here) plus its network.

    Parameters
    ----------
    policy : str
        A committed policy's name (``ppo_residual_seed0``, in ``maryland_mj/policies/``)
        or the path of a ``.npz`` written by ``maryland-bench learn`` (default: the
        committed policy of training seed 0).
    """

    name = "residual"

    DEFAULT_POLICY: ClassVar[str] = "ppo_residual_seed0"
    """What ``residual`` alone runs: the committed policy of training seed 0."""

    def __init__(self, policy: str = DEFAULT_POLICY) -> None:
        from .policies import policy_path, read_policy

        path = policy_path(policy)
        header, network = read_policy(path)
        try:
            base = build_controller(header["base"])
        except ValueError as exc:
            raise ValueError(f"policy file {path}: its base controller: {exc}") from None
        super().__init__(base, network, scale=header["scale"], every=header["every"])
        self.policy = policy

    @staticmethod
    def files(kwargs: dict[str, Any]) -> tuple[Path, ...]:
        """The data files a spec's keywords name (its fingerprint covers them)."""
        from .policies import policy_path

        return (policy_path(str(kwargs.get("policy", TrainedResidual.DEFAULT_POLICY))),)

    def describe(self) -> dict:
        # The policy names its file, and the file its base: the settings a spec rebuilds
        # it from (the file's content enters the fingerprint, `files`).
        return Controller.describe(self)


def _named(factory: Callable[..., Controller], name: str, **preset: Any):
    def build(**overrides: Any) -> Controller:
        controller = factory(**{**preset, **overrides})
        controller.name = name
        return controller

    build.__doc__ = f"{name}: {factory.__name__} with {preset}"
    build.target = target_class(factory)  # whose constructor types the keywords
    return build


def target_class(factory: Callable[..., Controller]) -> type:
    """The controller class a factory builds: the class itself, or a preset's class."""
    if isinstance(factory, type):
        return factory
    if hasattr(factory, "target"):
        return factory.target
    return typing.get_type_hints(factory)["return"]


BUILTIN: dict[str, Callable[..., Controller]] = {
    "pid": paper_pid,
    "fopid": paper_fopid,
    # The paper's gains with the oracle's feed-forward voltage added: the likely reading
    # of how its figures were obtained (its printed loop cannot hold the platform up).
    "pid_ff": _named(paper_pid, "pid_ff", feedforward=True),
    "fopid_ff": _named(paper_fopid, "fopid_ff", feedforward=True),
    "stiff_pid": stiff_pid,
    # Model-based reference: the stiff position PID plus the oracle's feed-forward voltage.
    "model_based": _named(stiff_pid, "model_based", feedforward=True),
    "PID": PID,
    "FOPID": FOPID,
    # Model-based baselines (the model built here, outside `maryland_mj.controllers`).
    "ctc": ctc,
    "ADRC": ADRC,
    "adrc": _named(ADRC, "adrc"),
    "lqr": lqr,
    # A learned residual on a classical controller, from a policy file (bench.policies).
    "residual": TrainedResidual,
}


TUNINGS = {**{error: f"_{error}" for error in ERROR_SIGNALS}, "baselines": ""}
"""The committed tunings (maryland_mj/tuned/tuned_{name}.json) and the suffix of their
presets' names: one per error signal of the PID and FOPID, and the model-based baselines
(which have no error signal) under the position protocol."""


def tuned_file(name: str) -> Path:
    """A committed tuning, maryland_mj/tuned/tuned_{name}.json (shipped); `name` is one of
    `TUNINGS`: an error signal, or "baselines"."""
    return shipped_file("tuned", f"tuned_{name}.json")


def _tuned_presets() -> dict[str, Callable[..., Controller]]:
    """`tuned_{controller}{suffix}` for every controller of the committed tunings
    (`TUNINGS`: ``tuned_pid_position``, ``tuned_ctc``).

    Each preset is its controller class with the tuned gains (and the fixed settings it
    was tuned with); keywords given to the preset override them, e.g.
    ``tuned_fopid_position(method=gl)``.
    """
    presets = {}
    for tuning, suffix in TUNINGS.items():
        try:
            path = tuned_file(tuning)
        except FileNotFoundError:  # not tuned yet: `maryland-bench tune` writes it
            continue
        try:
            doc = read_document(path, "committed tuning", fmt="json")
            found = {}
            for label, entry in doc["controllers"].items():
                cls_name, kwargs = parse_spec(entry["controller"])
                name = f"tuned_{spec_label(label)}{suffix}"
                found[name] = (_named(BUILTIN[cls_name], name, **kwargs), label)
        except Exception as exc:  # a damaged file must not take every command down
            DAMAGED_TUNINGS[path] = f"{type(exc).__name__}: {exc}".splitlines()[0]
            continue
        for name, (factory, label) in found.items():
            presets[name] = factory
            PRESET_TUNINGS[name] = (path, label)
    return presets


DAMAGED_TUNINGS: dict[Path, str] = {}
"""Committed tuning files that could not be read into presets, and why (their presets are
missing; `build_controller` of a ``tuned_*`` name says so)."""


PRESET_TUNINGS: dict[str, tuple[Path, str]] = {}
"""Preset name → (the committed tuning file it comes from, its label there)."""


"""Built-in controller names (presets and classes)."""

_SPEC_PATTERN = re.compile(r"^\s*(?P<name>[^()\s]+)\s*(?:\((?P<args>.*)\))?\s*$", re.S)


def split_specs(text: str) -> list[str]:
    """Split `a,b(x=1,y=2),c` at top-level commas."""
    parts, depth, current = [], 0, []
    for ch in text:
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
            if depth < 0:
                raise ValueError(f"unbalanced ')' in controller list {text!r}")
        if ch == "," and depth == 0:
            parts.append("".join(current).strip())
            current = []
        else:
            current.append(ch)
    if depth:
        raise ValueError(f"unbalanced '(' in controller list {text!r}")
    parts.append("".join(current).strip())
    if any(not p for p in parts):
        raise ValueError(f"empty controller name in list {text!r}")
    return parts


@dataclass(frozen=True)
class _Word:
    """A bare word in a spec (``error=position``): its type is the keyword's, decided later."""

    text: str


def _value(node: ast.expr, spec: str) -> Any:
    if isinstance(node, ast.Name):
        return _Word(node.id)
    try:
        return ast.literal_eval(node)
    except (ValueError, SyntaxError, TypeError):
        raise ValueError(
            f"controller spec {spec!r}: cannot read value {ast.unparse(node)!r}"
        ) from None


def _parse_call(spec: str) -> tuple[str, dict[str, Any]]:
    """(name, keywords) with bare words kept as `_Word`."""
    match = _SPEC_PATTERN.match(spec)
    if not match:
        raise ValueError(f"controller spec {spec!r}: expected NAME or NAME(key=value, ...)")
    name, args = match["name"], match["args"]
    if not (args and args.strip()):
        return name, {}
    try:
        call = ast.parse(f"f({args})", mode="eval").body
    except SyntaxError:
        raise ValueError(f"controller spec {spec!r}: cannot parse the arguments") from None
    if not (isinstance(call, ast.Call) and isinstance(call.func, ast.Name)) or call.args:
        raise ValueError(f"controller spec {spec!r}: expected NAME(key=value, ...)")
    kwargs: dict[str, Any] = {}
    for kw in call.keywords:
        if kw.arg is None:
            raise ValueError(f"controller spec {spec!r}: arguments must be key=value pairs")
        if kw.arg in kwargs:
            raise ValueError(f"controller spec {spec!r}: keyword {kw.arg!r} given twice")
        kwargs[kw.arg] = _value(kw.value, spec)
    return name, kwargs


def anchored_spec(spec: str) -> str:
    """The spec with the path of a controller file made absolute (``mine.py:MyPD(kp=1)``
    → ``/home/me/work/mine.py:MyPD(kp=1)``): what a stored score or tuning keeps, so that
    it finds the code again from any folder. Any other spec is returned as it is."""
    match = _SPEC_PATTERN.match(spec)
    if not match:
        return spec
    name = match["name"]
    module, colon, cls = name.rpartition(":")
    if not colon or not (module.endswith(".py") or "/" in module):
        return spec
    head = spec[: match.start("name")] + str(Path(module).resolve()) + ":" + cls
    return head + spec[match.end("name") :]


def parse_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """(name, keyword arguments) of one controller spec, values as written.

    Numbers, quoted strings, True/False/None are Python literals; a bare word
    (``error=position``) is returned as a string, and `build_controller` types it against
    the constructor (a string for a string argument, true/false for a flag).

    Raises
    ------
    ValueError
        Not ``NAME`` or ``NAME(key=value, ...)``, a repeated keyword, an unreadable value.
    """
    name, kwargs = _parse_call(spec)
    return name, {k: v.text if isinstance(v, _Word) else v for k, v in kwargs.items()}


_SCALARS = (bool, int, float, str)


def _expected_types(cls: type) -> dict[str, tuple[set[type], bool]]:
    """Per constructor argument: the scalar types it takes and whether None is allowed.

    From the annotations where they resolve, else from the default's type; arguments
    with neither are left out (any value goes).
    """
    try:
        hints = typing.get_type_hints(cls.__init__)
    except Exception:  # unresolvable annotations in a user's file: use the defaults
        hints = {}
    out = {}
    for param in inspect.signature(cls.__init__).parameters.values():
        hint = hints.get(param.name)
        # A union's members; any other generic (Callable[..., float], list[int]) is no
        # scalar: its arguments (a list of argument types, say) are not members.
        union = typing.get_origin(hint) in (typing.Union, types.UnionType)
        members = set(typing.get_args(hint)) if union else {hint}
        scalars = {t for t in members if t in _SCALARS}
        none_ok = type(None) in members or param.default is None
        if not scalars and param.default is not inspect.Parameter.empty:
            scalars = {type(param.default)} & set(_SCALARS)
        if scalars:
            out[param.name] = (scalars, none_ok)
    return out


def _typed(spec: str, key: str, value: Any, expected: tuple[set[type], bool]) -> Any:
    """`value` as the type `key` takes; ValueError naming both otherwise."""
    scalars, none_ok = expected
    if isinstance(value, _Word):
        word = value.text
        if bool in scalars and word.lower() in ("true", "false"):
            return word.lower() == "true"
        if none_ok and word.lower() == "none":
            return None
        if str in scalars:
            return word
        value = word
    elif value is None and none_ok:
        return None
    elif bool in scalars and isinstance(value, bool):
        return value
    elif isinstance(value, bool):
        pass  # True/False is no number
    elif int in scalars and isinstance(value, int):
        return value
    elif float in scalars and isinstance(value, int | float):
        return float(value)
    elif str in scalars and isinstance(value, str):
        return value
    wanted = " or ".join(
        {"bool": "true or false", "int": "an integer", "float": "a number", "str": "a word"}[
            t.__name__
        ]
        for t in sorted(scalars, key=lambda t: t.__name__)
    )
    raise ValueError(f"controller spec {spec!r}: {key} must be {wanted}, got {value!r}")


def typed_kwargs(spec: str, cls: type) -> dict[str, Any]:
    """The spec's keywords checked and converted against `cls`'s constructor.

    Booleans only from true/false, integers only from integers, floats from numbers,
    strings from words or quoted strings; an unknown keyword is an error.

    Raises
    ------
    ValueError
        Naming the spec and the keyword.
    """
    return _typed_kwargs(spec, _parse_call(spec)[1], cls)


def _typed_kwargs(spec: str, kwargs: dict[str, Any], cls: type) -> dict[str, Any]:
    """`typed_kwargs` of keywords read already (`_parse_call`)."""
    params = inspect.signature(cls.__init__).parameters
    open_kwargs = any(p.kind is p.VAR_KEYWORD for p in params.values())
    expected = _expected_types(cls)
    out = {}
    for key, value in kwargs.items():
        if key not in params and not open_kwargs:
            known = [p for p in params if p != "self"]
            raise ValueError(
                f"controller spec {spec!r}: unknown keyword {key!r} for {cls.__name__} "
                f"(it takes {', '.join(known) or 'no keywords'})"
            )
        if key in expected:
            out[key] = _typed(spec, key, value, expected[key])
        elif isinstance(value, _Word):
            out[key] = value.text
        else:
            out[key] = value
    return out


_SOURCES: dict[str, tuple[Path, ...]] = {}
"""Per `module:Class` / `file.py:Class` target: the source files of the user's code it
runs (`controller_sources`)."""


def _user_file(module: types.ModuleType) -> Path | None:
    """A module's source file if it is a user's code: not the standard library, not an
    installed package, not this project (whose files `code_fingerprint` covers)."""
    file = getattr(module, "__file__", None)
    if not file or not file.endswith(".py"):
        return None
    path = Path(file).resolve()
    if any(path.is_relative_to(root) for root in _not_user_roots()):
        return None
    return path if path.is_file() else None


def _not_user_roots() -> list[Path]:
    import site
    import sysconfig

    from .. import controllers

    keys = ("stdlib", "platstdlib", "purelib", "platlib")
    roots = [Path(sysconfig.get_paths()[k]).resolve() for k in keys]
    roots += [Path(p).resolve() for p in (*site.getsitepackages(), site.getusersitepackages())]
    return [
        *roots,
        Path(controllers.__file__).resolve().parent,
        Path(__file__).resolve().parents[1],
    ]


def _user_modules(module: types.ModuleType, pulled: set[str]) -> tuple[Path, ...]:
    """Source files of `module`, of the user modules its import pulled in (`pulled`:
    names new in sys.modules), and of those its globals reach (modules, classes and
    functions of a module imported before), recursively."""
    seen: dict[str, Path] = {}
    todo = [module, *(sys.modules[n] for n in sorted(pulled) if n in sys.modules)]
    while todo:
        mod = todo.pop()
        path = _user_file(mod)
        if path is None or mod.__name__ in seen:
            continue
        seen[mod.__name__] = path
        for value in vars(mod).values():
            if isinstance(value, types.ModuleType):
                todo.append(value)
            elif getattr(value, "__module__", None) in sys.modules:
                todo.append(sys.modules[value.__module__])
    return tuple(sorted(set(seen.values())))


def controller_sources(spec: str) -> tuple[Path, ...]:
    """The files a user's controller is made of: its module, the user modules it imports
    (helpers, constants) and the data files its class names (`Controller.data_files`);
    () for a built-in. What a stored result's fingerprint hashes besides the project's
    own code (`provenance.case_fingerprint`).

    Raises
    ------
    ValueError
        As `build_controller`, for a spec naming a class that cannot be loaded; a data
        file the class names that is not a file.
    """
    name, kwargs = parse_spec(spec)
    if name in BUILTIN or ":" not in name:
        files = getattr(BUILTIN.get(name), "files", None)
        return files(kwargs) if files else ()
    cls = _load_class(name)
    return _SOURCES[_source_key(name)] + _data_files(cls)


def _data_files(cls: type) -> tuple[Path, ...]:
    """The files `cls.data_files` names, relative ones from its module's folder."""
    names = getattr(cls, "data_files", ())
    if isinstance(names, str) or not all(isinstance(n, str) for n in names):
        raise ValueError(f"{cls.__qualname__}.data_files must be a tuple of paths, got {names!r}")
    folder = Path(inspect.getfile(cls)).resolve().parent
    paths = tuple(folder / n if not Path(n).is_absolute() else Path(n) for n in names)
    for path in paths:
        if not path.is_file():
            raise ValueError(f"{cls.__qualname__}.data_files names {path}, which is not a file")
    return paths


def _load_class(target: str) -> type:
    before = set(sys.modules)
    module = _load_module(target)
    if _source_key(target) not in _SOURCES:
        _SOURCES[_source_key(target)] = _user_modules(module, set(sys.modules) - before)
    return _class_of(module, target)


def _source_key(target: str) -> tuple[str, str]:
    return target, os.getcwd()  # a relative file.py names another file elsewhere


def _load_module(target: str) -> types.ModuleType:
    module_name = target.rpartition(":")[0]
    if module_name.endswith(".py") or "/" in module_name:
        path = Path(module_name)
        if not path.is_file():
            raise ValueError(f"controller file {path} not found")
        key = "maryland_user_" + hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:12]
        if key not in sys.modules:
            spec = importlib.util.spec_from_file_location(key, path)
            module = importlib.util.module_from_spec(spec)
            try:
                spec.loader.exec_module(module)
            except BaseException as exc:  # the user's file: a syntax error, SystemExit, ...
                _reraise_signal(exc)
                raise ValueError(
                    f"cannot load controller file {path}: {type(exc).__name__}: {exc}"
                ) from None
            sys.modules[key] = module
        return sys.modules[key]
    if not module_name or module_name.startswith("."):
        raise ValueError(
            f"cannot import controller module {module_name!r}: give an absolute module "
            "name (package.module:Class) or a file (path/to/file.py:Class)"
        )
    try:
        module = importlib.import_module(module_name)
    except BaseException as exc:  # ImportError, or whatever the module raises on import
        _reraise_signal(exc)
        raise ValueError(
            f"cannot import controller module {module_name!r}: {type(exc).__name__}: {exc}"
        ) from None
    return module


_PROBED: dict[tuple[str, str], str | None] = {}
"""User classes (``file.py:Class``, with the folder they were read in) built in a child
process already, and why that child ended itself (None: it did not)."""

PROBE_TIMEOUT_S = 120.0
"""How long a probe waits for a user's module and constructor (a slow one is let be)."""


def _probe_user_build(spec: str, name: str) -> None:
    """Load and build a user's controller first in a forked child process, once per class.

    A user's module or constructor may end the process (``os._exit(0)``), which no
    handler sees: in this process it would end the command with the user's status, 0
    with no output included, and pass a CI gate. The child says when it has built the
    controller (or failed to: the error is this process's to report, in one line); a
    child that ends without saying so ended itself, which is reported here as bad input.
    Once per class and folder, with the first spec's keywords: a fork costs ~15 ms, and
    a tuning builds its class at every point (in a worker, which `tune` gives user code).
    Where the platform has no fork, nothing is probed.

    Raises
    ------
    ValueError
        The module or the constructor ended its process.
    """
    key = (name, os.getcwd())  # `name`: the spec's, read already
    if key not in _PROBED and hasattr(os, "fork"):
        _PROBED[key] = _probe_in_child(spec, key)
    if _PROBED.get(key) is not None:
        raise ValueError(_PROBED[key])


def _probe_in_child(spec: str, key: tuple[str, str]) -> str | None:
    """`_probe_user_build`'s child: why it ended itself, or None."""
    import select

    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: build, say so, and leave without running the parent's code
        try:
            os.close(read)
            _PROBED[key] = None  # the child is the probe: it builds without forking again
            try:
                build_controller(spec)
            except BaseException:
                pass  # reported by the parent, which builds it again
            os.write(write, b"1")
        finally:
            os._exit(0)
    os.close(write)
    try:
        ready, _, _ = select.select([read], [], [], PROBE_TIMEOUT_S)
        said = os.read(read, 1) if ready else b"?"
    finally:
        os.close(read)
    if said == b"?":  # still building: let it be, the build here will tell
        os.kill(pid, 9)
    _, status = os.waitpid(pid, 0)
    if said:
        return None
    return (
        f"building controller {spec!r} ended its process (exit status "
        f"{os.waitstatus_to_exitcode(status)}): a controller's module and constructor "
        "must not exit"
    )


def _reraise_signal(exc: BaseException) -> None:
    """Re-raise `exc` if it is a signal's (Ctrl-C, SIGTERM): the command stops. The same
    exception raised by user code (a SystemExit(0), a KeyboardInterrupt with no signal)
    is the user code's failure, which the caller reports in one line: an exit status the
    command never decided (0 with no output) would pass a CI gate."""
    from ..signals import STOP, received

    if isinstance(exc, STOP) and received():
        raise exc


def _class_of(module: types.ModuleType, target: str) -> type:
    module_name, _, attr = target.rpartition(":")
    try:
        cls = getattr(module, attr)
    except AttributeError:
        raise ValueError(f"module {module_name!r} has no controller {attr!r}") from None
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise ValueError(f"{target!r} is not a subclass of controllers.Controller")
    return cls


def _factory(name: str, spec: str) -> Callable[..., Controller]:
    """What builds a spec's controller: a built-in, or a user's class (loaded, probed in a
    child process first: `_probe_user_build`). ValueError for an unknown name."""
    factory = BUILTIN.get(name)
    if factory is not None:
        return factory
    if ":" not in name:
        damaged = "".join(
            f"; the committed tuning {path} is damaged ({why}): restore it "
            "(git checkout) or rerun the tuning that writes it"
            for path, why in DAMAGED_TUNINGS.items()
            if name.startswith("tuned_")
        )
        raise ValueError(
            f"unknown controller {name!r}; built-in: {sorted(BUILTIN)}, "
            f"or give module:Class / file.py:Class{damaged}"
        )
    _probe_user_build(spec, name)
    return _load_class(name)


@dataclass(frozen=True)
class ControllerSpec:
    """A controller spec read once: its name and its keywords as the constructor takes them.

    `parse` reads a spec's text (module docstring) and checks it against what it names
    (the controller exists, its keywords are known and of their types); `build` makes a
    fresh controller from it as often as asked, without reading the text again. Plain
    values only, so that it crosses a process boundary with the `RunConfig` that holds
    it (a user's class is loaded again by name where it is built).
    """

    name: str
    """A built-in name (`BUILTIN`) or a user's ``module:Class`` / ``file.py:Class``."""
    kwargs: dict[str, Any] = field(default_factory=dict)
    """The keywords, typed against the constructor (`typed_kwargs`)."""
    text: str = field(default="", compare=False)
    """The spec as written: what files keep, labels derive from and messages quote
    (``str()`` is the canonical text instead)."""
    label: str = field(default="", compare=False)
    """`spec_label` of the text: the name a built controller takes when it has keywords
    or is a user's class."""
    _checked: bool = field(default=False, init=False, compare=False, repr=False)

    @classmethod
    def parse(cls, spec: str) -> ControllerSpec:
        """The spec of ``NAME`` or ``NAME(key=value, ...)``.

        Raises
        ------
        ValueError
            Unreadable text, an unknown controller, an unknown keyword or one of the
            wrong type (naming the spec and the keyword).
        """
        name, raw = _parse_call(spec)
        kwargs = _typed_kwargs(spec, raw, target_class(_factory(name, spec)))
        plain = {k: v.text if isinstance(v, _Word) else v for k, v in raw.items()}
        return cls(name, kwargs, spec, _label(name, plain))

    def __str__(self) -> str:
        return format_spec(self.name, self.kwargs)

    def build(self) -> Controller:
        """A fresh controller. ValueError for what its constructor refuses, or a
        constructor that raises anything else (named with the spec)."""
        factory = _factory(self.name, self.text)
        try:
            controller = factory(**self.kwargs)
        except TypeError as exc:
            raise ValueError(f"controller spec {self.text!r}: {exc}") from None
        except ValueError:
            raise
        except BaseException as exc:  # a user's constructor may raise anything, SystemExit(0) too
            _reraise_signal(exc)
            raise ValueError(
                f"building controller {self.text!r} raised {type(exc).__name__}: {exc}"
            ) from None
        if not isinstance(controller, Controller):
            raise ValueError(
                f"controller spec {self.text!r} did not build a controllers.Controller"
            )
        if self.kwargs or ":" in self.name:
            controller.name = self.label
        return controller

    def check(self) -> None:
        """Raise now what `build` would: built once per spec (the runs of a suite share
        theirs), so that a set of runs is checked without building each run twice."""
        if not self._checked:
            self.build()
            object.__setattr__(self, "_checked", True)


def controller_spec(spec: str | ControllerSpec) -> ControllerSpec:
    """`spec` parsed (`ControllerSpec.parse`), or as it is if it is parsed already."""
    return spec if isinstance(spec, ControllerSpec) else ControllerSpec.parse(spec)


def build_controller(spec: str | ControllerSpec) -> Controller:
    """A fresh controller from a spec (see module docstring). Bad specs raise ValueError."""
    return controller_spec(spec).build()


def format_spec(name: str, kwargs: dict[str, Any]) -> str:
    """The spec `NAME(key=value, ...)` that `parse_spec` reads back as (name, kwargs)."""
    if not kwargs:
        return name
    return f"{name}({', '.join(f'{k}={v!r}' for k, v in kwargs.items())})"


def spec_label(spec: str) -> str:
    """A file-name-safe label for a spec."""
    return _label(*parse_spec(spec))


def _label(name: str, kwargs: dict[str, Any]) -> str:
    """`spec_label` of a spec read already (its keywords as written)."""
    base = name.rpartition(":")[2]
    if kwargs:
        base += "_" + "_".join(f"{k}{v}" for k, v in kwargs.items())
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", base).strip("-")


BUILTIN.update(_tuned_presets())
