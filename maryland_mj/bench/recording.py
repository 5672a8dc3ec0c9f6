"""Rerun recordings of runs: one .rrd with every run side by side (rerun-sdk 0.41).

Per run, under the entity root `/{run name}`:

- `world/{body}` — each body's pose over time (`Transform3D` columns; MuJoCo's w-first
  quaternions reordered to Rerun's x-y-z-w), with its geoms as static children built
  from the model's own capsules, boxes, cylinders and spheres in the model's colours;
  `world/desired_path`, `world/actual_path` — the platform's paths (MuJoCo runs; the
  decoupled plant has no mechanism to draw, only its series);
- `series/{quantity}/motor{1,2,3}` — θ_d and θ, desired and obtained motor torque,
  torque and angle errors, voltage, current; `series/platform_error` — |p − p_d| in mm,
  the quantity the suite scores; `series/closure_violation` — in µm (1e-9..1e-6 m: a
  unit in which a person reads it).

One timeline, `sim_time` (s). Whole series go in with `send_columns`. Each run has one
colour family (`RUN_COLOURS`): its motors are a dark, the base and a light shade of it.
The default blueprint puts the 3D views next to each other, all seen from the scene's
named camera (`CAMERA`), and below them one tab per motor with a plot per quantity
holding that motor's series of every run, legends hidden, and a tab with the loop-closure
violation; beside the tabs, the platform-error plot (one series per run, in its base
colour) carries the one legend.
The file is written to a temporary name and renamed when complete (finalised with its
footer), so a failed write leaves nothing behind.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np

from .outputs import atomic_save

__all__ = [
    "CAMERA",
    "RUN_COLOURS",
    "SERIES",
    "camera_pose",
    "check_recording",
    "check_target",
    "record_runs",
    "series_colour",
]

SERIES = {
    "theta_des": ("θ_d", "rad"),
    "theta": ("θ", "rad"),
    "torque_des": ("Tm_des", "N·m"),
    "torque": ("Tm = Kt·i", "N·m"),
    "torque_error": ("Tm_des − Tm", "N·m"),
    "angle_error": ("θ_d − θ", "rad"),
    "voltage": ("V", "V"),
    "current": ("i", "A"),
}
"""Per-joint series logged for every run: entity name → (label, unit)."""

POSE_STRIDE = 10
"""Body poses are logged every POSE_STRIDE-th sample (100 Hz at Tc = 1 ms)."""

RUN_COLOURS = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)
"""Base colour (RGB) of the runs in the order they are recorded (Tableau 10, then again)."""

MOTOR_SHADES = (-0.35, 0.0, 0.45)
"""Motor 1, 2, 3 of a run: its colour mixed with black (< 0) or white (> 0) by this much.

Mixing with black or white scales every difference between the channels alike, so the
three shades keep the run's hue exactly: a run is one colour family."""

CAMERA = "front"
"""The named camera of `maryland_mj/models/scene.xml` through which every 3D view sees the
mechanism."""


def _rerun():
    try:
        import rerun as rr
        import rerun.blueprint as rrb
    except ImportError as exc:  # pragma: no cover - rerun-sdk is a dependency
        raise ValueError(
            "writing a Rerun recording needs rerun-sdk 0.41 (pip install 'rerun-sdk==0.41.*')"
        ) from exc
    return rr, rrb


def check_target(path: str | Path) -> None:
    """Fail early (before any simulation) if the recording cannot be written.

    Parameters
    ----------
    path : str or Path
        Where the recording will go; must end in ``.rrd``, in a writable folder.

    Raises
    ------
    ValueError
        Wrong suffix, a folder of that name, a folder that is not there and cannot be
        made (it is made when the recording is written, like ``--out``), a read-only
        folder, or rerun-sdk missing.
    """
    from .outputs import check_output_folder

    path = Path(path)
    if path.suffix != ".rrd":
        raise ValueError(f"Rerun recording must end in .rrd, got {str(path)!r}")
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():  # os.replace would only fail once the recording is made
        raise ValueError(f"cannot write Rerun recording {path}: it is a folder")
    if not folder.is_dir():
        check_output_folder(folder, f"cannot write Rerun recording {path}: its folder")
    elif not os.access(folder, os.W_OK):
        raise ValueError(f"cannot write Rerun recording {path}: folder {folder} is not writable")
    _rerun()


def series_colour(run: int, motor: int | None = None) -> list[int]:
    """The colour of a run's series: its base colour, or that of one of its motors.

    Parameters
    ----------
    run : int
        Position of the run in the recording (0-based); the palette repeats after ten.
    motor : int, optional
        1, 2 or 3 for a motor's shade; None for the run's base colour.

    Returns
    -------
    list of int
        RGB, 0-255.
    """
    base = np.array(RUN_COLOURS[run % len(RUN_COLOURS)], dtype=float)
    t = 0.0 if motor is None else MOTOR_SHADES[motor - 1]
    shade = base * (1.0 + t) if t < 0 else base + (255.0 - base) * t
    return [round(float(c)) for c in shade]


def camera_pose() -> tuple[np.ndarray, np.ndarray]:
    """Where the 3D views' eye is and what it looks at: the scene's `CAMERA`.

    The eye is the camera's position; it looks along the camera's axis (MuJoCo cameras
    look along their −z) at the point of that axis nearest the scene's centre
    (``<statistic center>``), about which the viewer orbits.

    Returns
    -------
    position, look_target : ndarray, shape (3,)
        World coordinates (m).
    """
    from ..physics.model import load_model

    scene = load_model(scene=True)
    cam = scene.cam(CAMERA)
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, cam.quat)
    forward = -rot.reshape(3, 3)[:, 2]
    position = np.array(cam.pos, dtype=float)
    target = position + forward * float(np.dot(scene.stat.center - position, forward))
    return position, target


def _xyzw(wxyz: np.ndarray) -> np.ndarray:
    return np.concatenate([wxyz[..., 1:], wxyz[..., :1]], axis=-1)


def _geom_colour(model: mujoco.MjModel, g: int) -> np.ndarray:
    mat = int(model.geom_matid[g])
    rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
    return (np.clip(rgba, 0, 1) * 255).astype(np.uint8)


def _geom_archetype(rr, model: mujoco.MjModel, g: int):
    kind, size, colour = int(model.geom_type[g]), model.geom_size[g], _geom_colour(model, g)
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        # MuJoCo: centred, half-length size[1] along z; Rerun: from the origin along +z.
        return rr.Capsules3D(
            lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]], colors=[colour]
        )
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[colour])
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=[colour])
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[colour])
    return None  # planes and meshes are not drawn


def _log_mechanism(rr, rec, root: str, result, model, times) -> None:
    data = mujoco.MjData(model)
    rows = result.qpos[::POSE_STRIDE]
    nbody = model.nbody
    xpos = np.empty((rows.shape[0], nbody, 3))
    xquat = np.empty((rows.shape[0], nbody, 4))
    for k, q in enumerate(rows):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        xpos[k], xquat[k] = data.xpos, data.xquat
    index = [rr.TimeColumn("sim_time", duration=times[::POSE_STRIDE])]
    for b in range(1, nbody):
        name = model.body(b).name or f"body{b}"
        path = f"{root}/world/{name}"
        if model.body_weldid[b] == 0:  # welded to the world: one static pose
            rec.log(
                path,
                rr.Transform3D(translation=xpos[0, b], quaternion=_xyzw(xquat[0, b])),
                static=True,
            )
        else:
            rec.send_columns(
                path,
                indexes=index,
                columns=rr.Transform3D.columns(
                    translation=xpos[:, b], quaternion=_xyzw(xquat[:, b])
                ),
            )
        for g in range(model.body_geomadr[b], model.body_geomadr[b] + model.body_geomnum[b]):
            shape = _geom_archetype(rr, model, g)
            if shape is None:
                continue
            gpath = f"{path}/{model.geom(g).name or f'geom{g}'}"
            rec.log(
                gpath,
                rr.Transform3D(translation=model.geom_pos[g], quaternion=_xyzw(model.geom_quat[g])),
                static=True,
            )
            rec.log(gpath, shape, static=True)


def _log_series(rr, rec, path: str, values: np.ndarray, name: str, colour, index) -> None:
    rec.log(path, rr.SeriesLines(names=[name], colors=[colour]), static=True)
    rec.send_columns(path, indexes=index, columns=rr.Scalars.columns(scalars=values))


def _log_run(rr, rec, record, position: int, models: dict) -> None:
    r = record.result
    name = record.config.name
    root = f"/{name}"
    times = r.t
    if r.qpos is not None:
        key = (r.params, r.variant, r.motor)
        if key not in models:
            from ..physics.model import load_model

            models[key] = load_model(r.params, variant=r.variant, motor=r.motor, scene=False)
        _log_mechanism(rr, rec, root, r, models[key], times)
        rec.log(
            f"{root}/world/desired_path",
            rr.LineStrips3D([r.platform_des[::POSE_STRIDE]], colors=[[20, 20, 20]], radii=[0.001]),
            static=True,
        )
        rec.log(
            f"{root}/world/actual_path",
            rr.LineStrips3D([r.platform[::POSE_STRIDE]], colors=[[220, 40, 40]], radii=[0.001]),
            static=True,
        )
    index = [rr.TimeColumn("sim_time", duration=times)]
    values = {
        "theta_des": r.theta_des,
        "theta": r.theta,
        "torque_des": r.torque_des,
        "torque": r.torque,
        "torque_error": r.torque_des - r.torque,
        "angle_error": r.theta_des - r.theta,
        "voltage": r.voltage,
        "current": r.current,
    }
    for quantity, series in values.items():
        for j in (1, 2, 3):
            colour = series_colour(position, j)
            path = f"{root}/series/{quantity}/motor{j}"
            _log_series(rr, rec, path, series[:, j - 1], f"{name} motor {j}", colour, index)
    colour = series_colour(position)
    error_mm = 1e3 * np.linalg.norm(r.platform - r.platform_des, axis=1)
    _log_series(rr, rec, f"{root}/series/platform_error", error_mm, name, colour, index)
    closure_um = 1e6 * np.asarray(r.closure_violation)
    _log_series(rr, rec, f"{root}/series/closure_violation", closure_um, name, colour, index)


def _motor_plots(rrb, names: Sequence[str], motor: int) -> list:
    """One plot per quantity with this motor's series of every run, legends hidden.

    A legend would cover a small plot as soon as it holds more than a few runs; the key
    to the colours is the loop-closure plot beside the tabs (`_key_plot`).
    """
    return [
        rrb.TimeSeriesView(
            name=f"{label} ({unit})",
            origin="/",
            contents=[f"/{n}/series/{quantity}/motor{motor}" for n in names],
            plot_legend=rrb.PlotLegend(visible=False),
        )
        for quantity, (label, unit) in SERIES.items()
    ]


def _key_plot(rrb, names: Sequence[str]):
    """The platform error of every run (what the suite scores): one series per run, with
    the legend."""
    return rrb.TimeSeriesView(
        name="platform error |p − p_d| (mm)",
        origin="/",
        contents=[f"/{n}/series/platform_error" for n in names],
        plot_legend=rrb.PlotLegend(corner="RightTop", visible=True),
    )


def _closure_plot(rrb, names: Sequence[str]):
    """The loop-closure violation of every run (µm), legend hidden (the key has it)."""
    return rrb.TimeSeriesView(
        name="loop-closure violation (µm)",
        origin="/",
        contents=[f"/{n}/series/closure_violation" for n in names],
        plot_legend=rrb.PlotLegend(visible=False),
    )


def _views_3d(rrb, mechanisms: Sequence[str]) -> list:
    """One 3D view per run with a mechanism, all through the same `CAMERA`."""
    position, target = camera_pose()
    eye = rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital, position=position, look_target=target, eye_up=[0, 0, 1]
    )
    return [
        rrb.Spatial3DView(origin=f"/{n}/world", name=f"{n} ({CAMERA} camera)", eye_controls=eye)
        for n in mechanisms
    ]


def blueprint(rrb, names: Sequence[str], mechanisms: Sequence[str]):
    """The default layout: 3D views on top; below, plots (a tab per motor) and the key."""
    tabs = rrb.Tabs(
        *[
            rrb.Grid(*_motor_plots(rrb, names, motor), grid_columns=4, name=f"motor {motor}")
            for motor in (1, 2, 3)
        ],
        rrb.Grid(_closure_plot(rrb, names), name="loop closures"),
        active_tab=0,
    )
    plots = rrb.Horizontal(tabs, _key_plot(rrb, names), column_shares=[3, 1])
    if not mechanisms:
        return rrb.Blueprint(plots, collapse_panels=True)
    layout = rrb.Vertical(
        rrb.Horizontal(*_views_3d(rrb, mechanisms)), plots, row_shares=[0.45, 0.55]
    )
    return rrb.Blueprint(layout, collapse_panels=True)


def record_runs(records, path: str | Path) -> Path:
    """Write one recording with every successful run; optionally open the viewer.

    Parameters
    ----------
    records : sequence of RunRecord
        Runs from `maryland_mj.bench.runs.run_all`; failed runs are left out.
    path : str or Path
        The ``.rrd`` file to write (atomically); `viewing.view` opens it (the recording
        layer does not import the viewing one: data flows one way).

    Returns
    -------
    Path
        The recording written.

    Raises
    ------
    ValueError
        No successful run, an unwritable target, or the write failed (nothing is left).
    """
    rr, rrb = _rerun()
    path = Path(path)
    check_target(path)
    ok = [r for r in records if r.status == "ok"]
    if not ok:
        raise ValueError("no successful run to record")
    names = [r.config.name for r in ok]
    mechanisms = [r.config.name for r in ok if r.result.qpos is not None]
    path.parent.mkdir(parents=True, exist_ok=True)  # e.g. inside the --out to be made

    def write(tmp: str) -> None:
        rec = rr.RecordingStream("maryland_mj", recording_id=f"maryland_mj:{'+'.join(names)}")
        rec.save(tmp, default_blueprint=blueprint(rrb, names, mechanisms))
        models: dict = {}
        for position, record in enumerate(ok):
            _log_run(rr, rec, record, position, models)
        rec.flush()
        rec.disconnect()

    try:
        atomic_save(path, write)
    except Exception as exc:
        raise ValueError(f"writing Rerun recording {path} failed: {exc}") from exc
    return path


def check_recording(path: str | Path) -> Path:
    """A readable Rerun recording, or a one-line error naming what is wrong with it.

    Parameters
    ----------
    path : str or Path
        The ``.rrd`` file.

    Returns
    -------
    Path
        The same path.

    Raises
    ------
    ValueError
        Missing, not a file, unreadable, not a Rerun recording, or holding no recording.
    """
    from rerun.chunk import RrdReader

    path = Path(path)
    if not path.exists():
        raise ValueError(f"recording {path} not found")
    if not path.is_file():
        raise ValueError(f"recording {path} is not a file")
    if not os.access(path, os.R_OK):
        raise ValueError(f"recording {path} is not readable")
    try:
        with warnings.catch_warnings():  # a file without footer: the error below says it
            warnings.simplefilter("ignore")
            found = RrdReader(str(path)).recordings()
    except (RuntimeError, OSError, ValueError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"{path} is not a readable Rerun recording: {reason}") from exc
    if not found:
        raise ValueError(f"{path} holds no Rerun recording (only a blueprint?)")
    return path
