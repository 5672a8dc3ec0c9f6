"""Reading the project's input documents (parameter, sweep, baseline and gains files).

Every reader shares one behaviour: a file that is missing, unreadable, not a regular
file (a folder, a FIFO, a device such as /dev/zero), larger than `MAX_BYTES`, not valid
JSON/TOML, or nested deeper than `MAX_DEPTH` is a `ValueError` whose one-line message
names the file and the problem (the command line turns it into exit 2), before anything
else reads it.
"""

from __future__ import annotations

import json
import stat
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = [
    "MAX_BYTES",
    "MAX_DEPTH",
    "parse_document",
    "read_document",
    "read_value",
    "shipped_file",
]

MAX_BYTES = 256 * 2**20
"""The largest input document read (bytes): a score or tuning file is a few MB."""

MAX_DEPTH = 64
"""The deepest nesting of tables and lists an input document may have (the project's own
go 8 deep); deeper ones would exhaust the recursion of the parsers and of their readers."""


def shipped_file(folder: str, name: str) -> Path:
    """A data file shipped in one of the package's data folders (``models``, ``tuned``,
    ``policies``), in a checkout, an editable install or a wheel alike: the data lives in
    the package tree.

    Raises
    ------
    FileNotFoundError
        No such file there.
    """
    path = Path(__file__).resolve().parent / folder / name
    if not path.is_file():
        raise FileNotFoundError(f"data file {name!r} not found in {path.parent}")
    return path


def _depth_exceeds(value: Any, limit: int) -> bool:
    """Whether tables and lists nest deeper than `limit` (iteratively: no recursion)."""
    stack = [(value, 1)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, Mapping | list):
            if depth > limit:
                return True
            children = item.values() if isinstance(item, Mapping) else item
            stack.extend((child, depth + 1) for child in children)
    return False


def parse_document(text: str, what: str, fmt: str) -> Any:
    """JSON or TOML text as Python values, refused whole if invalid or nested too deep.

    Raises
    ------
    ValueError
        Not valid `fmt`, or nested deeper than `MAX_DEPTH` (one line naming `what`).
    """
    try:
        value = json.loads(text) if fmt == "json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{what} is not valid {fmt.upper()}: {exc}") from None
    except RecursionError:
        raise ValueError(f"{what} is nested deeper than {MAX_DEPTH} levels") from None
    if _depth_exceeds(value, MAX_DEPTH):
        raise ValueError(f"{what} is nested deeper than {MAX_DEPTH} levels")
    return value


def read_value(path: str | Path, what: str, *, fmt: str | None = None) -> Any:
    """The content of a JSON or TOML file (any JSON value), checked as the module says.

    Raises
    ------
    ValueError
        Missing, unreadable, not a regular file, larger than `MAX_BYTES`, not valid
        JSON/TOML, or nested deeper than `MAX_DEPTH`.
    """
    path = Path(path)
    fmt = fmt or ("json" if path.suffix.lower() == ".json" else "toml")
    try:
        info = path.stat()
    except FileNotFoundError:
        raise ValueError(f"{what} {path} not found") from None
    except OSError as exc:
        raise ValueError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(info.st_mode):
        kind = "a folder" if stat.S_ISDIR(info.st_mode) else "not a regular file"
        raise ValueError(f"cannot read {what} {path}: it is {kind}")
    if info.st_size > MAX_BYTES:
        raise ValueError(
            f"{what} {path} is {info.st_size / 2**20:.0f} MiB, more than the "
            f"{MAX_BYTES // 2**20} MiB a document may have"
        )
    try:
        with path.open("rb") as f:
            raw = f.read(MAX_BYTES + 1)  # a file that grows while read stops here too
        text = raw.decode()
    except (OSError, UnicodeDecodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise ValueError(f"cannot read {what} {path}: {why}") from None
    if len(raw) > MAX_BYTES:
        raise ValueError(f"{what} {path} is larger than {MAX_BYTES // 2**20} MiB")
    return parse_document(text, f"{what} {path}", fmt)


def read_document(path: str | Path, what: str, *, fmt: str | None = None) -> dict[str, Any]:
    """The top-level table of a JSON or TOML file (`read_value`'s checks).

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
        Missing, unreadable, not a regular file, too large, not valid JSON/TOML, nested
        too deep, or not a table at top level.
    """
    path = Path(path)
    doc = read_value(path, what, fmt=fmt)
    if not isinstance(doc, Mapping):
        raise ValueError(f"{what} {path}: expected a table at top level")
    return dict(doc)
