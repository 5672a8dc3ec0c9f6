"""The plants a closed loop drives, behind one written interface (`Plant`).

- `MujocoPlant`: the coupled mechanism in MuJoCo (loop closures, full dynamics), motors
  as the Python callback ("python") or MuJoCo's ``<dcmotor>`` ("native");
- `DecoupledPlant`: the paper's independent-joint model — each motor alone (Jm, Bm,
  eq. 17) with the oracle's load torque along the *desired* motion as an exogenous
  input, integrated exactly (zero-order hold) at dt.

`mujoco_messages` is the one place MuJoCo's process-global warning hook is set.
"""

from __future__ import annotations

import contextlib
from typing import Protocol

import mujoco
import numpy as np
from numpy.typing import NDArray

from ..physics.actuator import CALLBACK_MOTORS
from ..physics.disturbances import DisturbanceSchedule
from ..physics.dynamics import inverse_dynamics
from ..physics.kinematics import forward
from ..physics.layout import joint_layout, state_from_platform
from ..physics.model import load_model
from ..physics.motor_callbacks import python_motor_callbacks
from ..physics.params import Params
from ..physics.trajectories import Trajectory
from .references import Reference
from .result import SimulationDiverged
from .settings import RunSettings

__all__ = [
    "CHECK_EVERY",
    "CLOSURE_LIMIT_M",
    "DecoupledPlant",
    "MujocoPlant",
    "Plant",
    "mujoco_messages",
]

CLOSURE_LIMIT_M = 1e-3
"""A loop-closure violation beyond this means the mechanism came apart: divergence."""

CHECK_EVERY = 100
"""Control periods between two divergence checks of the MuJoCo state."""

_BAD_WARNINGS = {
    mujoco.mjtWarning.mjWARN_BADQACC: "bad acceleration (NaN/inf or huge qacc)",
    mujoco.mjtWarning.mjWARN_BADQPOS: "bad qpos (NaN/inf or huge)",
    mujoco.mjtWarning.mjWARN_BADQVEL: "bad qvel (NaN/inf or huge)",
    mujoco.mjtWarning.mjWARN_BADCTRL: "bad ctrl (NaN/inf)",
}


class mujoco_messages:
    """Collect MuJoCo's warnings in a list (a new one, or `messages`), not on stdout and
    in MUJOCO_LOG.TXT: ``with mujoco_messages() as messages: ...``.

    MuJoCo's warning hook is process-global: the previous one is restored on exit. A
    class, not a generator: an environment enters it once per step (0.4 µs against
    2.3 µs measured).
    """

    __slots__ = ("messages", "previous")

    def __init__(self, messages: list[str] | None = None) -> None:
        self.messages = [] if messages is None else messages

    def __enter__(self) -> list[str]:
        self.previous = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(self.messages.append)
        return self.messages

    def __exit__(self, *exc) -> None:
        mujoco.set_mju_user_warning(self.previous)


class Plant(Protocol):
    """What the closed loop asks of a plant; the physics that advances it is the loop's
    (`lockstep`'s physics seam: `PhysicsBatch`, `StepPhysics`, `DecoupledPhysics`).

    The plant holds the run's logs, which the loop fills sample by sample: `qpos_log`,
    `qvel_log` (the state, or θ and θ̇ for the decoupled plant), `current` (A) and
    `residual` (the loop closures', m); the loop may replace them with views of its own
    arrays. `check` raises `SimulationDiverged` at the first bad sample up to k;
    `series` gives the logs as `SimulationResult` fields.
    """

    row: int | None
    """The row of the physics that steps this plant; None before one has it."""
    n_sub: int
    """Physics steps per control period."""
    remeasure: bool
    """Whether the residual is measured at the state reached (RK4), not one substep behind."""
    nres: int
    """Loop-closure residual values per sample (0: no closures)."""
    disturbances: DisturbanceSchedule | None
    """What the loop applies to the plant per period (None: nothing)."""
    input_columns: tuple[slice | NDArray, slice | NDArray]
    """Where θ sits in `qpos_log` and θ̇ in `qvel_log`."""

    def running(self) -> contextlib.AbstractContextManager:
        """What must be installed while the plant steps (a motor callback), or nothing."""

    def current_at(self, k: int) -> NDArray:
        """The motor currents logged at sample k (A)."""

    def platform_at(self, k: int) -> NDArray:
        """The platform's position logged at sample k (m); NaN where it has none."""

    def check(self, k: int) -> None:
        """Raise `SimulationDiverged` at the first bad sample up to k."""

    def series(self) -> dict[str, NDArray]:
        """The run's logs, by `SimulationResult` field name."""


def closure_sites(model: mujoco.MjModel) -> tuple[NDArray, NDArray]:
    """The two sites of every loop closure (site ids, in equality order).

    A site <connect>'s residual is site1 − site2 (m), the subtraction MuJoCo's constraint
    row does (its efc_pos), so the residual can be read from the sites' positions, which
    the kinematics alone computes and a batch can bind (it cannot bind efc_pos).

    Raises
    ------
    ValueError
        A loop closure that is not a site <connect>.
    """
    connects = (model.eq_type == mujoco.mjtEq.mjEQ_CONNECT) & (
        model.eq_objtype == mujoco.mjtObj.mjOBJ_SITE
    )
    if not connects.all():
        raise ValueError("the loop closures must be site <connect>s")
    return model.eq_obj1id.astype(np.intp), model.eq_obj2id.astype(np.intp)


def _as_slice(index: NDArray) -> slice | NDArray:
    """`index` as a slice when evenly spaced (a view instead of a copy), else itself."""
    index = np.asarray(index)
    steps = np.diff(index)
    if index.size and (steps.size == 0 or (steps[0] > 0 and (steps == steps[0]).all())):
        step = int(steps[0]) if steps.size else 1
        return slice(int(index[0]), int(index[-1]) + 1, step)
    return index


class MujocoPlant:
    """The coupled mechanism: MuJoCo steps, logs of qpos, qvel, current and closure residual."""

    def __init__(
        self,
        settings: RunSettings,
        ref: Reference,
        disturbances: DisturbanceSchedule | None = None,
    ):
        params, motor, integrator = settings.params, settings.motor, settings.integrator
        self.params, self.t, self.motor = params, ref.t, motor
        self.n_sub = settings.steps_per_period
        self.model = load_model(
            params,
            variant=settings.variant,
            motor=motor,
            timestep=settings.dt,
            integrator=integrator,
            solver=settings.solver,
        )
        # After an RK4 step MuJoCo's efc_pos belongs to the last Runge-Kutta stage, not to
        # the state reached: the residual is recomputed at the logged state then. Decided
        # here, from the integrator as resolved, and read by whoever steps this plant (a
        # batch), so that no caller decides it again from an unresolved argument.
        self.remeasure = integrator == "RK4"
        self.disturbances = disturbances
        if disturbances is not None:
            self._platform = joint_layout(self.model).platform_body
            self._mass0 = float(self.model.body_mass[self._platform])
            self._inertia0 = self.model.body_inertia[self._platform].copy()
        # A diverging run must be reported, not silently reset to qpos0 by MuJoCo.
        self.model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
        self.data = mujoco.MjData(self.model)
        self.layout = joint_layout(self.model)
        qpos0, _, _ = state_from_platform(self.model, ref.p[0])
        self.data.qpos[:] = qpos0
        mujoco.mj_forward(self.model, self.data)
        n, model, data = ref.t.size, self.model, self.data
        self.nres = 3 * model.neq
        self.qpos_log = np.empty((n, model.nq))
        self.qvel_log = np.empty((n, model.nv))
        self.current = np.empty((n, 3))
        self.residual = np.empty((n, self.nres))
        self.checked = 0  # samples before this one have passed the divergence checks
        self._warnings = data.warning.number  # a view that never moves
        self._theta = _as_slice(self.layout.input_qpos)
        self._site1, self._site2 = closure_sites(model)
        self._sites = data.site_xpos  # a view that never moves
        self._hook = None
        self._omega = _as_slice(self.layout.input_dof)
        self.row = None  # stepped by itself until a batch `attach`es it
        self._residuals = self._times = None

    @property
    def input_columns(self) -> tuple[slice | NDArray, slice | NDArray]:
        """Where the input-link angles θ sit in qpos and their speeds θ̇ in qvel (slices
        where evenly spaced, so that indexing gives views)."""
        return self._theta, self._omega

    def running(self) -> contextlib.AbstractContextManager:
        """The Python motor's callback, installed for this run's MjData only (built once)."""
        if self.motor not in CALLBACK_MOTORS:
            return contextlib.nullcontext()
        if self._hook is None:
            compiled = CALLBACK_MOTORS[self.motor]
            self._hook = python_motor_callbacks(
                self.model, self.data, self.params.motor, compiled=compiled
            )
        return self._hook

    def closure_residual(self, out: NDArray | None = None) -> NDArray:
        """The loop closures' residuals (m), as MuJoCo's constraint rows have them: its
        efc_pos, of the last position stage (one substep behind the state after
        mj_step), or at the state reached where the plant re-measures (RK4): there the
        kinematics alone computes the sites and each <connect>'s residual is site1 −
        site2, the constraint row's own subtraction (`closure_sites`), at a third of
        mj_fwdPosition's cost and with its bits (harmless: mj_step recomputes every stage
        from the state). Written into `out` (shape (nres,)) where given."""
        if self._residuals is not None:  # in a batch: its row, measured after each step
            return self._residuals[self.row]
        out = np.empty(self.nres) if out is None else out
        if not self.remeasure:  # MuJoCo's own rows are current: a third of the cost
            # efc arrays live on MuJoCo's arena and move between steps: fetched each time.
            out[:] = self.data.efc_pos[: self.nres]
            return out
        mujoco.mj_kinematics(self.model, self.data)
        sites = self._sites  # `take`: a fifth of fancy indexing's cost on six rows
        first, second = sites.take(self._site1, axis=0), sites.take(self._site2, axis=0)
        np.subtract(first, second, out=out.reshape(-1, 3))
        return out

    def current_at(self, k: int) -> NDArray:
        """The motor currents logged at sample k (A)."""
        return self.current[k]

    def platform_at(self, k: int) -> NDArray:
        """The platform body's position at sample k (m): its free joint's, as `series`."""
        start = self.layout.platform_qpos
        return self.qpos_log[k, start : start + 3]

    def attach(self, rows: dict[str, NDArray], row: int) -> None:
        """Live in `row` of a batch (its bound arrays `rows`): its clock, warning counters
        and closure residual are that row's, and the plant's own MjData no longer moves."""
        self.row = row
        self._residuals = rows["residual"]
        self._times = rows["time"]
        self._warnings = rows["warning"][row, :, 1]  # (lastinfo, number) per warning

    def detach(self) -> None:
        """Drop the views into the batch's memory, so that the batch can go."""
        self._residuals = self._times = self._warnings = None

    def load_payload(self, k: int) -> None:
        """Put the payload that starts in period k on the platform (this run's MjModel)."""
        # Mass and inertia are read by every step (MuJoCo's composite inertia), so a
        # change acts from this period on; the disk's inertia scales with its mass.
        model = self.model
        mass = self._mass0 + self.disturbances.payload[k]
        model.body_mass[self._platform] = mass
        model.body_inertia[self._platform] = self._inertia0 * (mass / self._mass0)

    def check(self, k: int) -> None:
        """Raise SimulationDiverged at the first bad sample up to k (earlier ones passed)."""
        start, t = self.checked, self.t
        window = slice(start, k + 1)
        qpos, residual = self.qpos_log[window], self.residual[window]
        for code, what in _BAD_WARNINGS.items():
            if self._warnings[code] > 0:
                bad = ~np.isfinite(qpos).all(axis=1)
                when = t[start + int(np.argmax(bad))] if bad.any() else self.now()
                raise SimulationDiverged(float(when), f"MuJoCo warning: {what}")
        finite = np.isfinite(qpos).all(axis=1) & np.isfinite(residual).all(axis=1)
        if not finite.all():
            raise SimulationDiverged(
                float(t[start + int(np.argmin(finite))]), "state became NaN/inf"
            )
        worst = np.abs(residual).max(axis=1)
        if worst.max() > CLOSURE_LIMIT_M:
            first = int(np.argmax(worst > CLOSURE_LIMIT_M))
            raise SimulationDiverged(
                float(t[start + first]),
                f"loop-closure violation {worst[first]:.3g} m exceeds {CLOSURE_LIMIT_M} m "
                "(the constraint solver lost the mechanism)",
            )
        self.checked = k

    def now(self) -> float:
        """MuJoCo's time of the run (s)."""
        return self.data.time if self._times is None else float(self._times[self.row])

    def series(self) -> dict[str, NDArray]:
        layout = self.layout
        pose = self.qpos_log[:, layout.platform_qpos : layout.platform_qpos + 7]
        tilt = 2.0 * np.arcsin(np.clip(np.linalg.norm(pose[:, 4:7], axis=1), 0.0, 1.0))
        return {
            "qpos": self.qpos_log,
            "theta": self.qpos_log[:, layout.input_qpos],
            "omega": self.qvel_log[:, layout.input_dof],
            "current": self.current,
            "torque": self.params.motor.kt * self.current,
            "platform": pose[:, :3].copy(),
            "closure_violation": np.abs(self.residual).max(axis=1),
            "tilt": tilt,
        }


def _motor_discretisation(params: Params, dt: float) -> tuple[NDArray, NDArray]:
    """Exact ZOH matrices of x = (i, ω, θ), u = (V, τ_load): x⁺ = Ad x + Bd u (eq. 17)."""
    from scipy import signal  # here, not at import: scipy.signal takes seconds to import

    m = params.motor
    a = np.array(
        [
            [-m.ra / m.la, -m.kv / m.la, 0.0],
            [m.kt / m.jm, -m.bm / m.jm, 0.0],
            [0.0, 1.0, 0.0],
        ]
    )
    b = np.array([[1.0 / m.la, 0.0], [0.0, -1.0 / m.jm], [0.0, 0.0]])
    ad, bd, _, _, _ = signal.cont2discrete((a, b, np.eye(3), np.zeros((3, 2))), dt, method="zoh")
    return ad, bd


class DecoupledPlant:
    """Each motor alone, driven by the oracle's load along the desired motion (exact ZOH)."""

    def __init__(
        self,
        settings: RunSettings,
        ref: Reference,
        traj: Trajectory,
        disturbances: DisturbanceSchedule | None = None,
    ):
        # The load is the oracle along the desired motion, so this plant needs the
        # trajectory itself (at every physics step), not only its samples in `ref`.
        self.params = params = settings.params
        n_sub, dt = settings.steps_per_period, settings.dt
        ad, bd = _motor_discretisation(params, dt)
        n = ref.t.size
        # One control period at once: x_{k+1} = Φ x_k + Γ V_k + w_k, with Φ = Ad^n, Γ the
        # voltage column summed over the n steps, and w_k the load torque's effect — the
        # load (the oracle along the *desired* motion, at every physics step) is
        # exogenous, so all w_k are computed before the loop.
        powers = [np.linalg.matrix_power(ad, j) for j in range(n_sub + 1)]
        self.phit = powers[n_sub].T
        self.gamma_v = sum(powers[n_sub - 1 - j] @ bd[:, 0] for j in range(n_sub))
        gamma_tau = np.stack([powers[n_sub - 1 - j] @ bd[:, 1] for j in range(n_sub)])
        fine = np.arange((n - 1) * n_sub + 1) * dt
        p, v, a = traj(fine)
        load = inverse_dynamics(p, v, a, params)[:-1].reshape(n - 1, n_sub, 3)
        self.w = np.einsum("kjl,js->kls", load, gamma_tau)  # (period, joint, state)
        if disturbances is not None:  # a load torque on the shaft: minus the load, held
            self.w -= np.einsum("kl,s->kls", disturbances.motor_torque, gamma_tau.sum(axis=0))
        self.x = np.zeros((3, 3))  # rows: joints; columns: i, ω, θ
        self.x[:, 2] = ref.theta[0]
        self._spare, self._drive = np.empty((3, 3)), np.empty((3, 3))  # no allocation per step
        self.t = ref.t
        # The logs of every sample, as the MuJoCo plant's: θ, θ̇ and the current.
        self.qpos_log, self.qvel_log, self.current = (np.empty((n, 3)) for _ in range(3))
        self.residual = np.empty((n, 0))  # no loop closures
        self.nres, self.remeasure, self.n_sub = 0, False, n_sub
        # The load torques of its disturbances are in `w`: nothing for a loop to apply.
        self.disturbances = None
        self.row = None  # stepped by itself until a batch `attach`es it
        self.volt = np.zeros(3)

    input_columns = (slice(None), slice(None))
    """Where θ and θ̇ sit in `qpos_log` and `qvel_log`: they are all of them."""

    def running(self) -> contextlib.AbstractContextManager:
        return contextlib.nullcontext()

    def current_at(self, k: int) -> NDArray:
        """The motor currents logged at sample k (A)."""
        return self.current[k]

    def platform_at(self, k: int) -> NDArray:
        """The platform's position at sample k by the forward kinematics of its input
        angles (m), as `series`; NaN where they have no pose."""
        return forward(self.qpos_log[k : k + 1], self.params, invalid="nan")[0]

    def attach(self, x: NDArray, volt: NDArray) -> None:
        """Live in a row of a batch: `x` (3, 3) and `volt` (3,) are that row's state and
        voltage, in place of the plant's own (copied in first)."""
        x[:] = self.x
        volt[:] = self.volt
        self.x, self.volt, self.row = x, volt, 0

    def step(self, k: int) -> None:
        """Period k, exactly: x Φ + V Γ + w, in place (a batch's row may be a view)."""
        # Summed in that order (as one expression would).
        x = np.dot(self.x, self.phit, self._spare)
        x += np.multiply(self.volt[:, None], self.gamma_v, self._drive)
        x += self.w[k]
        self.x[:] = x

    def check(self, k: int) -> None:
        finite = np.isfinite(self.qpos_log[: k + 1]).all(axis=1)
        if not finite.all():
            first = int(np.argmin(finite))
            raise SimulationDiverged(float(self.t[first]), "state became NaN/inf")

    def series(self) -> dict[str, NDArray]:
        n = self.t.size
        theta, omega, current = self.qpos_log, self.qvel_log, self.current
        return {
            "theta": theta,
            "omega": omega,
            "current": current,
            "torque": self.params.motor.kt * current,
            "platform": forward(theta, self.params, invalid="nan"),
            "closure_violation": np.zeros(n),
            "tilt": np.zeros(n),
        }
