"""`maryland_mj.bench.registry`: a controller spec's keywords are typed against the
constructor it names, and a user's file or module that cannot load is one line on stderr,
never a traceback (bad input: exit 2, nothing written).
"""

import json
import pickle

import pytest

from maryland_mj import cli
from maryland_mj.bench import registry
from maryland_mj.bench.registry import ControllerSpec, build_controller
from maryland_mj.bench.runs import RunConfig

# --------------------------------------------------- keywords typed against the constructor


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("PID(anti_windup=false)(kp=1)", "expected NAME(key=value, ...)"),
        ("pid(kp=1)(kd=2)", "expected NAME(key=value, ...)"),
        ("PID(anti_windup=off)", "anti_windup must be true or false, got 'off'"),
        ("PID(feedforward=off)", "feedforward must be true or false, got 'off'"),
        ("PID(kp=1, kp=2)", "keyword 'kp' given twice"),
        ("FOPID(n=1.5)", "n must be an integer, got 1.5"),
        ("FOPID(memory=1000.0)", "memory must be an integer, got 1000.0"),
        ("PID(kp=fast)", "kp must be a number, got 'fast'"),
        ("PID(kp='a')", "kp must be a number, got 'a'"),
        ("PID(kq=1)", "unknown keyword 'kq' for PID"),
        ("stiff_pid(anti_windup=no)", "anti_windup must be true or false, got 'no'"),
    ],
)
def test_controller_keywords_are_type_checked(
    tmp_path, capsys, spec, message, bad_input, short_options
):
    out = tmp_path / "out"
    bad_input(
        capsys, ["compare", "--controllers", spec, "--out", str(out), *short_options], message, out
    )


def test_boolean_words_mean_what_they_say(tmp_path, short_options):
    out = tmp_path / "out"
    rc = cli.main(
        [
            "compare",
            "--controllers",
            "PID(kp=300, error=position, anti_windup=false)",
            "--out",
            str(out),
            *short_options,
        ]
    )
    assert rc == 0
    (run,) = json.loads((out / "metrics.json").read_text())["runs"]
    assert run["controller_config"]["anti_windup"] is False
    assert run["controller_config"]["error"] == "position"


# ------------------------------------------------- a user's code that cannot load: one line


@pytest.mark.parametrize(
    ("source", "message"),
    [
        ("def broken(:\n", "cannot load controller file"),
        ("import no_such_module_at_all\n", "No module named 'no_such_module_at_all'"),
        ("raise RuntimeError('boom at import')\n", "RuntimeError: boom at import"),
    ],
)
def test_broken_user_file_is_one_line(tmp_path, capsys, source, message, bad_input, short_options):
    path = tmp_path / "mine.py"
    path.write_text(source)
    out = tmp_path / "out"
    bad_input(
        capsys,
        ["compare", "--controllers", f"{path}:X", "--out", str(out), *short_options],
        message,
        out,
    )


def test_relative_module_is_one_line(tmp_path, capsys, bad_input):
    bad_input(
        capsys,
        ["compare", "--controllers", ".mod:Class", "--out", str(tmp_path / "o")],
        "cannot import controller module '.mod'",
    )


def test_a_damaged_committed_tuning_does_not_take_the_registry_down(tmp_path, monkeypatch):
    """A tuning written over a committed file, or a damaged one, left every command (and
    --help) dying at import, where the presets are built."""
    from maryland_mj.bench import registry

    bad = tmp_path / "tuned_position.json"
    bad.write_text('{"controllers": {"pid": {"controller": "PID(kp=')
    monkeypatch.setattr(registry, "tuned_file", lambda name: bad)
    monkeypatch.setattr(registry, "DAMAGED_TUNINGS", {})
    assert registry._tuned_presets() == {}
    assert bad in registry.DAMAGED_TUNINGS
    kept = {k: v for k, v in registry.BUILTIN.items() if not k.startswith("tuned_")}
    monkeypatch.setattr(registry, "BUILTIN", kept)
    with pytest.raises(ValueError, match=r"the committed tuning .* is damaged"):
        registry.build_controller("tuned_pid_position")


@pytest.mark.parametrize(
    ("module_code", "init_code", "message"),
    [
        ("raise SystemExit(0)", "pass", "cannot load controller file"),
        ("raise KeyboardInterrupt", "pass", "KeyboardInterrupt"),
        ("", "raise SystemExit(0)", "raised SystemExit: 0"),
        ("", "raise RuntimeError('no rig attached')", "raised RuntimeError: no rig attached"),
        # os._exit, which no handler sees: the build is probed in a forked child first
        ("import os; os._exit(0)", "pass", "ended its process (exit status 0)"),
        ("import os", "os._exit(0)", "ended its process (exit status 0)"),
    ],
)
def test_user_code_that_exits_or_raises_is_bad_input_not_exit_0(
    tmp_path, capsys, bad_input, module_code, init_code, message
):
    """A controller file that raised SystemExit(0) or called os._exit(0) made compare,
    score and the others exit 0 with no output: a CI gate passed by the file it checks."""
    mine = tmp_path / "mine.py"
    mine.write_text(
        "from maryland_mj.controllers import PID\n"
        f"{module_code}\n"
        "class Mine(PID):\n"
        "    def __init__(self, **kw):\n"
        f"        {init_code}\n"
        "        super().__init__(**kw)\n"
    )
    out = tmp_path / "out"
    for argv in (
        ["compare", "--controllers", f"{mine}:Mine", "--duration", "0.1", "--out", str(out)],
        ["score", f"{mine}:Mine", "--out", str(out)],
    ):
        bad_input(capsys, argv, message, out)


# ------------------------------------------------------------- a spec parsed once, typed


def test_a_parsed_spec_builds_what_its_text_builds_and_crosses_processes():
    text = "PID(kp=300, ki=3000, kd=10, error=position)"
    spec = ControllerSpec.parse(text)
    assert (spec.name, spec.kwargs) == (
        "PID",
        {"kp": 300.0, "ki": 3000.0, "kd": 10.0, "error": "position"},
    )
    assert spec.text == text and str(spec) == "PID(kp=300.0, ki=3000.0, kd=10.0, error='position')"
    assert ControllerSpec.parse(str(spec)) == spec  # the canonical text reads back as itself
    assert pickle.loads(pickle.dumps(spec)) == spec
    built, again = spec.build(), build_controller(text)
    assert built is not spec.build() and built.describe() == again.describe()
    assert built.name == again.name == "PID_kp300_ki3000_kd10_errorposition"  # from the text
    with pytest.raises(ValueError, match="unknown keyword 'kq' for PID"):
        ControllerSpec.parse("PID(kq=1)")


def test_runs_given_one_parsed_spec_are_checked_by_one_build(monkeypatch):
    builds, real = [], ControllerSpec.build
    monkeypatch.setattr(ControllerSpec, "build", lambda self: builds.append(self) or real(self))
    spec = ControllerSpec.parse("stiff_pid")
    configs = [RunConfig(spec, trajectory, name=trajectory) for trajectory in ("paper", "helix")]
    assert [c.controller for c in configs] == ["stiff_pid"] * 2  # kept as its text
    assert all(c.spec is spec for c in configs)
    for config in configs:
        config.validate()
    assert len(builds) == 1
    # A config given the text parses it once, when first asked.
    parses, parse = [], ControllerSpec.parse.__func__
    monkeypatch.setattr(
        ControllerSpec, "parse", classmethod(lambda cls, t: parses.append(t) or parse(cls, t))
    )
    config = RunConfig("pid(kp=1)")
    assert config.spec is config.spec and parses == ["pid(kp=1)"]
    assert registry.controller_spec(spec) is spec
