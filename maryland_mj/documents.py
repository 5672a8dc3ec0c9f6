"""Reading the project's input documents (parameter, sweep, baseline and gains files).

Every reader shares one behaviour: a file that is missing, unreadable, a folder, or not
valid JSON/TOML is a `ValueError` whose one-line message names the file and the problem
(the command line turns it into exit 2).
"""

from __future__ import annotations

import importlib.util
import json
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["read_document", "shipped_file"]


def shipped_file(package: str, checkout_folder: str, name: str) -> Path:
    """A data file shipped in a data-only package, from a wheel or from a checkout.

    Data folders of the repository are installed as namespace packages (``models/`` as
    ``maryland_mj.models``, ``benchmarks/tuned/`` as ``maryland_mj.tuned``): their search
    locations are real folders, in a wheel and in an editable install. An uninstalled
    checkout is found relative to this file.

    Raises
    ------
    FileNotFoundError
        No such file in any of the places searched.
    """
    try:
        spec = importlib.util.find_spec(package)
    except ModuleNotFoundError:
        spec = None
    folders = [Path(p) for p in (spec.submodule_search_locations or [])] if spec else []
    folders.append(Path(__file__).resolve().parents[1] / checkout_folder)
    for folder in folders:
        if (folder / name).is_file():
            return folder / name
    raise FileNotFoundError(f"data file {name!r} not found in {[str(f) for f in folders]}")


def read_document(path: str | Path, what: str, *, fmt: str | None = None) -> dict[str, Any]:
    """The top-level table of a JSON or TOML file.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file is, for messages ("parameter file", "baseline file", ...).
    fmt : {"json", "toml"}, optional
        The format; default from the suffix (``.json`` is JSON, anything else TOML).

    Returns
    -------
    dict

    Raises
    ------
    ValueError
        Missing, unreadable, not valid JSON/TOML, or not a table at top level.
    """
    path = Path(path)
    fmt = fmt or ("json" if path.suffix.lower() == ".json" else "toml")
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ValueError(f"{what} {path} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise ValueError(f"cannot read {what} {path}: {why}") from None
    try:
        doc = json.loads(text) if fmt == "json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{what} {path} is not valid {fmt.upper()}: {exc}") from None
    if not isinstance(doc, Mapping):
        raise ValueError(f"{what} {path}: expected a table at top level")
    return dict(doc)
