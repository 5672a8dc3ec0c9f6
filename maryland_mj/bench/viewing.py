"""Show saved Rerun recordings: in the native viewer, or in a browser on any machine.

`view` opens a recording in the native Rerun viewer, where this machine has a display.
`serve` shows a saved recording in a browser on any machine, with a display or not:
Rerun's own web viewer and gRPC server (the `rerun` program bundled with rerun-sdk, run
as a child process that dies with this one).
"""

from __future__ import annotations

import contextlib
import ctypes
import ipaddress
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from urllib.parse import quote

from .recording import check_recording

__all__ = [
    "BIND",
    "GRPC_PORT",
    "WEB_PORT",
    "WebViewer",
    "check_serve",
    "serve",
    "view",
    "viewer_url",
]

WEB_PORT = 9090
"""Default HTTP port of the web viewer (Rerun's own default)."""

GRPC_PORT = 9876
"""Default port of the gRPC server that feeds the recording to the viewer (Rerun's default)."""

BIND = "127.0.0.1"
"""Default address to serve on: this machine only (reach it from elsewhere with ssh -L)."""

SERVER_START_S = 30.0
"""How long the Rerun server may take to listen on both ports before `serve` gives up (s)."""


def _rerun_cli() -> list[str]:
    """The `rerun` program that came with the installed rerun-sdk (same version)."""
    import importlib.util

    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.submodule_search_locations:
        exe = Path(next(iter(spec.submodule_search_locations))) / "rerun"
        if exe.is_file():
            return [str(exe)]
    return [sys.executable, "-m", "rerun"]


def view(path: str | Path, *, wait: bool = True) -> None:
    """Open a recording in the native Rerun viewer, when a viewer can be started here.

    Parameters
    ----------
    path : str or Path
        The ``.rrd`` file.
    wait : bool
        Block until the viewer is closed.

    Raises
    ------
    ValueError
        Not a Rerun recording, no display here, or the viewer cannot start.
    """
    path = check_recording(path)
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise ValueError(
            f"cannot start the Rerun viewer: no display here; the recording is saved at {path} "
            f"(show it in a browser: maryland-bench view {path} --web)"
        )
    try:
        proc = subprocess.Popen([*_rerun_cli(), str(path)])
    except OSError as exc:
        raise ValueError(f"cannot start the Rerun viewer: {exc}") from exc
    if wait:
        proc.wait()


def _connect_host(bind: str) -> str:
    """Where this machine reaches a server bound to `bind`."""
    address = ipaddress.ip_address(bind)
    if address.is_unspecified:
        return "::1" if address.version == 6 else "127.0.0.1"
    return bind


def check_serve(web_port: int, grpc_port: int, bind: str = BIND) -> None:
    """Fail before any work if the viewer cannot be served on these ports and address.

    Parameters
    ----------
    web_port, grpc_port : int
        TCP ports of the web viewer (HTTP) and of the gRPC server; distinct, 1-65535.
    bind : str
        IP address to listen on (``127.0.0.1``: this machine only; ``0.0.0.0``: all).

    Raises
    ------
    ValueError
        A bad address or port, the same port twice, or a port already in use.
    """
    try:
        family = socket.AF_INET6 if ipaddress.ip_address(bind).version == 6 else socket.AF_INET
    except ValueError as exc:
        raise ValueError(f"--bind {bind!r} is not an IP address (e.g. 127.0.0.1)") from exc
    for option, port in (("--web-port", web_port), ("--grpc-port", grpc_port)):
        if not 1 <= port <= 65535:
            raise ValueError(f"{option} {port} is not a TCP port (1-65535)")
    if web_port == grpc_port:
        raise ValueError(f"--web-port and --grpc-port are both {web_port}; give two ports")
    for option, port in (("--web-port", web_port), ("--grpc-port", grpc_port)):
        with socket.socket(family, socket.SOCK_STREAM) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as servers bind
            try:
                probe.bind((bind, port))
            except OSError as exc:
                raise ValueError(
                    f"cannot serve on {bind} port {port} ({exc.strerror}); "
                    f"choose another with {option}"
                ) from exc


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host else host


def viewer_url(host: str, web_port: int, grpc_port: int) -> str:
    """The address to open in a browser: the web viewer, told where the recording is.

    Parameters
    ----------
    host : str
        Host name or IP address the browser reaches the servers at.
    web_port, grpc_port : int
        The web viewer's and the gRPC server's ports.

    Returns
    -------
    str
        ``http://HOST:WEB/?url=rerun+http://HOST:GRPC/proxy`` (the query URL-encoded).
    """
    source = f"rerun+http://{_url_host(host)}:{grpc_port}/proxy"
    return f"http://{_url_host(host)}:{web_port}/?url={quote(source, safe='')}"


def _die_with(parent: int) -> Callable[[], None]:
    """For the child, between fork and exec: get SIGTERM when `parent` dies (Linux)."""
    prctl = ctypes.CDLL(None).prctl if sys.platform.startswith("linux") else None
    pr_set_pdeathsig = 1  # <linux/prctl.h>

    def setup() -> None:
        if prctl is not None:
            prctl(pr_set_pdeathsig, int(signal.SIGTERM))
        if os.getppid() != parent:  # the parent died before the line above
            os._exit(1)

    return setup


def _last_line(log) -> str:
    log.seek(0)
    text = re.sub(r"\x1b\[[0-9;]*m", "", log.read().decode(errors="replace"))
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return lines[-1] if lines else "no output"


class WebViewer:
    """Rerun's web viewer and gRPC server serving one recording, as a child process.

    A context manager: entering starts the bundled `rerun` program (``--serve-web``) and
    waits until both ports listen; leaving stops it. The child also gets SIGTERM if this
    process dies first (Linux), and runs in its own session, so a Ctrl-C in the terminal
    reaches only this process, which then stops it.

    Parameters
    ----------
    path : str or Path
        The recording (checked with `check_recording`).
    web_port, grpc_port : int
        Ports of the web viewer and of the gRPC server (checked with `check_serve`).
    bind : str
        IP address to listen on.

    Raises
    ------
    ValueError
        Bad input (see `check_recording`, `check_serve`), on construction.
    RuntimeError
        On entering: the server exited or did not listen within `SERVER_START_S`.
    """

    def __init__(self, path, web_port: int = WEB_PORT, grpc_port: int = GRPC_PORT, bind=BIND):
        self.path = check_recording(path)
        check_serve(web_port, grpc_port, bind)
        self.web_port, self.grpc_port, self.bind = web_port, grpc_port, bind
        self.proc: subprocess.Popen | None = None
        self._log = None

    def _command(self) -> list[str]:
        return [
            *_rerun_cli(),
            "--serve-web",
            "--bind",
            self.bind,
            "--web-viewer-port",
            str(self.web_port),
            "--port",
            str(self.grpc_port),
            str(self.path),
        ]

    def _listening(self, port: int) -> bool:
        with contextlib.suppress(OSError):
            socket.create_connection((_connect_host(self.bind), port), timeout=0.2).close()
            return True
        return False

    def __enter__(self) -> WebViewer:
        self._log = tempfile.TemporaryFile()
        self.proc = subprocess.Popen(
            self._command(),
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            preexec_fn=_die_with(os.getpid()),
        )
        deadline = time.monotonic() + SERVER_START_S
        while not (self._listening(self.web_port) and self._listening(self.grpc_port)):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                reason = _last_line(self._log)
                self.__exit__(None, None, None)
                raise RuntimeError(f"the Rerun web viewer did not start: {reason}")
            time.sleep(0.1)
        return self

    def __exit__(self, *exc) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self._log is not None:
            self._log.close()
            self._log = None

    def url(self) -> str:
        """The address to open in a browser on this machine (or through ssh -L)."""
        address = ipaddress.ip_address(self.bind)
        host = socket.gethostname() if address.is_unspecified else self.bind
        return viewer_url(host, self.web_port, self.grpc_port)

    def announcement(self) -> str:
        """One line: what to open, how to reach it from another machine, how to stop."""
        line = f"Rerun web viewer of {self.path}: open {self.url()}"
        if ipaddress.ip_address(self.bind).is_loopback:
            w, g = self.web_port, self.grpc_port
            line += (
                f" (from another machine: ssh -N -L {w}:{self.bind}:{w} -L {g}:{self.bind}:{g} "
                f"{socket.gethostname()}, then open the same address there)"
            )
        return line + "; Ctrl-C stops it"


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def serve(
    path: str | Path,
    *,
    web_port: int = WEB_PORT,
    grpc_port: int = GRPC_PORT,
    bind: str = BIND,
    announce: Callable[[str], None] = print,
) -> None:
    """Serve a recording to a browser until Ctrl-C (or SIGTERM), then stop cleanly.

    Parameters
    ----------
    path : str or Path
        The recording.
    web_port, grpc_port : int
        Ports of the web viewer and of the gRPC server.
    bind : str
        IP address to listen on (default: this machine only).
    announce : callable
        Receives the one line saying what to open (default: print it).

    Raises
    ------
    ValueError
        Bad input, before anything starts (see `WebViewer`).
    RuntimeError
        The server did not start or stopped by itself.
    """
    viewer = WebViewer(path, web_port, grpc_port, bind)
    signals = (signal.SIGINT, signal.SIGTERM)
    in_main = threading.current_thread() is threading.main_thread()
    restore = {s: signal.getsignal(s) for s in signals} if in_main else {}
    try:
        for s in restore:  # both end the serving the same way, with exit code 0
            signal.signal(s, _interrupt)
        with viewer:
            announce(viewer.announcement())
            code = viewer.proc.wait()
            raise RuntimeError(f"the Rerun web viewer stopped by itself (exit code {code})")
    except KeyboardInterrupt:
        pass
    finally:
        for s, handler in restore.items():
            signal.signal(s, handler)
