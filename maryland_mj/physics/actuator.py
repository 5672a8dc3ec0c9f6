"""The PMDC motor (paper eqs. 17–19, docs/model.md §5) as a MuJoCo actuator.

Three realisations of the same equations

    La di/dt = V − Ra i − Kv ω,    Jm dω/dt = Kt i − Bm ω − τ_load,    Tm = Kt i

- motor="python" (default): a `<general>` actuator with dyntype "user". Its activation
  is the armature current i (A); di/dt comes from an `mjcb_act_dyn` callback written in
  Python here (`current_slope`) and compiled by numba into a C function, so MuJoCo calls
  it with no Python interpreter in the physics step; the force is Kt·i (gain Kt, no
  bias); the control is the voltage V, clipped to ±V_max. Rotor inertia Jm and damping
  Bm are the input joint's armature and damping.
- motor="python_interpreted": the same model and the same `current_slope`, run by the
  interpreter in every physics step (≈ 7–11 µs per step on the 2-core machine of
  benchmarks/closed_loop_rate.py, a step itself being ≈ 12–20 µs): for editing the
  motor model in Python. The two give bit-identical currents.
- motor="native": MuJoCo's own `<dcmotor>` with the same R, K, L and ctrlrange, an
  independent implementation to cross-check the Python one.

Under MuJoCo's RK4 integrator the activation is one more state of the Runge-Kutta
stages (mj_RungeKutta evaluates act_dot at each stage and advances act by h·Σ b_j
act_dot_j): the python motor then returns the true di/dt (slope Ra/La, `motor_slope`)
and computes its torque from the stage's own current (actearly off), so (q, q̇, i) are
integrated together to 4th order. The native ``<dcmotor>`` applies its exact-filter
update to the RK4 slope, which is first order under RK4 (and less accurate than under
implicitfast): `check_actuator_integrator` refuses that pair.

The callback machinery that runs `current_slope` inside MuJoCo (process-global hooks, the
compiled callback, a batch's table of models) is `motor_callbacks`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from .params import MotorParams

__all__ = [
    "ACTUATORS",
    "CALLBACK_MOTORS",
    "add_motors",
    "check_actuator_integrator",
    "current_slope",
    "holding_controls",
    "motor_kind",
    "motor_slope",
    "rotor_model",
]

ACTUATORS = {
    "python": "DC motor, current from the Python mjcb_act_dyn callback compiled by numba (default)",
    "python_interpreted": "the same DC motor callback run by the Python interpreter (to edit it)",
    "native": "MuJoCo's native <dcmotor> actuator with the same constants (cross-check)",
    "torque": "plain torque actuator: ctrl is the joint torque (N·m); no motor electrics",
}

CALLBACK_MOTORS = {"python": True, "python_interpreted": False}
"""The motors realised by `current_slope` in an mjcb_act_dyn callback: compiled or not."""


def add_motors(mjspec: mujoco.MjSpec, motor: MotorParams, kind: str) -> None:
    """Make the MjSpec's actuators (one per input joint) motors of `kind` with `motor`'s constants.

    "torque" keeps a torque actuator, limited to the stall torque Kt·V_max/Ra (N·m).
    The python motors follow the mjspec's integrator (``mjspec.option.integrator``, set it
    first): actearly with Euler-type integrators, not with RK4 (module docstring).

    Raises
    ------
    ValueError
        Unknown `kind`, or one that `check_actuator_integrator` refuses.
    """
    if kind not in ACTUATORS:
        raise ValueError(f"unknown motor {kind!r}; choose one of {sorted(ACTUATORS)}")
    check_actuator_integrator(kind, mjspec.option.integrator)
    rk4 = mjspec.option.integrator == mujoco.mjtIntegrator.mjINT_RK4
    for act in mjspec.actuators:
        _configure(act, motor, kind, rk4)


def check_actuator_integrator(kind: str, integrator: mujoco.mjtIntegrator) -> None:
    """Raise ValueError for a motor that cannot be integrated consistently by `integrator`.

    MuJoCo's ``<dcmotor>`` (kind "native") under RK4: its exact-filter current update
    multiplies RK4's slope by τe(1 − e^(−h/τe))/h, a first-order error (module docstring).
    """
    if kind == "native" and integrator == mujoco.mjtIntegrator.mjINT_RK4:
        raise ValueError(
            "motor 'native' (MuJoCo's <dcmotor>) is not integrated consistently by RK4 "
            "(its exact-filter current update is first order there); use motor 'python'"
        )


def _configure(act: mujoco.MjsActuator, motor: MotorParams, kind: str, rk4: bool) -> None:
    if kind == "torque":
        act.ctrllimited = True
        act.ctrlrange = [-motor.stall_torque, motor.stall_torque]
        return
    if kind in CALLBACK_MOTORS:
        act.dyntype = mujoco.mjtDyn.mjDYN_USER
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.biastype = mujoco.mjtBias.mjBIAS_NONE
        act.gainprm = [motor.kt] + [0.0] * 9
        act.biasprm = [0.0] * 10
        act.dynprm = [0.0] * 10
        act.actdim = 1
        # Torque from the current at the end of the step, as MuJoCo's <dcmotor> does:
        # the same time discretisation, so the two realisations can be compared. Not
        # under RK4: there each stage's torque is Kt times that stage's own current.
        act.actearly = not rk4
    else:
        act.set_to_dcmotor(
            motorconst=[motor.kt, motor.kv], resistance=motor.ra, inductance=[motor.la, 0.0]
        )
    act.ctrllimited = True
    act.ctrlrange = [-motor.v_max, motor.v_max]


def holding_controls(
    motor: MotorParams, kind: str, torque: np.ndarray
) -> tuple[np.ndarray, np.ndarray | None]:
    """Controls (and activations) that hold a joint torque at rest.

    Parameters
    ----------
    motor : MotorParams
    kind : str
        One of `ACTUATORS`.
    torque : ndarray, shape (nu,)
        Motor torque to hold (N·m).

    Returns
    -------
    ctrl : ndarray
        The torque itself (N·m) for "torque"; the steady voltage Ra·τ/Kt (V) for the
        DC motors (at rest there is no back-EMF).
    act : ndarray or None
        The steady current τ/Kt (A) for the DC motors, None for "torque".
    """
    torque = np.asarray(torque, dtype=float)
    if kind == "torque":
        return torque, None
    current = torque / motor.kt
    return motor.ra * current, current


def motor_kind(model: mujoco.MjModel) -> str:
    """Which motor realisation a model's actuators use ("python", "native" or "torque").

    "python" and "python_interpreted" build the same model (they differ in how the
    callback runs), so both read as "python".
    """
    dyn = int(model.actuator_dyntype[0])
    if dyn == mujoco.mjtDyn.mjDYN_USER:
        return "python"
    if dyn == mujoco.mjtDyn.mjDYN_DCMOTOR:
        return "native"
    return "torque"


def current_slope(
    volt: float, current: float, speed: float, ra: float, kv: float, v_max: float, slope: float
) -> float:
    """di/dt of eq. (17) as MuJoCo's activation update needs it: slope·(i_ss − i).

    With Euler-type integrators MuJoCo advances user activations as i += h·di/dt.
    Returning the mean slope of the exact solution of eq. (17) over one step (V and ω
    held) makes that update exact: i(t+h) = i_ss + (i − i_ss) e^(−h/τe), τe = La/Ra,
    i_ss = (V − Kv ω)/Ra. Plain Euler would err by h/(2τe) ≈ 4 % per step in the
    electrical transient (h = 0.5 ms). Under RK4 the slope is Ra/La: the true
    derivative, evaluated at every stage (`motor_slope`).

    Parameters
    ----------
    volt : float
        Commanded voltage (V), clipped here to ±v_max.
    current : float
        Armature current i (A).
    speed : float
        Rotor speed ω (rad/s).
    ra, kv, v_max : float
        Resistance (Ω), back-EMF constant (V·s/rad), supply limit (V).
    slope : float
        (1 − e^(−h Ra/La))/h, or Ra/La under RK4 (1/s), from `motor_slope`.

    Returns
    -------
    float
        di/dt (A/s).
    """
    volt = v_max if volt > v_max else (-v_max if volt < -v_max else volt)
    return ((volt - kv * speed) / ra - current) * slope


def motor_slope(model: mujoco.MjModel, motor: MotorParams) -> float:
    """The `slope` of `current_slope` for `model`'s integrator and timestep (1/s).

    (1 − e^(−h Ra/La))/h for Euler, implicit and implicitfast (one activation update
    per step, made exact); Ra/La for RK4 (the derivative itself, at every stage).

    Raises
    ------
    ValueError
        RK4 with actearly actuators: each stage's torque would use a current predicted
        one whole step ahead, a first-order error (build the model with RK4 set before
        `add_motors`).
    """
    if model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:
        if model.actuator_actearly.any():
            raise ValueError(
                "python motor under RK4 needs actearly off (set the integrator before "
                "add_motors, as load_model(integrator='RK4') does)"
            )
        return motor.ra / motor.la
    h = model.opt.timestep
    return -np.expm1(-h * motor.ra / motor.la) / h


def rotor_model(
    motor: MotorParams | None = None,
    kind: str = "python",
    timestep: float = 5e-4,
    integrator: mujoco.mjtIntegrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
):
    """A single free rotor (inertia Jm, damping Bm, no load) driven by one motor.

    For testing the motor against closed forms and eq. (22) without the mechanism.

    Parameters
    ----------
    motor : MotorParams, optional
        Default `MotorParams()`.
    kind : str
        One of `ACTUATORS`.
    timestep : float
        Physics step (s).
    integrator : mujoco.mjtIntegrator
        MuJoCo's integrator (default implicitfast, as the manipulator's).

    Returns
    -------
    mujoco.MjModel

    Raises
    ------
    ValueError
        A motor that `check_actuator_integrator` refuses.
    """
    motor = MotorParams() if motor is None else motor
    check_actuator_integrator(kind, integrator)
    mjspec = mujoco.MjSpec()
    mjspec.option.timestep = timestep
    mjspec.option.integrator = integrator
    mjspec.option.gravity = [0.0, 0.0, 0.0]
    body = mjspec.worldbody.add_body(name="rotor")
    body.mass, body.inertia = 1e-9, [1e-12, 1e-12, 1e-12]
    joint = body.add_joint(name="rotor", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
    joint.armature = motor.jm
    joint.damping = [motor.bm, 0.0, 0.0]
    act = mjspec.add_actuator(name="motor", target="rotor", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    _configure(act, motor, kind, integrator == mujoco.mjtIntegrator.mjINT_RK4)
    return mjspec.compile()
