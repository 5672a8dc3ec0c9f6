"""Rerun recordings, read back with rerun.chunk.RrdReader (rerun-sdk 0.41)."""

import colorsys
import math
from collections import defaultdict

import mujoco
import numpy as np
import pytest

from maryland_mj import cli, load_model
from maryland_mj.bench.recording import (
    CAMERA,
    POSE_STRIDE,
    RUN_COLOURS,
    SERIES,
    blueprint,
    camera_pose,
    check_target,
    record_runs,
)
from maryland_mj.bench.runs import RunConfig, run_all
from maryland_mj.bench.viewing import view

rerun_chunk = pytest.importorskip("rerun.chunk")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    specs = [
        RunConfig.of(controller="stiff_pid", trajectory="helix", plant="mujoco", duration=0.6),
        RunConfig.of(controller="pid", trajectory="helix", plant="decoupled", duration=0.6),
    ]
    records = run_all(specs, jobs=1, progress=False)
    path = tmp_path_factory.mktemp("rrd") / "runs.rrd"
    record_runs(records, path)
    return records, path


def read(path):
    """entity → (static row count, temporal row count) and the temporal chunks."""
    rows = defaultdict(lambda: [0, 0])
    chunks = defaultdict(list)
    for chunk in rerun_chunk.RrdReader(str(path)).store().stream():
        rows[chunk.entity_path][0 if chunk.is_static else 1] += chunk.num_rows
        if not chunk.is_static:
            chunks[chunk.entity_path].append(chunk.to_record_batch())
    return rows, chunks


def test_entities_and_row_counts(recorded):
    records, path = recorded
    rows, _ = read(path)
    n = records[0].result.t.size
    mj, dec = records[0].config.name, records[1].config.name
    assert (mj, dec) == ("helix_stiff_pid_mujoco", "helix_pid_decoupled")
    for run in (mj, dec):
        for quantity in SERIES:
            for j in (1, 2, 3):
                assert rows[f"/{run}/series/{quantity}/motor{j}"][1] == n
        assert rows[f"/{run}/series/closure_violation"][1] == n
        assert rows[f"/{run}/series/platform_error"][1] == n
    poses = math.ceil(n / POSE_STRIDE)
    for i in (1, 2, 3):
        for part in ("input", "bar", "rod_a", "rod_b"):
            body = f"/{mj}/world/limb{i}_{part}_link"
            assert rows[body][1] == poses
            assert rows[f"{body}/limb{i}_{part}_visual"][0] == 2  # pose + shape
    assert rows[f"/{mj}/world/platform"][1] == poses
    assert rows[f"/{mj}/world/desired_path"][0] == 1
    assert not any(k.startswith(f"/{dec}/world") for k in rows)  # no mechanism to draw


def test_blueprint_and_footer(recorded):
    _, path = recorded
    reader = rerun_chunk.RrdReader(str(path))
    assert len(reader.blueprints()) == 1
    assert len(reader.recordings()) == 1
    assert b"RRF2FOOT" in path.read_bytes()[-32:]  # finalised
    assert not list(path.parent.glob(".*"))  # no temporary file left


def _quat_rotate(q_xyzw, v):
    x, y, z, w = q_xyzw
    u, v = np.array([x, y, z]), np.asarray(v, dtype=float)
    return v + 2 * np.cross(u, np.cross(u, v) + w * v)


def test_body_poses_place_the_rods_where_mujoco_has_them(recorded):
    """Capsule ends of rod_a from the logged poses (x-y-z-w) are MuJoCo's rod hinge and tip."""
    records, path = recorded
    result = records[0].result
    _, chunks = read(path)
    batch = chunks[f"/{records[0].config.name}/world/limb1_rod_a_link"][0]
    trans = np.array(batch.column(batch.schema.names.index("Transform3D:translation")).to_pylist())
    quat = np.array(batch.column(batch.schema.names.index("Transform3D:quaternion")).to_pylist())
    model = load_model(result.params, motor="python")
    data = mujoco.MjData(model)
    g = model.geom("limb1_rod_a_visual").id
    half = model.geom_size[g, 1]
    for row in (0, len(trans) // 2, len(trans) - 1):
        data.qpos[:] = result.qpos[row * POSE_STRIDE]
        mujoco.mj_kinematics(model, data)
        geom_q = np.concatenate([model.geom_quat[g, 1:], model.geom_quat[g, :1]])
        ends = [
            trans[row][0]
            + _quat_rotate(quat[row][0], model.geom_pos[g] + _quat_rotate(geom_q, [0, 0, s * half]))
            for s in (-1.0, 1.0)
        ]
        tip, hinge = data.site("limb1_rod_a_tip_site").xpos, data.body("limb1_rod_a_link").xpos
        # Float32 storage in the recording: agreement to ~1e-7 m.
        assert min(np.linalg.norm(e - tip) for e in ends) < 1e-6
        assert min(np.linalg.norm(e - hinge) for e in ends) < 1e-6


def test_cli_writes_one_recording_and_bad_targets_fail_early(tmp_path, capsys):
    rrd = tmp_path / "cmp.rrd"
    rc = cli.main(
        [
            "compare",
            "--controllers",
            "stiff_pid,pid",
            "--trajectory",
            "hold",
            "--duration",
            "0.2",
            "--out",
            str(tmp_path / "o"),
            "--rerun",
            str(rrd),
            "--no-figures",
            "--quiet",
        ]
    )
    assert rc == 0 and rrd.is_file()
    rows, _ = read(rrd)
    assert any(k.startswith("/hold_stiff_pid_mujoco/") for k in rows)
    assert any(k.startswith("/hold_pid_mujoco/") for k in rows)
    check_target(tmp_path / "missing" / "x.rrd")  # a folder to be made, like --out's
    assert not (tmp_path / "missing").exists()  # checked, nothing made
    (tmp_path / "file").write_text("mine")
    with pytest.raises(ValueError, match="is a file, not a folder"):
        check_target(tmp_path / "file" / "x.rrd")
    with pytest.raises(ValueError, match=r"must end in \.rrd"):
        check_target(tmp_path / "x.txt")
    bad = [
        "compare",
        "--controllers",
        "pid",
        "--rerun",
        "/proc/nope/x.rrd",
        "--out",
        str(tmp_path / "never"),
    ]
    assert cli.main(bad) == 2
    assert "is not writable" in capsys.readouterr().err
    assert not (tmp_path / "never").exists()


def test_a_recording_may_go_into_the_out_folder_the_command_makes(tmp_path, monkeypatch):
    """README's tour line `paper --rerun results/paper.rrd`, in a fresh folder."""
    monkeypatch.chdir(tmp_path)
    argv = ["compare", "--controllers", "stiff_pid", "--trajectory", "hold"]
    argv += ["--duration", "0.1", "--rerun", "results/run.rrd", "--no-figures", "--quiet"]
    assert cli.main(argv) == 0
    assert (tmp_path / "results" / "run.rrd").is_file()


def test_view_without_display_is_a_clear_error(recorded, monkeypatch):
    _, path = recorded
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ValueError, match=r"cannot start the Rerun viewer: no display.*--web"):
        view(path)
    with pytest.raises(ValueError, match="not found"):
        view(path.parent / "none.rrd")


def _static_colours(path):
    """entity → its series colour (RGB) as logged with SeriesLines."""
    colours = {}
    for chunk in rerun_chunk.RrdReader(str(path)).store().stream():
        if chunk.is_static and "/series/" in chunk.entity_path:
            batch = chunk.to_record_batch()
            if "SeriesLines:colors" in batch.schema.names:
                packed = batch.column(batch.schema.names.index("SeriesLines:colors"))[0][0]
                rgba = int(packed.as_py()).to_bytes(4, "big")  # Rerun packs 0xRRGGBBAA
                colours[chunk.entity_path] = tuple(rgba[:3])
    return colours


def test_each_run_is_one_colour_family(recorded):
    """A run's motors share its hue (darker, same, lighter); two runs differ in hue."""
    records, path = recorded
    colours = _static_colours(path)
    hues = []
    for k, record in enumerate(records):
        root = f"/{record.config.name}/series"
        assert colours[f"{root}/closure_violation"] == RUN_COLOURS[k]
        assert colours[f"{root}/platform_error"] == RUN_COLOURS[k]
        for quantity in SERIES:
            hsv = [
                colorsys.rgb_to_hsv(*(c / 255 for c in colours[f"{root}/{quantity}/motor{j}"]))
                for j in (1, 2, 3)
            ]
            assert max(h for h, _, _ in hsv) - min(h for h, _, _ in hsv) < 0.01
            assert hsv[0][2] < hsv[1][2]  # motor 1 darker than motor 2
            assert hsv[2][1] < hsv[1][1]  # motor 3 paler than motor 2
        hues.append(hsv[1][0])
    assert abs(hues[0] - hues[1]) > 0.1


def test_blueprint_groups_the_series_per_motor_and_keeps_one_legend():
    rrb = pytest.importorskip("rerun.blueprint")
    names = ["a_mujoco", "b_mujoco", "c_decoupled", "d_decoupled"]
    views_3d, (tabs, key) = (
        c.contents for c in blueprint(rrb, names, names[:2]).root_container.contents
    )
    assert [v.origin for v in views_3d] == ["/a_mujoco/world", "/b_mujoco/world"]
    assert [t.name for t in tabs.contents] == ["motor 1", "motor 2", "motor 3", "loop closures"]
    (closures,) = tabs.contents[3].contents
    assert closures.contents == [f"/{n}/series/closure_violation" for n in names]
    assert closures.name == "loop-closure violation (µm)"
    for motor, grid in enumerate(tabs.contents[:3], start=1):
        assert [v.name for v in grid.contents] == [
            f"{lab} ({unit})" for lab, unit in SERIES.values()
        ]
        for plot, quantity in zip(grid.contents, SERIES, strict=True):
            assert plot.contents == [f"/{n}/series/{quantity}/motor{motor}" for n in names]
            assert plot.properties["PlotLegend"].visible.as_arrow_array().to_pylist() == [False]
    assert key.contents == [f"/{n}/series/platform_error" for n in names]
    assert key.name == "platform error |p − p_d| (mm)"
    assert key.properties["PlotLegend"].visible.as_arrow_array().to_pylist() == [True]
    only_series = blueprint(rrb, names[2:], []).root_container
    assert len(only_series.contents) == 2  # the tabs and the key, no 3D view


def test_the_scored_error_and_the_closures_are_logged_in_units_a_person_reads(recorded):
    """The platform error |p − p_d| in mm (what the suite scores), the loop closure in µm
    (it read "0.018" in "(m)" for 1.8e-8 m)."""
    records, path = recorded
    _, chunks = read(path)
    r = records[0].result
    name = records[0].config.name

    def logged(quantity):
        values = []
        for batch in chunks[f"/{name}/series/{quantity}"]:
            column = batch.column(batch.schema.names.index("Scalars:scalars"))
            values += [v[0] for v in column.to_pylist()]
        return np.array(values)

    error = 1e3 * np.linalg.norm(r.platform - r.platform_des, axis=1)
    np.testing.assert_allclose(logged("platform_error"), error, rtol=1e-12)
    np.testing.assert_allclose(logged("closure_violation"), 1e6 * r.closure_violation)


def test_3d_views_see_the_whole_mechanism_through_the_scene_camera(recorded, model):
    """The eye is the scene's named camera, looking along its axis; every body and site of
    the recorded run is inside that camera's own field of view (MuJoCo fovy, 2:1 view)."""
    records, _ = recorded
    scene = load_model(scene=True)
    cam = scene.cam(CAMERA)
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, cam.quat)
    rot = rot.reshape(3, 3)
    position, target = camera_pose()
    np.testing.assert_allclose(position, cam.pos)
    axis = (target - position) / np.linalg.norm(target - position)
    np.testing.assert_allclose(axis, -rot[:, 2], atol=1e-12)
    result = records[0].result
    data = mujoco.MjData(model)
    half = np.tan(np.radians(scene.cam_fovy[cam.id] / 2))
    for q in result.qpos[::POSE_STRIDE]:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        local = (np.vstack([data.xpos[1:], data.site_xpos]) - cam.pos) @ rot  # x right, y up
        depth = -local[:, 2]
        assert depth.min() > 0.3
        assert np.abs(local[:, 1] / depth).max() < half
        assert np.abs(local[:, 0] / depth).max() < 2 * half


def test_a_recording_named_like_a_folder_is_refused_before_simulating(tmp_path, capsys):
    """Found before any run (exit 2, one line), not after the simulation."""
    from maryland_mj import cli

    target = tmp_path / "old.rrd"
    target.mkdir()
    out = tmp_path / "o"
    argv = ["paper", "--out", str(out), "--rerun", str(target), "--quiet", "--no-figures"]
    assert cli.main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == [
        f"maryland-bench: error: cannot write Rerun recording {target}: it is a folder"
    ]
    assert not out.exists() and not any(target.iterdir())
