import json

import pytest

from maryland_mj import MotorParams, Params


def test_defaults_are_spec_values():
    p = Params()
    assert (p.a, p.b, p.h, p.r, p.w) == (0.20, 0.35, 0.15, 0.05, 0.03)
    assert (p.m_a, p.m_b, p.m_p, p.i_m, p.g) == (0.10, 0.05, 0.20, 0.0, 9.81)
    m = p.motor
    assert (m.ra, m.la, m.kt, m.kv, m.jm, m.bm, m.v_max) == (
        1.4,
        0.00805,
        0.095,
        0.095,
        0.00434,
        0.07812,
        36.0,
    )
    assert p.input_inertia == pytest.approx(0.1 * 0.04 / 3 + 0.05 * 0.04)
    assert p.moving_mass == pytest.approx(0.35)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"a": -0.2}, "Params.a"),
        ({"b": 0.0}, "Params.b"),
        ({"m_p": -1.0}, "Params.m_p"),
        ({"h": None}, "Params.h: missing value"),
        ({"r": float("nan")}, "Params.r: must be finite"),
        ({"w": "wide"}, "Params.w: expected a number"),
        ({"b": 0.1}, "Params.b"),  # rod too short to reach the home pose
        ({"w": 0.4}, "Params.w"),
    ],
)
def test_bad_params_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        Params(**kwargs)


def test_bad_motor_constant_names_the_field():
    with pytest.raises(ValueError, match=r"MotorParams\.kt"):
        MotorParams(kt=0.0)
    with pytest.raises(ValueError, match=r"MotorParams\.bm"):
        MotorParams(bm=-0.1)


def test_rod_too_short_message_is_readable():
    with pytest.raises(ValueError, match=r"cannot reach the home pose"):
        Params(b=0.1)


def test_load_from_toml_and_json(tmp_path):
    toml = tmp_path / "table1.toml"
    toml.write_text("a = 0.22\nm_p = 0.5\n[motor]\nkt = 0.1\n")
    p = Params.from_file(toml)
    assert (p.a, p.m_p, p.motor.kt, p.b) == (0.22, 0.5, 0.1, 0.35)
    js = tmp_path / "table1.json"
    js.write_text(json.dumps(p.to_dict()))
    assert Params.from_file(js) == p


def test_file_errors_are_clear(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("a = 0.2\nlenght = 3\n")
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['lenght'\]"):
        Params.from_file(bad)
    bad.write_text("[motor]\nKt = 1\n")
    with pytest.raises(ValueError, match=r"unknown motor parameter\(s\) \['Kt'\]"):
        Params.from_file(bad)
    bad.write_text("a = -1\n")
    with pytest.raises(ValueError, match=r"Params\.a: must be > 0"):
        Params.from_file(bad)
    bad.write_text("a = [\n")
    with pytest.raises(ValueError, match=r"not valid"):
        Params.from_file(bad)
    with pytest.raises(ValueError, match=r"parameter file .*missing\.toml not found"):
        Params.from_file(tmp_path / "missing.toml")
    with pytest.raises(ValueError, match=r"cannot read parameter file .*: it is a folder"):
        Params.from_file(tmp_path)
    bad.write_text("[[a]]\nb = 1\n")
    bad.with_suffix(".json").write_text("[1, 2]")
    with pytest.raises(ValueError, match=r"expected a table at top level"):
        Params.from_file(bad.with_suffix(".json"))


def test_motor_closed_forms():
    m = MotorParams()
    assert m.stall_torque == pytest.approx(0.095 * 36 / 1.4)
    assert m.no_load_speed == pytest.approx(0.095 * 36 / (1.4 * 0.07812 + 0.095**2))
