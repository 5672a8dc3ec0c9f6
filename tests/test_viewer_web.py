"""`view --web` / `--serve`: Rerun's web viewer, its bad input, its lifetime, and a real browser.

Every server binds 127.0.0.1 on ports picked free here; the browser may reach nothing but
127.0.0.1 (other requests — fonts, Rerun's version check and analytics — are aborted), and
the `rerun` server runs with analytics disabled in a private config folder.
"""

import glob
import io
import os
import queue
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from urllib.parse import unquote, urlparse

import numpy as np
import psutil
import pytest

from maryland_mj import cli, load_model
from maryland_mj.bench.recording import RUN_COLOURS
from maryland_mj.bench.viewing import _rerun_cli, check_serve, viewer_url

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
ENABLE_BROWSER = (
    "install Chromium (Debian: apt-get install -y chromium) and Playwright "
    '(pip install -e ".[test]"); .ci/run does both'
)
VIEWPORT = {"width": 1280, "height": 800}
EMPTY_3D_STD = 1.4
"""Pixel standard deviation (0-255) of the 3D view's region with nothing in it but the grid,
measured once with this layout; the mechanism gives 15-25."""
LINE_TIMEOUT_S = 60.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def our_children() -> set[int]:
    return {p.pid for p in psutil.Process().children(recursive=True)}


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """2 s of the paper trajectory: a tracking and a sagging controller, in both plants."""
    folder = tmp_path_factory.mktemp("web")
    rrd = folder / "short.rrd"
    argv = ["compare", "--controllers", "stiff_pid,fopid", "--plant", "mujoco,decoupled"]
    argv += ["--duration", "2", "--out", str(folder / "out"), "--rerun", str(rrd)]
    assert cli.main([*argv, "--no-figures", "--quiet"]) == 0
    return rrd


@pytest.fixture(scope="module")
def rerun_env(tmp_path_factory):
    """The environment for the servers: Rerun's analytics off, in a config folder of its own."""
    home = tmp_path_factory.mktemp("rerun_home")
    env = {**os.environ, "XDG_CONFIG_HOME": str(home / "config"), "XDG_DATA_HOME": str(home)}
    subprocess.run(
        [*_rerun_cli(), "analytics", "disable"], env=env, check=True, capture_output=True
    )
    return env


def _first_line(proc: subprocess.Popen) -> str:
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: lines.put(proc.stdout.readline()), daemon=True).start()
    try:
        return lines.get(timeout=LINE_TIMEOUT_S)
    except queue.Empty:
        return ""


class Served:
    """A `maryland-bench` command that serves the viewer, started as a user would."""

    def __init__(self, argv: list[str], env: dict):
        self.web, self.grpc = free_port(), free_port()
        ports = ["--web-port", str(self.web), "--grpc-port", str(self.grpc), "--bind", "127.0.0.1"]
        self.errors = tempfile.TemporaryFile()  # a file, not a pipe nobody reads
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "maryland_mj", *argv, *ports],
            stdout=subprocess.PIPE,
            stderr=self.errors,
            text=True,
            env=env,
        )
        self.line, self.server = "", []
        while not self.line.startswith("Rerun web viewer"):
            self.line = _first_line(self.proc)
            if not self.line:
                self.stop()
                self.errors.seek(0)
                pytest.fail(f"no viewer line; stderr: {self.errors.read()[-2000:]!r}")
        self.server = psutil.Process(self.proc.pid).children(recursive=True)
        self.url = re.search(r"open (\S+)", self.line).group(1)

    def stop(self, sig=signal.SIGINT) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return -1

    def close(self) -> None:
        self.stop()
        for child in self.server:
            if child.is_running():
                child.kill()
        self.proc.stdout.close()
        self.errors.close()


@pytest.fixture
def served(recording, rerun_env):
    started = []

    def start(argv):
        started.append(Served(argv, rerun_env))
        return started[-1]

    yield start
    for s in started:
        s.close()


def _gone(process: psutil.Process, timeout: float = 15.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not process.is_running() or process.status() == psutil.STATUS_ZOMBIE:
            return True
        time.sleep(0.1)
    return False


# --- bad input: exit 2, one line, nothing started ------------------------------------


@pytest.fixture
def busy_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield s.getsockname()[1]


BAD_VIEW = {
    "missing file": (lambda d, rrd, busy: [str(d / "none.rrd")], "not found"),
    "not a recording": (lambda d, rrd, busy: [str(d / "text.rrd")], "not a readable Rerun"),
    "a folder": (lambda d, rrd, busy: [str(d)], "is not a file"),
    "web port in use": (
        lambda d, rrd, busy: [str(rrd), "--web-port", str(busy)],
        r"port \d+ .*--web-port",
    ),
    "gRPC port in use": (
        lambda d, rrd, busy: [str(rrd), "--grpc-port", str(busy)],
        r"port \d+ .*--grpc-port",
    ),
    "same port twice": (
        lambda d, rrd, busy: [str(rrd), "--web-port", "9100", "--grpc-port", "9100"],
        "both 9100",
    ),
    "port out of range": (lambda d, rrd, busy: [str(rrd), "--web-port", "70000"], "1-65535"),
    "bad address": (lambda d, rrd, busy: [str(rrd), "--bind", "here"], "not an IP address"),
}


@pytest.mark.parametrize("case", list(BAD_VIEW))
def test_view_web_bad_input_exits_2_with_one_line(case, recording, tmp_path, busy_port, capsys):
    (tmp_path / "text.rrd").write_text("these are not the bytes of a Rerun recording\n")
    argv, expected = BAD_VIEW[case]
    before = our_children()
    assert cli.main(["view", "--web", *argv(tmp_path, recording, busy_port)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert len(err.strip().splitlines()) == 1 and re.search(expected, err), err
    assert our_children() <= before  # nothing started


def test_serve_bad_input_fails_before_any_run(tmp_path, busy_port, capsys):
    out = tmp_path / "out"
    base = ["compare", "--controllers", "pid", "--duration", "0.2", "--out", str(out)]
    assert cli.main([*base, "--serve"]) == 2
    assert "--serve needs --rerun" in capsys.readouterr().err
    rrd = tmp_path / "x.rrd"
    assert cli.main([*base, "--rerun", str(rrd), "--serve", "--grpc-port", str(busy_port)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and f"port {busy_port}" in err
    assert not out.exists() and not rrd.exists()


def test_viewer_url_and_the_line_printed():
    url = viewer_url("127.0.0.1", 9090, 9876)
    assert url == "http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy"
    assert unquote(urlparse(url).query) == "url=rerun+http://127.0.0.1:9876/proxy"
    assert viewer_url("::1", 1, 2).startswith("http://[::1]:1/?url=rerun%2Bhttp%3A%2F%2F%5B%3A%3A1")


# --- the server's lifetime ------------------------------------------------------------


def test_view_web_serves_until_ctrl_c_then_exits_0_and_frees_its_ports(served, recording):
    s = served(["view", str(recording), "--web"])
    assert s.url == viewer_url("127.0.0.1", s.web, s.grpc)
    assert f"ssh -N -L {s.web}:127.0.0.1:{s.web} -L {s.grpc}:127.0.0.1:{s.grpc}" in s.line
    with urllib.request.urlopen(f"http://127.0.0.1:{s.web}/", timeout=10) as page:
        assert page.status == 200 and b"rerun" in page.read().lower()
    socket.create_connection(("127.0.0.1", s.grpc), timeout=5).close()
    assert len(s.server) == 1 and "--serve-web" in s.server[0].cmdline()
    assert s.stop(signal.SIGINT) == 0
    assert _gone(s.server[0])
    check_serve(s.web, s.grpc, "127.0.0.1")  # both ports free again


def test_the_server_dies_with_its_parent(served, recording):
    if not sys.platform.startswith("linux"):
        pytest.skip("the parent-death signal is Linux's")
    s = served(["view", str(recording), "--web"])
    s.proc.kill()  # no chance to clean up: the kernel tells the child
    s.proc.wait()
    assert _gone(s.server[0])


def test_compare_serve_writes_everything_then_serves_until_sigterm(served, tmp_path):
    rrd, out = tmp_path / "cmp.rrd", tmp_path / "out"
    argv = ["compare", "--controllers", "stiff_pid", "--trajectory", "hold", "--duration", "0.2"]
    s = served([*argv, "--out", str(out), "--rerun", str(rrd), "--no-figures", "--serve"])
    assert rrd.is_file() and (out / "metrics.json").is_file()  # written before serving
    with urllib.request.urlopen(f"http://127.0.0.1:{s.web}/", timeout=10) as page:
        assert page.status == 200
    assert s.stop(signal.SIGTERM) == 0
    assert _gone(s.server[0])


# --- a real browser -------------------------------------------------------------------


def _browser() -> str:
    found = next((shutil.which(b) for b in BROWSERS if shutil.which(b)), None)
    if found is None:
        pytest.skip(f"no Chromium found to run the viewer in; {ENABLE_BROWSER}")
    return found


def _gl_flags() -> list[str]:
    """Mesa's llvmpipe where it is installed: about twice as fast as Chromium's SwiftShader."""
    if glob.glob("/usr/lib/*/libEGL_mesa.so*") or glob.glob("/usr/lib/libEGL_mesa.so*"):
        return ["--ignore-gpu-blocklist", "--use-gl=angle", "--use-angle=gl-egl"]
    return ["--disable-gpu"]


def _region(png: bytes, left: float, right: float) -> np.ndarray:
    """A box inside one of the 3D views (fractions of the page width), in 0-255 grey levels."""
    import matplotlib.image

    rgb = matplotlib.image.imread(io.BytesIO(png), format="png")[..., :3] * 255
    h, w = rgb.shape[:2]
    return rgb[int(0.10 * h) : int(0.35 * h), int(left * w) : int(right * w)]


def _link_pixels(region: np.ndarray) -> int:
    """How many pixels have the hue of the model's input links (orange): the mechanism drawn.

    The welcome screen, an empty view or the plots have none (grey, black, blue)."""
    from matplotlib.colors import rgb_to_hsv

    model = load_model()
    link_hue = rgb_to_hsv(model.mat_rgba[model.material("link").id][:3])[0]
    hsv = rgb_to_hsv(region.reshape(-1, 3) / 255)
    return int(np.sum((hsv[:, 1] > 0.35) & (np.abs(hsv[:, 0] - link_hue) < 0.04)))


VIEWS_3D = ((0.05, 0.45), (0.55, 0.95))
"""Boxes inside the two 3D views (fractions of the page width)."""

RUNS = 4
"""Runs in the recording: each must reach the key (the loop-closure plot, lower right)."""


def _runs_in_key(png: bytes) -> int:
    """How many runs' base colours the key shows (its legend dots and lines)."""
    import matplotlib.image

    rgb = matplotlib.image.imread(io.BytesIO(png), format="png")[..., :3] * 255
    h, w = rgb.shape[:2]
    key = rgb[int(0.47 * h) : int(0.97 * h), int(0.76 * w) :].reshape(-1, 3)
    return sum(
        int(np.sum(np.abs(key - colour).max(axis=1) < 12) > 20) for colour in RUN_COLOURS[:RUNS]
    )


def _only_loopback(route) -> None:
    if urlparse(route.request.url).hostname == "127.0.0.1":
        route.continue_()
    else:
        route.abort()


def _wait_for_data(page, logged, timeout_s: float = 120.0) -> bytes:
    """Screenshots until the data streamed in, both 3D views draw the mechanism, every run
    is in the key, and the picture has stopped changing."""
    deadline, previous = time.monotonic() + timeout_s, None
    while time.monotonic() < deadline:
        page.wait_for_timeout(1500)
        png = page.screenshot(timeout=90_000)
        regions = [_region(png, *box) for box in VIEWS_3D]
        views = np.hstack(regions)
        streamed = any("Streaming messages from gRPC" in text for _, text in logged)
        drawn = min(_link_pixels(r) for r in regions) > 100
        if streamed and drawn and _runs_in_key(png) == RUNS and previous is not None:
            if np.abs(views - previous).mean() < 0.05:
                return png
        previous = views
    pytest.fail("the viewer did not show the recording in time")


def test_the_recording_in_a_real_browser(served, recording, tmp_path):
    chromium = _browser()
    sync_api = pytest.importorskip("playwright.sync_api", reason=f"no Playwright; {ENABLE_BROWSER}")
    s = served(["view", str(recording), "--web"])
    logged, crashed = [], []
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(
            executable_path=chromium,
            args=[
                *_gl_flags(),
                "--no-sandbox",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
            ],
        )
        try:
            page = browser.new_page(viewport=VIEWPORT)
            page.on("console", lambda m: logged.append((m.type, m.text)))
            page.on("pageerror", lambda e: crashed.append(str(e)))
            page.route("**/*", _only_loopback)
            page.goto(s.url)
            png = _wait_for_data(page, logged)
        finally:
            browser.close()
    (tmp_path / "viewer.png").write_bytes(png)
    if os.environ.get("MARYLAND_MJ_VIEWER_SCREENSHOT"):  # how docs/viewer.png is made
        shutil.copy(tmp_path / "viewer.png", os.environ["MARYLAND_MJ_VIEWER_SCREENSHOT"])
    for box in VIEWS_3D:
        assert _region(png, *box).std() > 5 * EMPTY_3D_STD
    assert _runs_in_key(png) == RUNS
    rerun_errors = [text for kind, text in logged if re.search(r"^\s*ERROR\b", text)]
    assert not rerun_errors and not crashed, (rerun_errors, crashed)
    assert s.stop(signal.SIGINT) == 0
