"""What produced a result: the engine, package versions and a fingerprint of the code.

A stored result (a sweep case) is only reused while the code that would compute it is the
same: `code_fingerprint` hashes every source file of `maryland_mj` (its controllers included), the
MJCF models, the task suites and the committed tunings (the `tuned_*` presets read them), and
`case_fingerprint` adds the user's controller code when a spec names one: its module and
the user modules that module imports.

A committed number (the baseline, a tuning) is reproduced bit for bit only by the engine
that made it: the same MuJoCo and NumPy releases on the same architecture with the same
NumPy SIMD kernels and BLAS kernels (`ENGINE_KEYS`; NumPy's AVX-512 and AVX2 kernels of
sin, arcsin, exp differ in the last bit, and so do OpenBLAS's SkylakeX and Haswell dot
products). `reproduction_rtol` says how closely a re-computation must agree:
exactly under that engine, else within the cross-engine tolerance measured in
docs/metrics.md ("Reproducing committed numbers").
"""

from __future__ import annotations

import functools
import hashlib
import platform
from collections.abc import Mapping
from pathlib import Path

import mujoco
import numpy as np

from .. import __version__

__all__ = [
    "CROSS_ENGINE_RTOL",
    "ENGINE_KEYS",
    "case_fingerprint",
    "code_fingerprint",
    "engine_differences",
    "engine_note",
    "reproduction_rtol",
    "versions",
]

_ROOT = Path(__file__).resolve().parents[2]


ENGINE_KEYS = ("mujoco", "numpy", "machine", "numpy_simd", "blas")
"""The entries of `versions` that decide the bits of a number: the same values, the same
bits (MuJoCo's promise within one release on one architecture, NumPy's kernels, and the
BLAS kernels OpenBLAS chose for the CPU: an AMD EPYC with AVX-512 gets OpenBLAS's
Haswell kernels where an Intel AVX-512 CPU gets SkylakeX ones, under the same
`numpy_simd`, and a 15 s FOPID run then differs by 2e-11 relative)."""

CROSS_ENGINE_RTOL = {"continuous": 1e-8, "quantised": 5e-3}
"""Relative agreement of a number re-computed by another engine (docs/metrics.md).

Measured on every committed number, MuJoCo 4.0.1 → 4.1.0 and an AVX-512 → AVX2 CPU:
runs with ideal sensors agree to 6e-11 (1e-8 leaves a margin of 150 and still sees a
change of the physics, which moves them by 1e-4 or more); runs through an encoder or a
PWM amplifier to 1.1e-3, because a last-bit difference moves a sample across a
quantisation level and the loop's own dynamics amplify it (5e-3 leaves a margin of 4)."""


def _numpy_simd() -> str:
    """The SIMD targets NumPy's float64 kernels run on here (e.g. "X86_V3")."""
    from numpy.lib import introspect

    info = introspect.opt_func_info(signature="float64")
    targets = {t["current"] for sigs in info.values() for t in sigs.values()}
    return " ".join(sorted(t for t in targets if not t.startswith("baseline"))) or "baseline"


def _blas() -> str:
    """The BLAS libraries NumPy and SciPy run on, each as "library version kernels"
    (OpenBLAS's kernels are chosen per CPU when it loads; OPENBLAS_CORETYPE overrides
    the choice). SciPy's own BLAS is loaded first, so that the answer does not depend on
    what the process imported before."""
    import scipy.linalg  # noqa: F401  (loads SciPy's BLAS beside NumPy's)
    from threadpoolctl import threadpool_info

    found = {
        f"{lib['internal_api']} {lib.get('version')} {lib.get('architecture')}"
        for lib in threadpool_info()
        if lib["user_api"] == "blas"
    }
    return "; ".join(sorted(found)) or "none found"


@functools.cache
def _versions() -> tuple[tuple[str, str], ...]:
    return (
        ("maryland_mj", __version__),
        ("mujoco", mujoco.__version__),
        ("numpy", np.__version__),
        ("python", platform.python_version()),
        ("machine", platform.machine()),
        ("numpy_simd", _numpy_simd()),
        ("blas", _blas()),
    )


def versions() -> dict[str, str]:
    """Versions of maryland-mj, MuJoCo, NumPy and Python, the architecture, NumPy's SIMD
    kernels and the BLAS kernels (for reproducibility records; `ENGINE_KEYS` decide the
    bits)."""
    return dict(_versions())


def engine_differences(recorded: Mapping[str, str] | None) -> list[str]:
    """How this engine differs from the one that made a record (empty: the same one).

    Parameters
    ----------
    recorded : mapping or None
        A record's ``versions`` table (`versions` of the machine that made it).

    Returns
    -------
    list of str
        One entry per `ENGINE_KEYS` entry that differs ("mujoco 4.0.1 → 4.1.0") or that
        the record does not hold ("numpy_simd not recorded").
    """
    recorded = recorded if isinstance(recorded, Mapping) else {}
    here = versions()
    out = []
    for key in ENGINE_KEYS:
        if key not in recorded:
            out.append(f"{key} not recorded")
        elif str(recorded[key]) != here[key]:
            out.append(f"{key} {recorded[key]} → {here[key]}")
    return out


def reproduction_rtol(recorded: Mapping[str, str] | None, *, quantised: bool) -> float:
    """The relative agreement a re-computation of a recorded number must reach.

    0 (bit for bit) under the engine that made it; else `CROSS_ENGINE_RTOL`.

    Parameters
    ----------
    recorded : mapping or None
        The record's ``versions`` table.
    quantised : bool
        The number comes from a run through an encoder or a PWM amplifier.

    Returns
    -------
    float
        The relative tolerance.
    """
    if not engine_differences(recorded):
        return 0.0
    return CROSS_ENGINE_RTOL["quantised" if quantised else "continuous"]


def engine_note(recorded: Mapping[str, str] | None, what: str) -> str | None:
    """One line for a command comparing with `what` under another engine; None if same."""
    differences = engine_differences(recorded)
    if not differences:
        return None
    return (
        f"note: this engine is not the one that made {what} ({'; '.join(differences)}): "
        f"its numbers are reproduced to the cross-engine tolerance, relative "
        f"{CROSS_ENGINE_RTOL['continuous']:g} ({CROSS_ENGINE_RTOL['quantised']:g} through an "
        "encoder or PWM; docs/metrics.md), not bit for bit"
    )


def _package_files() -> list[Path]:
    """The package's code and the data it runs on: every ``.py`` under it (the control
    laws included), the models, the suites and the committed tunings."""
    root = Path(__file__).resolve().parents[1]
    files = list(root.rglob("*.py"))
    for folder, pattern in (("models", "*.xml"), ("suites", "*.toml"), ("tuned", "*.json")):
        files += (root / folder).glob(pattern)
    return sorted(set(files))


DESIGN_LIBRARIES = ("scipy", "control", "numba", "llvmlite")
"""Libraries whose releases can move a number without changing this package's files: the
FOPID's and LQR's designs (SciPy, python-control) and the compiled motor (numba, llvmlite)."""


def _library_versions() -> list[tuple[str, str]]:
    from importlib import metadata

    out = []
    for name in DESIGN_LIBRARIES:
        try:
            out.append((name, metadata.version(name)))
        except metadata.PackageNotFoundError:
            out.append((name, "absent"))
    return out


@functools.cache
def code_fingerprint() -> str:
    """A hash of the package's code, models and committed tunings, with the versions of
    the engine and of `DESIGN_LIBRARIES` (a resumed sweep or a score check says when one
    of them changed)."""
    digest = hashlib.sha256(repr(sorted(versions().items())).encode())
    digest.update(repr(_library_versions()).encode())
    for path in _package_files():
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def case_fingerprint(controller_spec: str) -> str:
    """`code_fingerprint`, plus the content of the user's code a controller spec names.

    For `file.py:Class` and `package.module:Class` alike: the module's source file and
    those of the user modules it imports (helpers, constants; not the standard library,
    installed packages or this project, which `code_fingerprint` covers), as
    `registry.controller_sources` finds them; for a built-in, the data files its
    keywords name (a residual policy's ``.npz``).
    """
    from .registry import BUILTIN, controller_sources, parse_spec

    # A built-in's data file (a committed policy) is known by its name: the same file
    # installed elsewhere is the same controller.
    builtin = parse_spec(controller_spec)[0] in BUILTIN
    digest = hashlib.sha256(code_fingerprint().encode())
    for path in controller_sources(controller_spec):
        digest.update((path.name if builtin else str(path)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]
