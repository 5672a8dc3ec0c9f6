"""The speed scripts in benchmarks/ run (they print figures by hand, not in CI): each is
run here on a tiny workload, so that a change of the API they call cannot break them
unnoticed (as reading `RunSettings` as a dict once did). Their figures are not checked:
timing is the scripts' job, on a quiet machine."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted((ROOT / "benchmarks").glob("*.py"))

TINY = {
    "batch_rate.py": ["--batch", "2", "--duration", "0.02", "--repeats", "1"],
    "closed_loop_rate.py": ["--repeats", "1", "--duration", "0.02"],
    "env_rate.py": ["--repeats", "1", "--duration", "0.02", "--members", "2"],
    "integrator_cost.py": ["--repeats", "1", "--duration", "0.02"],
    "objective_rate.py": ["--points", "2", "--repeats", "1", "--tasks", "1"],
    "paper_timing.py": ["--duration", "0.05"],
    "step_rate.py": ["--steps", "100"],
    "tuning_rate.py": ["--evaluations", "2", "--repeats", "1", "--duration", "0.05"],
    "verdict_range.py": [
        "--gains",
        str(ROOT / "maryland_mj" / "tuned" / "tuned_position.json"),
        "--cases",
        "1",
        "--jobs",
        "1",
        "--duration",
        "0.05",
    ],
}
"""Arguments that make each script's work tiny (a new script must add its own)."""


def test_every_script_has_a_tiny_workload():
    assert sorted(TINY) == [s.name for s in SCRIPTS]


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_benchmark_script_runs(script):
    done = subprocess.run(
        [sys.executable, str(script), *TINY[script.name]],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip(), "printed no figures"
