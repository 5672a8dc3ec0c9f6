"""The command line's bad-input contract: exit 2, one line on stderr naming what was wrong,
nothing written (bad options, a bad --out, bad rig options); and `maryland-bench model`
fails (exit 1) on a model that is not stable held at home.
"""

import argparse

import pytest

from maryland_mj import cli

# --------------------------------------------------- bad options: one line, nothing written


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--control-period", "inf"], "control_period must be > 0 s and finite, got inf"),
        (["--dt", "nan"], "dt must be > 0 s and finite"),
        (["--plant", ","], "--plant names no plant"),
        (["--plant", "mujoco,moon"], "unknown plant 'moon'"),
        (["--jobs", "0"], "argument --jobs: expected a whole number >= 1, got '0'"),
        (["--jobs", "100000"], "argument --jobs: expected at most"),
        (["--out", ""], "--out must name a folder, got an empty string"),
        (["--out", "/proc/maryland"], "is not writable"),
        (["--rerun", "/proc/maryland/run.rrd"], "is not writable"),
    ],
)
def test_bad_command_line_is_one_line_and_writes_nothing(
    tmp_path, capsys, argv, message, bad_input, short_options
):
    out = tmp_path / "out"
    full = ["compare", "--controllers", "pid", "--out", str(out), *short_options, *argv]
    bad_input(capsys, full, message, out)


def test_out_that_is_a_file_is_one_line(tmp_path, capsys, bad_input):
    target = tmp_path / "file"
    target.write_text("mine")
    bad_input(capsys, ["paper", "--out", str(target), "--quiet"], "is a file, not a folder")
    assert target.read_text() == "mine"


_STEP = '{"kind": "motor_torque", "shape": "step", "time": 0.1, "value": [0.1, 0, 0]}'


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["--disturbance", _STEP.replace('"time"', '"when"')],
            "unknown disturbance key(s) ['when']",
        ),
        (["--disturbance", _STEP.replace('"step"', '"ramp"')], "has no shape 'ramp'"),
        (["--disturbance", _STEP.replace("[0.1, 0, 0]", "[0.1, 0]")], "must be 3 numbers"),
        (
            ["--disturbance", _STEP.replace("0.1, ", "5.0, ")],
            "time 5 s is outside the run [0, 0.2) s",
        ),
        (["--disturbance", "{not json"], "--disturbance is not valid JSON"),
        (["--encoder-counts", "-5"], "sensors encoder_counts must be a whole number >= 1, got -5"),
        (["--pwm-bits", "0"], "sensors pwm_bits must be a whole number >= 1"),
        (["--delay", "0.0025"], "sensors delay 0.0025 s is not a whole number of control periods"),
        (["--delay", "-0.001"], "sensors delay must be >= 0 s"),
        (["--delay", "1e9"], "sensors delay 1000000000.0 s must be shorter than the run"),
        (["--pwm-bits", "5000"], "sensors pwm_bits must be <= 52"),
        (
            [
                "--plant",
                "decoupled",
                "--disturbance",
                _STEP.replace("motor_torque", "payload").replace("[0.1, 0, 0]", "0.1"),
            ],
            "the decoupled plant has no platform",
        ),
        (  # two steps of −0.1 kg leave the 0.2 kg platform with nothing: the second is named
            [
                "--disturbance",
                _STEP.replace("motor_torque", "payload").replace("[0.1, 0, 0]", "-0.1"),
                "--disturbance",
                _STEP.replace("motor_torque", "payload")
                .replace("[0.1, 0, 0]", "-0.1")
                .replace('"time": 0.1', '"time": 0.15'),
            ],
            "disturbance 2: payload -0.1 kg leaves the platform (0.1 kg before it, 0 kg after)",
        ),
    ],
)
def test_bad_rig_options_are_one_line_and_write_nothing(
    tmp_path, capsys, argv, message, bad_input, short_options
):
    out = tmp_path / "out"
    full = ["compare", "--controllers", "stiff_pid", "--trajectory", "hold", "--out", str(out)]
    bad_input(capsys, [*full, *short_options, *argv], message, out)


# ------------------------------------------------------------------------ the model command


def test_model_command_fails_on_an_unstable_model(monkeypatch, capsys):
    from maryland_mj.cli import tools

    monkeypatch.setattr(tools, "_hold_at_home", lambda model: (1e-9, 1.0, ["unstable"]))
    assert cli.main(["model"]) == 1
    assert "FAILED: the model is not stable held at home" in capsys.readouterr().out


def test_help_states_each_default_once():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, command in sub.choices.items():
        for action in command._actions:
            text = command._get_formatter()._get_help_string(action) or ""
            text = text.replace("%(default)s", str(action.default))
            assert text.count("default") <= 1, (name, action.dest, text)
            assert "(default: None)" not in text, (name, action.dest)


def test_the_command_line_starts_without_the_plotting_and_signal_libraries():
    """Building the parser and refusing bad input imports neither matplotlib nor
    scipy.signal/scipy.stats (seconds of imports, measured): a command imports them when
    it plots or designs, not to say that its input was wrong."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from maryland_mj import cli\n"
        "cli.build_parser()\n"
        "assert cli.main(['score', 'x', '--jobs', '0']) == 2\n"
        "heavy = [m for m in ('matplotlib', 'scipy.signal', 'scipy.stats') if m in sys.modules]\n"
        "print(heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]"
