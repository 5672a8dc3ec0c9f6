"""`maryland-bench`: the project's command line (also `python -m maryland_mj`).

One module per group of subcommands (`runs`: paper, compare, tuned, check;
`experiments`: tune, study, sweep; `score`: score; `tools`: model, view), each registering its own
parsers. Exit codes: 0 success; 1 a run failed or the regression check found drift;
2 bad input (one line names what was wrong; nothing is written); 130 / 143 interrupted by
SIGINT / SIGTERM (`maryland_mj.signals`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from .. import __version__, signals
from . import experiments, runs, score, tools
from .common import Failed
from .options import FORMATTER

__all__ = ["build_parser", "main"]

PROG = "maryland-bench"


class _Parser(argparse.ArgumentParser):
    """argparse with bad usage reported as one line (exit 2), like every other bad input."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The `maryland-bench` parser with every subcommand."""
    parser = _Parser(
        prog=PROG,
        description="Trajectory-tracking benchmark of the Maryland parallel manipulator on MuJoCo.",
        formatter_class=FORMATTER,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for group in (runs, experiments, score, tools):
        group.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code.

    SIGINT / SIGTERM give 130 / 143 wherever they land: while the command runs
    (`signals.handled`), in the instant the handler is put in place or taken away (the
    interpreter's own KeyboardInterrupt), or where the interruption surfaced as an
    exception of another kind (a library's state it left half-changed).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # bad usage (2), or --help / --version (0)
        return int(exc.code or 0)
    try:
        with signals.handled():
            stop = None
            try:
                code = _dispatch(args)
            except BaseException as exc:
                if not isinstance(exc, signals.STOP) and signals.received() is None:
                    raise  # a bug, no signal's doing: its traceback
                code, stop = 1, exc  # the exit status is the signal's (below)
            with signals.deferred():
                return _exit(code, stop)
    except signals.STOP as exc:  # outside the handler's reach, by the interpreter's own
        return _exit(1, exc)


def _exit(code: int, stop: BaseException | None) -> int:
    """The exit status of a command that returned `code` or was stopped by `stop`,
    the signal's one line printed."""
    code, message = signals.exit_code(code, stop)
    if message is not None:
        print(f"{PROG}: {message}", file=sys.stderr)
    return code


def _dispatch(args: argparse.Namespace) -> int:
    """The command's exit code; bad input (2) and failures (1) reported in one line.

    SIGINT / SIGTERM pass through (`signals`): `main` turns them into 130 / 143.
    """
    try:
        code = int(args.func(args))
        signals.raise_pending()  # a signal whose exception was swallowed on the way
        return code
    except Failed as exc:
        print(f"{PROG}: failed: {_one_line(exc)}", file=sys.stderr)
        return 1
    except (ValueError, FileNotFoundError) as exc:
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:  # writing results failed (disk full, ...): a failure, not bad input
        print(f"{PROG}: failed: {_one_line(exc)}", file=sys.stderr)
        return 1


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


if __name__ == "__main__":
    sys.exit(main())
