"""The DC-motor callback of the python motor inside MuJoCo (docs/model.md §5): how
`actuator.current_slope` runs as MuJoCo's `mjcb_act_dyn`, compiled or interpreted, for one
run or for many stepped together.

MuJoCo callbacks are process-global: `python_motor_callbacks` installs the callback
for one (model, data) pair and restores whatever was there before on exit, also
when the body raises. The compiled callback is built once per process, on its first
use: importing numba (≈ 0.2 s) and compiling (≈ 0.5 s) the first time after this file
changes, loading from numba's on-disk cache (≈ 0.3 s) afterwards. It reads the control,
current and joint speed of its MjData through their addresses, kept in one
process-global block. For many MjData stepped together on MuJoCo's threads
(`batch_motor_callbacks`), the block points at a table of the runs' models instead: the
callback finds its run's motor constants by the MjModel it is given, and reads the
control, current and speed from the MjData it is given, so it keeps no state of its
own between calls and any thread may run it.
"""

from __future__ import annotations

import ctypes
import functools
from collections.abc import Callable, Sequence

import mujoco
import numpy as np

from .actuator import current_slope, motor_slope
from .params import MotorParams

__all__ = [
    "BatchMotorHook",
    "MotorHook",
    "batch_motor_callbacks",
    "load_compiled_motor",
    "python_motor_callbacks",
]


class MotorHook:
    """The DC-motor `mjcb_act_dyn` for one (model, data), installed by ``with``.

    Built once per run (the callback's data block and the model's dofs are computed
    here), installed and restored cheaply each time the block is entered: an
    environment steps its run inside one of these per step, so several runs can take
    turns in one process. See `python_motor_callbacks`.
    """

    def __init__(
        self, model: mujoco.MjModel, data: mujoco.MjData, motor: MotorParams, compiled: bool
    ) -> None:
        if model.na != model.nu:
            raise ValueError("python motor needs one activation (the current) per actuator")
        dof = _actuated_dofs(model)
        slope = motor_slope(model, motor)
        self.compiled = compiled
        if compiled:
            self.callback, self.block = _compiled_callback()
            self.own = np.zeros_like(self.block)
            _serve(self.own, data, dof, motor, slope)
        else:
            self.callback = _interpreted_callback(data, dof, motor, slope)
        self._stack: list[tuple] = []

    def __enter__(self) -> MotorHook:
        saved = self.block.copy() if self.compiled else None  # an enclosing run's data
        if self.compiled:
            self.block[:] = self.own
        self._stack.append((mujoco.get_mjcb_act_dyn(), saved))
        mujoco.set_mjcb_act_dyn(self.callback)
        return self

    def __exit__(self, *exc) -> None:
        _leave(self._stack, self.block if self.compiled else None, exc[0], "a different MjData")


def _leave(stack: list, block: np.ndarray | None, error: type | None, foreign: str) -> None:
    """Leave a callback block: the previous callback back, the compiled one's block back
    to the enclosing run's; RuntimeError if it refused a call inside (and nothing else
    went wrong there)."""
    previous, saved = stack.pop()
    mujoco.set_mjcb_act_dyn(previous)
    if block is None:  # the interpreted callback raised from the call itself
        return
    refused = int(block[_REFUSED])
    block[:] = saved
    if refused and error is None:
        raise RuntimeError(
            f"python DC-motor callback called {refused} times for {foreign} inside the "
            "block; it returned NaN for its current"
        )


def python_motor_callbacks(
    model: mujoco.MjModel, data: mujoco.MjData, motor: MotorParams, *, compiled: bool = True
) -> MotorHook:
    """Install the DC-motor `mjcb_act_dyn` (`current_slope`, eq. 17) for (model, data).

    Use it as ``with python_motor_callbacks(model, data, motor): ...``. Inside the
    block, mj_step on this pair integrates di/dt = (V − Ra i − Kv ω)/La. The previous
    callback is restored on exit, whatever happens. The callback refuses any other
    MjData stepped inside the block: the interpreted one raises RuntimeError from that
    mj_step; the compiled one cannot raise from C, so it returns NaN for that MjData's
    di/dt, never a current computed from the served MjData (what MuJoCo does next with
    the NaN is the engine's: 4.0 warns of a bad acceleration and resets that MjData, 4.1
    carries the NaN in its current), and the block raises RuntimeError on exit.

    Parameters
    ----------
    model : mujoco.MjModel
        A model built with ``motor="python"`` (or "python_interpreted").
    data : mujoco.MjData
        The one MjData the callback serves.
    motor : MotorParams
        The motor constants (Ra, La, Kv, V_max are read).
    compiled : bool
        The numba-compiled callback (motor="python"); False for the interpreted one.

    Returns
    -------
    MotorHook
        A context manager; it can be entered again and again.

    Raises
    ------
    ValueError
        The model has not one activation per actuator.
    RuntimeError
        On exit, when the compiled callback refused a foreign MjData inside the block.
    """
    return MotorHook(model, data, motor, compiled)


class BatchMotorHook:
    """The compiled DC-motor `mjcb_act_dyn` for many runs stepped together, by ``with``.

    See `batch_motor_callbacks`. Built once per batch; entering installs the callback
    and points it at this batch's table, exiting restores what was there before.
    """

    def __init__(self, models: Sequence[mujoco.MjModel], motors: Sequence[MotorParams]) -> None:
        if len(models) != len(motors):
            raise ValueError(f"{len(models)} models but {len(motors)} motors")
        addresses = [model._address for model in models]
        if len(set(addresses)) != len(addresses):
            raise ValueError("each run of a batch needs its own MjModel (the callback's key)")
        self.callback, self.block = _compiled_callback()
        self.table = np.zeros((len(models), _ENTRY), dtype=np.int64)
        for row, model, motor in zip(self.table, models, motors, strict=True):
            if model.na != model.nu:
                raise ValueError("python motor needs one activation (the current) per actuator")
            if model.nu > _MAX_ACTUATORS:
                raise ValueError(
                    f"the compiled python motor serves at most {_MAX_ACTUATORS} actuators"
                )
            row[_ENTRY_MODEL] = model._address
            constants = row[_ENTRY_CONSTANTS:_ENTRY_DOF].view(np.float64)
            constants[:] = motor.ra, motor.kv, motor.v_max, motor_slope(model, motor)
            row[_ENTRY_DOF : _ENTRY_DOF + model.nu] = _actuated_dofs(model)
        self.fields = _data_fields(models[0]) if len(models) else np.zeros(3, np.int64)
        self.own = np.zeros_like(self.block)
        self.own[_TABLE], self.own[_COUNT] = self.table.ctypes.data, len(models)
        self.own[_FIELDS] = self.fields.ctypes.data
        self._stack: list[tuple] = []

    def __enter__(self) -> BatchMotorHook:
        self._stack.append((mujoco.get_mjcb_act_dyn(), self.block.copy()))
        self.block[:] = self.own
        mujoco.set_mjcb_act_dyn(self.callback)
        return self

    def __exit__(self, *exc) -> None:
        _leave(self._stack, self.block, exc[0], "a model outside the batch")


def batch_motor_callbacks(
    models: Sequence[mujoco.MjModel], motors: Sequence[MotorParams]
) -> BatchMotorHook:
    """Install the compiled DC-motor `mjcb_act_dyn` for a batch of runs, one model each.

    Use it as ``with batch_motor_callbacks(models, motors): ...`` around MuJoCo calls
    that step MjData of these models on any threads (`mujoco.batch`, `mujoco.rollout`).
    The callback keeps no state between calls: it finds the run by its MjModel (a table
    of each model's constants and actuated dofs, read only) and takes the control,
    current and speed from the MjData it is called with, so any MjData may serve any
    run. It computes what `python_motor_callbacks` computes for that run, bit for bit.
    A model outside the table gets NaN for di/dt, and the block raises RuntimeError on
    exit (the count of such calls is shared by the threads and only a diagnostic).

    Parameters
    ----------
    models : sequence of mujoco.MjModel
        One per run, each built with ``motor="python"``; distinct objects.
    motors : sequence of MotorParams
        The motor constants of each run (Ra, La, Kv, V_max are read).

    Returns
    -------
    BatchMotorHook
        A context manager; it can be entered again and again.

    Raises
    ------
    ValueError
        A model without one activation per actuator, or one given twice.
    """
    return BatchMotorHook(models, motors)


def _actuated_dofs(model: mujoco.MjModel) -> list[int]:
    """The dof of each actuator's joint (the speed its motor sees)."""
    return [int(model.jnt_dofadr[model.actuator_trnid[k, 0]]) for k in range(model.nu)]


def _data_fields(model: mujoco.MjModel) -> np.ndarray:
    """Byte offsets of mjData's ctrl, act and qvel pointers in the struct (this build).

    Found by their values in an MjData's struct (never read past the last of them) and
    checked on a second MjData, so that no struct layout is written down here; the
    same for every model, found once per process.
    """
    global _FIELD_OFFSETS
    if _FIELD_OFFSETS is not None:
        return _FIELD_OFFSETS
    first, second = mujoco.MjData(model), mujoco.MjData(model)
    wanted = {first.ctrl.ctypes.data: 0, first.act.ctypes.data: 1, first.qvel.ctypes.data: 2}
    if len(wanted) != 3:
        raise ValueError("the python motor needs actuators, activations and dofs")
    offsets = np.full(3, -1, dtype=np.int64)
    offset = 0
    while (offsets < 0).any() and offset < _STRUCT_SCAN_LIMIT:
        field = wanted.get(ctypes.c_int64.from_address(first._address + offset).value)
        if field is not None and offsets[field] < 0:
            offsets[field] = offset
        offset += 8
    if (offsets < 0).any():
        raise RuntimeError("could not locate ctrl, act and qvel in this MuJoCo's mjData")
    found = [ctypes.c_int64.from_address(second._address + int(o)).value for o in offsets]
    if found != [array.ctypes.data for array in (second.ctrl, second.act, second.qvel)]:
        raise RuntimeError("could not locate ctrl, act and qvel in this MuJoCo's mjData")
    _FIELD_OFFSETS = offsets
    return offsets


_FIELD_OFFSETS: np.ndarray | None = None
_STRUCT_SCAN_LIMIT = 1 << 22  # bytes; mjData is a few hundred kB (its solver statistics)


def _interpreted_callback(
    data: mujoco.MjData, dof: list[int], motor: MotorParams, slope: float
) -> Callable[[mujoco.MjModel, mujoco.MjData, int], float]:
    ctrl, act, qvel = data.ctrl, data.act, data.qvel
    ra, kv, vmax = motor.ra, motor.kv, motor.v_max

    def act_dyn(m: mujoco.MjModel, d: mujoco.MjData, k: int) -> float:
        if d is not data:
            raise RuntimeError("python DC-motor callback called for a different MjData")
        return current_slope(ctrl[k], act[k], qvel[dof[k]], ra, kv, vmax, slope)

    return act_dyn


# The compiled callback's process-global block: int64 slots, the motor constants as
# float64 in the same memory. The machine code finds it through a linker symbol, not a
# baked-in address, so that numba can cache it on disk for the next process.
_BLOCK_SYMBOL = "maryland_mj_motor_block"
_DATA, _CTRL, _ACT, _QVEL, _REFUSED, _TABLE, _COUNT, _FIELDS = range(8)
_CONSTANTS = 8  # ra, kv, v_max, slope
_DOF = 12
_MAX_ACTUATORS = 20
_SLOTS = _DOF + _MAX_ACTUATORS
# A batch's table (`batch_motor_callbacks`): one row per run, keyed by its MjModel.
_ENTRY_MODEL, _ENTRY_CONSTANTS, _ENTRY_DOF = 0, 1, 5
_ENTRY = _ENTRY_DOF + _MAX_ACTUATORS


def _serve(block: np.ndarray, data: mujoco.MjData, dof: list[int], motor, slope: float) -> None:
    """Point the compiled callback at `data` (its ctrl, act, qvel never move)."""
    if len(dof) > _MAX_ACTUATORS:
        raise ValueError(f"the compiled python motor serves at most {_MAX_ACTUATORS} actuators")
    block[:] = 0
    block[_DATA] = data._address
    block[_CTRL], block[_ACT] = data.ctrl.ctypes.data, data.act.ctypes.data
    block[_QVEL] = data.qvel.ctypes.data
    block[_DOF : _DOF + len(dof)] = dof
    block[_CONSTANTS:_DOF].view(np.float64)[:] = motor.ra, motor.kv, motor.v_max, slope


def _compiled_act_dyn(m, d, k):
    """The mjcb_act_dyn that numba compiles: `current_slope` for the served MjData, or
    for any MjData of a model in the batch's table."""
    slots = _carray(_served(), _SLOTS)
    here = _address(d)
    if here == slots[_DATA]:
        ctrl, act, qvel = _doubles(slots[_CTRL]), _doubles(slots[_ACT]), _doubles(slots[_QVEL])
        c = _doubles(_address(_served()) + 8 * _CONSTANTS)
        return _jit_slope(ctrl[k], act[k], qvel[slots[_DOF + k]], c[0], c[1], c[2], c[3])
    count = slots[_COUNT]
    if count > 0:
        table = _carray(_longs(slots[_TABLE]), count * _ENTRY)
        model = _address(m)
        for row in range(0, count * _ENTRY, _ENTRY):
            if table[row + _ENTRY_MODEL] == model:
                # The MjData's own arrays, through its pointer fields (read-only here).
                fields = _longs(slots[_FIELDS])
                ctrl = _doubles(_longs(here + fields[0])[0])
                act = _doubles(_longs(here + fields[1])[0])
                qvel = _doubles(_longs(here + fields[2])[0])
                c = _doubles(slots[_TABLE] + 8 * (row + _ENTRY_CONSTANTS))
                dof = table[row + _ENTRY_DOF + k]
                return _jit_slope(ctrl[k], act[k], qvel[dof], c[0], c[1], c[2], c[3])
    slots[_REFUSED] += 1
    return np.nan


# numba's pieces of `_compiled_act_dyn`, made by `_compiled_callback` (numba is imported
# only when the compiled motor is first used). They are module globals, not a closure,
# because numba keys its disk cache on a closure's pickled contents, which differ
# between processes; the cache is invalidated whenever this file changes.
_carray = _served = _address = _doubles = _longs = _jit_slope = None


@functools.cache
def _compiled_callback():
    """(ctypes function pointer of the compiled callback, its block); built once per process.

    A SIGINT/SIGTERM that comes while numba compiles or writes its cache is held and raised
    once it is done: raised inside llvmlite's callbacks, it would be swallowed there with
    a traceback on stderr.
    """
    from .. import signals

    first = signals.received()
    with signals.deferred():
        built = _build_compiled_callback()
    if first is None:
        signals.raise_pending()
    return built


def _build_compiled_callback():
    global _carray, _served, _address, _doubles, _longs, _jit_slope
    from llvmlite import binding, ir
    from numba import carray, cfunc, njit, types
    from numba.extending import intrinsic

    block = np.zeros(_SLOTS, dtype=np.int64)
    binding.add_symbol(_BLOCK_SYMBOL, block.ctypes.data)

    @intrinsic
    def served(typingctx):
        def codegen(context, builder, signature, args):
            found = builder.module.globals.get(_BLOCK_SYMBOL)
            if found is None:  # a declaration: the linker resolves it to `block`
                found = ir.GlobalVariable(builder.module, ir.IntType(64), _BLOCK_SYMBOL)
            return found

        return types.CPointer(types.int64)(), codegen

    @intrinsic
    def address(typingctx, pointer):
        def codegen(context, builder, signature, args):
            return builder.ptrtoint(args[0], ir.IntType(64))

        return types.int64(pointer), codegen

    @intrinsic
    def doubles(typingctx, addr):
        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], ir.DoubleType().as_pointer())

        return types.CPointer(types.float64)(types.int64), codegen

    @intrinsic
    def longs(typingctx, addr):
        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], ir.IntType(64).as_pointer())

        return types.CPointer(types.int64)(types.int64), codegen

    _carray, _served, _address, _doubles, _longs = carray, served, address, doubles, longs
    _jit_slope = njit(current_slope)
    signature = types.float64(types.voidptr, types.voidptr, types.intc)  # mjfAct
    return cfunc(signature, cache=True)(_compiled_act_dyn).ctypes, block


def load_compiled_motor() -> None:
    """Compile (or load from numba's disk cache) the compiled callback in this process now.

    Forked worker processes inherit it: called before a pool forks, it saves each worker
    the 0.2–0.7 s of loading it again.
    """
    _compiled_callback()
