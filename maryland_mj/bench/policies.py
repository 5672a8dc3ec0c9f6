"""Learned residual policies as files: a ``.npz`` of weight arrays and a JSON header.

A policy file holds everything `controllers.ResidualPolicy` needs and nothing a training
library has to read: the network's layers (``weight_0, bias_0, ...``, NumPy arrays), and
under ``header`` a JSON text with the base controller's spec, the residual's bound and
decision period, and how the policy was trained (algorithm, seed, budget, the validation
history that chose it). `score` runs it with NumPy alone.

The committed policies live in ``maryland_mj/policies/`` (installed as
``maryland_mj.policies``); a controller spec names one by its stem,
``residual(policy=ppo_residual_seed0)``, or any file by its path.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from maryland_mj.controllers.residual import Network

from ..documents import shipped_file
from .outputs import atomic_save, json_safe

__all__ = ["POLICY_FORMAT", "policy_entry", "policy_path", "read_policy", "write_policy"]

POLICY_FORMAT = 1
"""The header's ``format``: what this reader understands."""

MAX_POLICY_BYTES = 16 * 2**20
"""Larger files are refused unread (a committed policy is ~60 kB)."""

_HEADER_KEYS = ("format", "base", "scale", "every")


def policy_path(policy: str) -> Path:
    """The file a ``policy=`` argument names: a committed policy's stem (shipped in
    ``maryland_mj/policies/``) or a path to a ``.npz``.

    Raises
    ------
    ValueError
        Neither a committed policy nor an existing file.
    """
    if not policy.endswith(".npz") and "/" not in policy:
        try:
            return shipped_file("policies", f"{policy}.npz")
        except FileNotFoundError:
            raise ValueError(f"no committed policy named {policy!r} (nor a .npz file)") from None
    path = Path(policy)
    if not path.is_file():
        raise ValueError(f"policy file {policy} not found")
    return path


def read_policy(path: str | Path) -> tuple[dict[str, Any], Network]:
    """(header, network) of a policy file.

    Parameters
    ----------
    path : str or Path
        A ``.npz`` written by `write_policy`.

    Returns
    -------
    header : dict
        The JSON header: ``format``, ``base`` (the base controller's spec), ``scale``
        (of V_max), ``every`` (control periods per decision) and what the training wrote
        (``algorithm``, ``settings``, ``training``, ``versions``).
    network : Network
        The residual policy.

    Raises
    ------
    ValueError
        Not a regular file, too large, not a policy file of this format, or a network
        `Network` refuses (one line naming the file).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"policy file {path} is not a regular file")
    if path.stat().st_size > MAX_POLICY_BYTES:
        raise ValueError(f"policy file {path} is larger than {MAX_POLICY_BYTES >> 20} MiB")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: np.array(data[k]) for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ValueError(f"policy file {path} is not a .npz file: {exc}") from None
    try:
        header = json.loads(str(arrays.pop("header")))
        if not isinstance(header, dict) or any(k not in header for k in _HEADER_KEYS):
            raise ValueError(f"the header lacks {[k for k in _HEADER_KEYS if k not in header]}")
        if header["format"] != POLICY_FORMAT:
            raise ValueError(f"format {header['format']!r}, this reader reads {POLICY_FORMAT}")
        layers = sum(1 for k in arrays if k.startswith("weight_"))
        if set(arrays) != {f"{kind}_{i}" for i in range(layers) for kind in ("weight", "bias")}:
            raise ValueError(f"arrays {sorted(arrays)} are not weight_i, bias_i pairs")
        network = Network(
            [arrays[f"weight_{i}"] for i in range(layers)],
            [arrays[f"bias_{i}"] for i in range(layers)],
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"policy file {path}: {exc}") from None
    return header, network


def write_policy(path: str | Path, network: Network, header: dict[str, Any]) -> Path:
    """Write `network` and `header` (`_HEADER_KEYS` required; a non-finite number as its
    name, `outputs.json_safe`) to `path`, atomically."""
    missing = [k for k in _HEADER_KEYS if k not in header]
    if missing:
        raise ValueError(f"a policy header needs {missing}")

    arrays = {f"weight_{i}": w for i, w in enumerate(network.weights)}
    arrays |= {f"bias_{i}": b for i, b in enumerate(network.biases)}
    text = np.array(json.dumps(json_safe(header), sort_keys=True))  # JSON has no inf/NaN
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_save(path, lambda tmp: np.savez(tmp, header=text, **arrays))
    return path


def _base_label(spec: str) -> str:
    """A committed benchmark tuning's label for the base controller spec, else the spec."""
    from ..documents import read_document

    folder = shipped_file("tuned", "benchmark_seed0.json").parent
    for path in sorted(folder.glob("benchmark_*.json")):
        doc = read_document(path, "committed tuning", fmt="json")
        protocol = doc.get("protocol", {})
        for label, entry in doc.get("controllers", {}).items():
            if entry.get("controller") == spec:
                return (
                    f"{label} tuned by {protocol.get('cost')} on {protocol.get('split')} "
                    f"(seed {protocol.get('seed')})"
                )
    return spec


def policy_entry(text: str) -> tuple[str, dict[str, Any]]:
    """The controller spec and the leaderboard entry of a policy file, as `score` takes it.

    The spec names a committed policy by its stem (it is found again from any folder and
    any install) and any other file by its absolute path; the entry says what was
    trained, on what, and what it cost (the file's training record).

    Parameters
    ----------
    text : str
        The policy file's path, as given on the command line.

    Returns
    -------
    spec : str
        ``residual(policy=STEM)`` for a committed policy, else with the absolute path.
    entry : dict
        The leaderboard's entry: ``label``, ``track``, ``controller``, ``objective``,
        ``split``, ``budget``, ``seed``, ``tuning_cost`` (decisions, simulated and wall
        seconds, validation evaluations), ``cpu_time_s``, the file's name and ``sha256``.

    Raises
    ------
    ValueError
        As `read_policy`.
    """
    import hashlib

    path = Path(text).resolve()
    header, _ = read_policy(path)
    try:
        committed = shipped_file("policies", path.name)
    except FileNotFoundError:
        committed = None
    same = committed is not None and committed.read_bytes() == path.read_bytes()
    spec = f"residual(policy={path.stem if same else str(path)!r})"
    training = header.get("training", {})
    settings = header.get("settings", {})
    seed = settings.get("seed")
    budget_min = (settings.get("cpu_budget_s") or 0) / 60
    algorithm = header.get("algorithm", "?")
    entry = {
        "label": f"residual {algorithm} on {_base_label(header['base'])}, trained on "
        f"{training.get('split')} ({budget_min:g} min CPU, seed {seed})",
        "track": "benchmark",
        "controller": f"residual_{algorithm.lower()}",
        "objective": "score",
        "split": training.get("split"),
        "budget": f"{budget_min:g} min CPU",
        "starts": None,
        "seed": seed,
        "tuning_cost": {
            "decisions": training.get("decisions"),
            "simulated_s": training.get("simulated_s"),
            "validation_evaluations": training.get("validation_evaluations"),
            "wall_s": training.get("wall_s"),
        },
        "cpu_time_s": training.get("cpu_s"),
        "file": path.name,
        "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
    }
    return spec, entry
