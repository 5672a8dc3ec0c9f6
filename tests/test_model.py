import contextlib
import os
import shutil
import subprocess
import sys
import zipfile

import mujoco
import numpy as np
import pytest

from maryland_mj import Params, load_model, model_params
from maryland_mj.physics.dynamics import inverse_dynamics
from maryland_mj.physics.layout import (
    body_name,
    joint_layout,
    joint_name,
    model_variant,
    state_from_platform,
)
from maryland_mj.physics.model import VARIANTS, model_file
from maryland_mj.physics.motor_callbacks import python_motor_callbacks

CUSTOM = Params(
    a=0.22,
    b=0.37,
    h=0.16,
    r=0.06,
    w=0.025,
    m_a=0.12,
    m_b=0.04,
    m_p=0.5,
    i_m=1e-4,
    g=9.7,
    home_height=0.33,
).replace(motor={"jm": 0.005, "bm": 0.05})


@pytest.mark.parametrize("params", [Params(), CUSTOM], ids=["default", "custom"])
def test_compiled_model_equals_params(params):
    m = load_model(params)
    assert model_params(m) == params
    for i in (1, 2, 3):
        link, bar = m.body(body_name(i, "input")), m.body(body_name(i, "bar"))
        rod_a, rod_b = m.body(body_name(i, "rod_a")), m.body(body_name(i, "rod_b"))
        np.testing.assert_allclose(np.linalg.norm(link.pos), params.h, atol=1e-12)
        np.testing.assert_allclose(bar.pos, [params.a, 0, 0], atol=1e-12)
        np.testing.assert_allclose(
            m.site(f"limb{i}_rod_a_tip_site").pos, [params.b, 0, 0], atol=1e-12
        )
        np.testing.assert_allclose(rod_a.pos, [0, params.w, 0], atol=1e-12)
        np.testing.assert_allclose(rod_b.pos, [0, -params.w, 0], atol=1e-12)
        c = m.site(f"limb{i}_platform_a_site").pos
        assert np.hypot(*c[:2]) == pytest.approx(np.hypot(params.r, params.w), abs=1e-12)
        assert link.mass[0] == pytest.approx(params.m_a, abs=1e-15)
        assert rod_a.mass[0] == pytest.approx(params.m_b, abs=1e-15)
        assert bar.mass[0] < 1e-8
        # Input link: uniform rod, m_a a²/3 about the hinge.
        i_hinge = link.inertia[1] + link.mass[0] * link.ipos[0] ** 2
        assert i_hinge == pytest.approx(params.m_a * params.a**2 / 3, rel=1e-12)
        # Lumped rod: two point masses m_b/2 at the ends.
        assert rod_a.inertia[2] == pytest.approx(params.m_b * params.b**2 / 4, rel=1e-12)
        assert rod_a.ipos[0] == pytest.approx(params.b / 2)
        jnt = m.joint(joint_name(i, "input"))
        assert jnt.armature[0] == pytest.approx(params.motor.jm + params.i_m)
        assert jnt.damping[0] == pytest.approx(params.motor.bm)
    assert m.body("platform").mass[0] == pytest.approx(params.m_p)
    np.testing.assert_allclose(m.opt.gravity, [0, 0, -params.g])
    total = params.m_p + 3 * (params.m_a + 2 * params.m_b)
    assert m.body_subtreemass[0] == pytest.approx(total, abs=1e-8)


def test_model_file_as_written_equals_defaults():
    raw = mujoco.MjModel.from_xml_path(str(model_file()))
    built = load_model()
    for name in (
        "body_pos",
        "body_quat",
        "body_mass",
        "body_inertia",
        "body_ipos",
        "qpos0",
        "dof_armature",
        "dof_damping",
        "site_pos",
        "geom_size",
        "key_qpos",
        "key_ctrl",
        "actuator_ctrlrange",
    ):
        np.testing.assert_allclose(
            getattr(raw, name), getattr(built, name), atol=2e-8, err_msg=name
        )


def test_names_options_and_keyframe(model):
    assert [model.actuator(k).name for k in range(3)] == [f"limb{i}_motor" for i in (1, 2, 3)]
    assert [model.joint(int(model.actuator_trnid[k, 0])).name for k in range(3)] == [
        f"limb{i}_input_joint" for i in (1, 2, 3)
    ]
    assert model.neq == 6 and model.nv == 18
    assert model.opt.timestep == 0.001
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert model.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert np.all(model.eq_solref[:, 0] >= 2 * model.opt.timestep)
    qpos, _, _ = state_from_platform(model, np.array([0, 0, 0.35]))
    np.testing.assert_allclose(model.key("home").qpos, qpos, atol=1e-14)
    np.testing.assert_allclose(model.qpos0, qpos, atol=1e-14)
    layout = joint_layout(model)
    np.testing.assert_allclose(qpos[layout.input_qpos], np.full(3, 0.6288358), atol=1e-7)
    # Every body, joint, site and geom says what it is.
    kinds = {
        mujoco.mjtObj.mjOBJ_BODY: ("_link", "base", "platform"),
        mujoco.mjtObj.mjOBJ_JOINT: ("_joint",),
        mujoco.mjtObj.mjOBJ_SITE: ("_site",),
        mujoco.mjtObj.mjOBJ_GEOM: ("_visual",),
        mujoco.mjtObj.mjOBJ_EQUALITY: ("_closure",),
    }
    counts = {
        mujoco.mjtObj.mjOBJ_BODY: model.nbody,
        mujoco.mjtObj.mjOBJ_JOINT: model.njnt,
        mujoco.mjtObj.mjOBJ_SITE: model.nsite,
        mujoco.mjtObj.mjOBJ_GEOM: model.ngeom,
        mujoco.mjtObj.mjOBJ_EQUALITY: model.neq,
    }
    for obj, endings in kinds.items():
        start = 1 if obj == mujoco.mjtObj.mjOBJ_BODY else 0  # the world body
        for k in range(start, counts[obj]):
            name = mujoco.mj_id2name(model, obj, k)
            assert (name and name.endswith(endings)) or name in endings, name


@pytest.mark.parametrize("motor", ["torque", "python", "native"])
def test_home_key_holds_the_pose_with_every_motor(motor):
    params = Params()
    model = load_model(params, motor=motor)
    key = model.key("home")
    hold = inverse_dynamics(np.array(params.home), np.zeros(3), np.zeros(3), params)
    if motor == "torque":
        np.testing.assert_allclose(key.ctrl, hold, rtol=1e-12)
        np.testing.assert_allclose(model.actuator_ctrlrange[:, 1], params.motor.stall_torque)
    else:
        np.testing.assert_allclose(key.act, hold / params.motor.kt, rtol=1e-12)
        np.testing.assert_allclose(key.ctrl, params.motor.ra * hold / params.motor.kt, rtol=1e-12)
        np.testing.assert_allclose(model.actuator_ctrlrange[:, 1], params.motor.v_max)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, key.id)
    hook = (
        python_motor_callbacks(model, data, params.motor)
        if motor == "python"
        else contextlib.nullcontext()
    )
    with hook:
        for _ in range(400):  # 0.2 s
            mujoco.mj_step(model, data)
    layout = joint_layout(model)
    p = data.qpos[layout.platform_qpos : layout.platform_qpos + 3]
    assert np.abs(p - params.home).max() < 1e-6


@pytest.mark.parametrize("scene", [False, True], ids=["model", "scene"])
@pytest.mark.parametrize("motor", ["torque", "python", "native"])
def test_model_steps_under_random_controls_without_warnings(scene, motor):
    """Menagerie's model test: compile, step 1 s under random controls, no MuJoCo warning."""
    params = Params()
    model = load_model(params, scene=scene, motor=motor)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange.T
    hook = (
        python_motor_callbacks(model, data, params.motor)
        if motor == "python"
        else contextlib.nullcontext()
    )
    # Random controls around the holding ones, redrawn every 10 ms, within ±20 % of the limit.
    hold = data.ctrl.copy()
    with hook:
        for k in range(int(1.0 / model.opt.timestep)):
            if k % 20 == 0:
                data.ctrl[:] = np.clip(hold + 0.2 * (hi - lo) * rng.uniform(-0.5, 0.5, 3), lo, hi)
            mujoco.mj_step(model, data)
    warned = {
        mujoco.mjtWarning(w).name: data.warning[w].number
        for w in range(len(data.warning))
        if data.warning[w].number
    }
    assert not warned
    # Measured 1.3e-5 m (native motor, implicitfast at 0.5 ms, the closures' solref 4 ms).
    closure = np.abs(data.site_xpos[model.eq_obj1id] - data.site_xpos[model.eq_obj2id]).max()
    assert closure < 3e-5


def test_variants():
    assert set(VARIANTS) == {"lumped", "uniform", "massive_bars"}
    uni = load_model(variant="uniform")
    assert model_variant(uni) == "uniform"
    params = Params()
    assert uni.body(body_name(1, "rod_a")).inertia[2] == pytest.approx(
        params.m_b * params.b**2 / 12
    )
    heavy = load_model(variant="massive_bars")
    assert heavy.body(body_name(2, "bar")).mass[0] == pytest.approx(params.bar_mass)
    assert heavy.body("platform").mass[0] == pytest.approx(params.m_p + 3 * params.bar_mass)
    with pytest.raises(ValueError, match=r"unknown model variant 'steel'"):
        load_model(variant="steel")
    with pytest.raises(TypeError, match=r"params must be maryland_mj\.Params"):
        load_model({"a": 1})


def test_scene_compiles_with_same_mechanism(model):
    scene = load_model(scene=True)
    assert scene.nv == model.nv and scene.neq == model.neq
    assert scene.geom("floor").id >= 0


def _closure(model, data):
    return np.abs(data.site_xpos[model.eq_obj1id] - data.site_xpos[model.eq_obj2id]).max()


def _tilt(quat):
    return 2 * np.arcsin(min(1.0, np.linalg.norm(quat[1:])))


def test_held_at_home_by_oracle_torques(model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    data.ctrl[:] = inverse_dynamics(np.array([0, 0, 0.35]), np.zeros(3), np.zeros(3))
    layout = joint_layout(model)
    worst_closure = worst_tilt = 0.0
    for _ in range(int(2.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
        worst_closure = max(worst_closure, _closure(model, data))
        quat = data.qpos[layout.platform_qpos + 3 : layout.platform_qpos + 7]
        worst_tilt = max(worst_tilt, _tilt(quat))
    assert worst_closure < 1e-7
    assert worst_tilt < 1e-6
    # Held, not drifting: the platform stays within 1 µm of home.
    p = data.qpos[layout.platform_qpos : layout.platform_qpos + 3]
    assert np.abs(p - [0, 0, 0.35]).max() < 1e-6


def test_wheel_installs_and_finds_the_models(tmp_path):
    root = model_file().parents[2]
    if not (root / "pyproject.toml").is_file():
        pytest.skip("not a source checkout")
    # Build from a clean copy: an in-tree build/ folder could carry stale modules.
    source = tmp_path / "source"
    shutil.copytree(
        root,
        source,
        ignore=shutil.ignore_patterns(".git", ".venv", ".ci", "build", "results", "*.egg-info"),
    )
    wheels, target = tmp_path / "wheels", tmp_path / "site"
    pip = [sys.executable, "-m", "pip", "-q", "--disable-pip-version-check"]
    subprocess.run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(wheels), str(source)],
        check=True,
        capture_output=True,
    )
    (wheel,) = wheels.glob("*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "maryland_mj/models/maryland.xml" in names
    assert "maryland_mj/models/scene.xml" in names
    modules = {str(f.relative_to(root)) for f in (root / "maryland_mj").rglob("*.py")}
    top_level = {n.split("/")[0] for n in names} - {"maryland_mj"}
    assert all(n.endswith((".dist-info", ".data")) for n in top_level), top_level
    assert modules <= names, sorted(modules - names)
    subprocess.run(
        [*pip, "install", "--no-deps", "--target", str(target), str(wheel)],
        check=True,
        capture_output=True,
    )
    code = (
        "import maryland_mj, maryland_mj.cli, maryland_mj.physics.model as m; "
        f"assert maryland_mj.__file__.startswith({str(target)!r}), maryland_mj.__file__; "
        f"assert str(m.model_file()).startswith({str(target)!r}); "
        "assert m.load_model(scene=True).nv == 18; "
        # Another distribution's top-level `controllers` installed beside it: both import.
        "import controllers, maryland_mj.controllers as ours; "
        "assert controllers.OTHER and ours.PID.__module__ == 'maryland_mj.controllers.pid'"
    )
    (target / "controllers").mkdir()
    (target / "controllers" / "__init__.py").write_text("OTHER = True\n")
    env = {**os.environ, "PYTHONPATH": str(target)}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=tmp_path)
