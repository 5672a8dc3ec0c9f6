"""The install a new user gets: README's commands, the lock, CI running them as written."""

import json
import re
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.version import Version

REPO = Path(__file__).resolve().parents[1]
LOCK = REPO / "requirements" / "lock.txt"


def _lock() -> dict[str, list[tuple[Version, str]]]:
    """name -> [(version, environment marker)] of the lock (one per Python fork)."""
    pins: dict[str, list[tuple[Version, str]]] = {}
    for line in LOCK.read_text().splitlines():
        match = re.match(r"^([A-Za-z0-9_.\-]+)==([^\s;]+)\s*(?:;\s*(.*))?$", line)
        if match:
            name = match[1].lower().replace("_", "-")
            pins.setdefault(name, []).append((Version(match[2]), match[3] or ""))
    return pins


def _readme_commands() -> list[str]:
    block = re.search(
        r"## Set-up: two commands.*?```bash\n(.*?)```", (REPO / "README.md").read_text(), re.S
    )
    assert block, "README has no set-up block"
    return block[1].strip().splitlines()


def test_readme_gives_two_commands_that_install_with_the_lock():
    commands = _readme_commands()
    assert len(commands) == 2
    for command in commands:
        assert command.startswith('python -m pip install -c requirements/lock.txt -e ".[test]" && ')
    assert commands[0].endswith("maryland-bench paper")
    assert commands[1].endswith("python -m pytest")


def test_ci_runs_readmes_test_command_in_a_virtual_environment_of_its_own():
    ci = (REPO / ".ci" / "run").read_text().splitlines()
    test_command = _readme_commands()[1]
    assert test_command in ci
    made = ci.index("python3 -m venv .ci/venv")
    assert made < ci.index(". .ci/venv/bin/activate") < ci.index(test_command)
    assert "bash requirements/test-newest" in ci


def _pyproject_requirements() -> list[Requirement]:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    reqs = [*project["dependencies"], *extras["test"], *extras["env"], *extras["dask"]]
    return [Requirement(r) for r in reqs]


@pytest.mark.parametrize("req", _pyproject_requirements(), ids=str)
def test_the_lock_pins_every_dependency_within_pyprojects_range(req):
    pins = _lock().get(req.name.lower().replace("_", "-"))
    assert pins, f"{req.name} is not in the lock: run bash requirements/compile"
    for version, _ in pins:
        assert req.specifier.contains(version, prereleases=True), (req, version)


def test_the_lock_pins_the_engine_that_made_the_committed_numbers():
    """The regression baseline is the pinned engine's (compared bit for bit); every other
    committed number file names the engine that made it, so that its tests compare bit
    for bit under it and within the cross-engine tolerance under the pin (docs/metrics.md,
    "Reproducing committed numbers": the paper track's tunings of MuJoCo 4.0.1 reproduce
    under 4.1.0 within it)."""
    engine = Requirement(
        next(
            line
            for line in (REPO / "requirements" / "engine.txt").read_text().splitlines()
            if line and not line.startswith("#")
        )
    )
    pinned = {str(v) for v, _ in _lock()[engine.name]}
    (version,) = {s.version for s in engine.specifier}
    assert pinned == {version}
    baseline = json.loads((REPO / "benchmarks" / "baseline.json").read_text())["versions"]
    assert baseline["mujoco"] == version
    files = sorted((REPO / "maryland_mj" / "tuned").glob("*.json"))
    files += sorted((REPO / "benchmarks" / "scores").rglob("*.json"))  # every suite version
    for path in files:
        recorded = json.loads(path.read_text())["versions"]
        assert recorded.get("mujoco"), f"{path.name} does not name the engine that made it"
