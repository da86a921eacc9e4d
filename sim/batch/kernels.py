"""Compiled inner loops of the batch (numba), each the scalar reference's arithmetic.

Imported only by the batch's hot path (and a single run's compiled loop, which
is a batch of one), never by ``sim``, the command line, the controllers or the
models: importing numba and loading the cached machine code costs 0.5-0.8 s a
process, which short single runs must not pay (:func:`sim.scenario.simulate`
takes the compiled loop only once it pays for that).

Every kernel spells out the operations of its scalar reference in the same
order, compiled without ``fastmath`` (no fused multiply-add, no reordering),
and numba's ``math.tanh`` is the C library's, as CPython's is: each car's
numbers equal the reference's bit for bit (``tests/test_batch.py``):

* :func:`fuzzy_force` -- :meth:`controllers.fuzzy.FuzzyController.force`
  (the scalar path; ``force_stacked`` is its numpy form);
* :func:`mr_deliver` -- :meth:`models.damper.MRDamperMode.deliver`;
* :func:`linear_advance` -- :meth:`sim.linear_engine.LinearCar.advance` and
  ``observe`` of N cars, through the BLAS ``dgemv`` numpy's ``dot`` calls;
* :func:`mujoco_advance` -- :meth:`sim.mujoco_engine.MujocoCar.advance` and
  ``observe`` of N cars, through MuJoCo's own ``mj_step`` and that ``dgemv``;
* :func:`mujoco_window`, :func:`linear_window` -- a window of the lockstep loop
  (``sim.batch.loop``) of cars under one control law (:data:`LAWS`,
  :func:`_command_one`: the fuzzy controller as :func:`fuzzy_force`; passive,
  skyhook, groundhook, hybrid, ADD, SH-ADD, :func:`_law_one` spelling out each
  one's function) through one damper mode (:data:`DAMPERS`: ``mr``, ``ideal``,
  ``clipped``, parallel or ``replace``): the above, and the runaway tests, in
  one call.

Where the reference branches, a kernel may compute each branch's expression and
choose one (:func:`_fuzzy_one`'s triangles): the same operations on the chosen
one, without the branch's mispredictions.

The matrix-vector products of the single runs are numpy's, that is the BLAS
library's ``dgemv``, whose summation order is its own (vector lanes, fused
multiply-add, per CPU): the kernels call that same function with the same
arguments, found by :func:`natives` in the library numpy loaded, and each plant
checks at set-up that it gives numpy's bits (:func:`gemv_matches_numpy`);
where it does not (another BLAS), the plant keeps its numpy path.

The machine code is cached beside this file (``__pycache__``); where that
folder is not writable numba compiles in memory, about 7 s a process. The
kernels hold the GIL: MuJoCo's warning hook (a Python function) runs inside
``mj_step`` as it does from the bindings; a MuJoCo *error* inside a compiled
``mj_step`` (none for these models: it means an exhausted arena) would end
the process instead of raising.
"""

from __future__ import annotations

import ctypes
import functools
import math
from pathlib import Path

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from controllers.base import OBSERVATION_LAYOUT
from models.conventions import (
    N_COORDS,
    N_CORNERS,
    STATE_POSITIONS,
    STATE_RATES,
    WHEEL_COORDS,
    Coord,
)

# Where each field lies in a packed observation, and the parts of a linear record row
# [s, x''], written out: numba freezes globals into its cached machine code and would
# not notice a change of the layouts they come from (editing these lines recompiles).
_EXT, _EXT_RATE, _BODY_VEL, _WHEEL_VEL, _BODY_ACC, _X, _XDOT = 0, 4, 8, 12, 16, 20, 27
_POS, _VEL, _ACC = 0, 7, 14
_HEAVE, _ROLL, _PITCH, _WHEELS = 0, 1, 2, 3  # inside X (models.conventions.Coord)
_FROZEN = (
    (_EXT, _EXT_RATE, _BODY_VEL, _WHEEL_VEL, _BODY_ACC, _X, _XDOT),
    (_POS, _VEL, _ACC),
    (_HEAVE, _ROLL, _PITCH, _WHEELS),
)
_NOW = (
    tuple(part.start for part in OBSERVATION_LAYOUT.values()),
    (STATE_POSITIONS.start, STATE_RATES.start, STATE_RATES.stop),
    (Coord.HEAVE, Coord.ROLL, Coord.PITCH, WHEEL_COORDS.start),
)
if _NOW != _FROZEN:
    raise ImportError("sim.batch.kernels: a packed layout changed; update the offsets above")

# --------------------------------------------------------------------------- native calls


@intrinsic
def _call(typingctx, fn, args):
    """Call the C function at address ``fn`` (returning void) with the scalars ``args``.

    The address is an argument, not a constant, so the compiled code caches
    across processes (the library may load elsewhere each time).
    """

    def codegen(context, builder, signature, llargs):
        address, tup = llargs
        values = [builder.extract_value(tup, i) for i in range(len(args))]
        fnty = ir.FunctionType(ir.VoidType(), [v.type for v in values])
        builder.call(builder.inttoptr(address, fnty.as_pointer()), values)
        return context.get_dummy_value()

    return types.void(fn, args), codegen


@intrinsic
def _doubles(typingctx, address):
    """The ``double *`` at an integer address (for :func:`numba.carray`)."""

    def codegen(context, builder, signature, llargs):
        return builder.inttoptr(llargs[0], ir.DoubleType().as_pointer())

    return types.CPointer(types.float64)(address), codegen


@intrinsic
def _ints(typingctx, address):
    """The ``int *`` at an integer address (for :func:`numba.carray`)."""

    def codegen(context, builder, signature, llargs):
        return builder.inttoptr(llargs[0], ir.IntType(32).as_pointer())

    return types.CPointer(types.int32)(address), codegen


_ROW_MAJOR, _NO_TRANS = np.int32(101), np.int32(111)  # CBLAS enums


@numba.njit(cache=True, inline="always")
def _gemv(gemv: int, ilp64: bool, a: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
    """``y = a @ x`` by the BLAS call numpy's ``dot`` makes for a C-ordered ``a`` (m, n)."""
    m, n = a.shape
    pa, px, py = a.ctypes.data, x.ctypes.data, y.ctypes.data
    if ilp64:  # the library's integers: 64-bit (scipy-openblas64) or 32-bit
        _call(gemv, (_ROW_MAJOR, _NO_TRANS, np.int64(m), np.int64(n), 1.0, pa, np.int64(n), px,
                     np.int64(1), 0.0, py, np.int64(1)))  # fmt: skip
    else:
        _call(gemv, (_ROW_MAJOR, _NO_TRANS, np.int32(m), np.int32(n), 1.0, pa, np.int32(n), px,
                     np.int32(1), 0.0, py, np.int32(1)))  # fmt: skip


@functools.cache
def natives() -> tuple[int, bool, int] | None:
    """``(dgemv address, 64-bit integers, mj_step address)``, or None where not found.

    ``dgemv`` is looked up in the BLAS library numpy itself loaded
    (``threadpoolctl`` names its file): OpenBLAS' ``cblas_dgemv`` under the
    scipy-openblas wheels' prefix and suffix, or plain.
    """
    import mujoco
    from threadpoolctl import threadpool_info

    np.dot(np.ones((2, 2)), np.ones(2))  # numpy's BLAS is loaded
    numpy_dir = Path(np.__file__).resolve().parent.parent
    gemv = ilp64 = None
    for info in threadpool_info():
        path = Path(info.get("filepath", ""))
        if info.get("user_api") != "blas" or not path.is_relative_to(numpy_dir):
            continue
        lib = ctypes.CDLL(str(path))
        for name, wide in (("scipy_cblas_dgemv64_", True), ("cblas_dgemv64_", True),
                           ("scipy_cblas_dgemv", False), ("cblas_dgemv", False)):  # fmt: skip
            if hasattr(lib, name):
                gemv, ilp64 = ctypes.cast(getattr(lib, name), ctypes.c_void_p).value, wide
                break
        if gemv is not None:
            break
    libs = sorted(Path(mujoco.__file__).parent.glob("libmujoco.so*"))
    if gemv is None or not libs:
        return None
    step = ctypes.cast(ctypes.CDLL(str(libs[0])).mj_step, ctypes.c_void_p).value
    return gemv, ilp64, step


@numba.njit(cache=True)
def _gemv_rows(gemv: int, ilp64: bool, a: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
    for r in range(x.shape[0]):
        _gemv(gemv, ilp64, a, x[r], y[r])


def gemv_matches_numpy(a: np.ndarray) -> bool:
    """Whether :func:`natives`' ``dgemv`` gives numpy's ``a.dot(x)`` bit for bit, on
    vectors spanning twelve decades (a C-ordered ``a``)."""
    found = natives()
    if found is None or not a.flags.c_contiguous or a.dtype != np.float64:
        return False
    rng = np.random.default_rng(0)
    x = rng.normal(size=(64, a.shape[1])) * 10.0 ** rng.integers(-6, 6, (64, a.shape[1]))
    y = np.empty((64, a.shape[0]))
    _gemv_rows(found[0], found[1], a, x, y)
    return bool(np.array_equal(y, np.array([a.dot(v) for v in x])))


# --------------------------------------------------------------------------- controller, damper


@numba.njit(cache=True)
def fuzzy_force(
    e: np.ndarray,
    ec: np.ndarray,
    gx: np.ndarray,
    gy: np.ndarray,
    ku: np.ndarray,
    flat: np.ndarray,
    anti: np.ndarray,
    s: float,
    n: int,
    out: np.ndarray,
) -> bool:
    """The fuzzy surface's forces of G cars, written into ``out``.

    Args:
        e: extensions, (G, 4), m.
        ec: extension rates, (G, 4), m/s.
        gx, gy: grid units per m and per m/s (``s / ke``, ``s / kec``), (G, 4).
        ku: force scale factors, (G, 4), N.
        flat: the table, raveled, (n * n,).
        anti: its cells' anti-diagonal flags, raveled, (n * n,) of uint8.
        s: grid index per normalised unit, ``(n - 1) / 2``.
        n: nodes per axis.
        out: forces, (G, 4), N (written).

    Returns:
        False where an input is NaN (``out`` then incomplete), else True.
    """
    for g in range(e.shape[0]):
        for c in range(e.shape[1]):
            ok, v = _fuzzy_one(e[g, c] * gx[g, c] + s, ec[g, c] * gy[g, c] + s, flat, anti, n)
            if not ok:
                return False
            out[g, c] = ku[g, c] * v
    return True


@numba.njit(cache=True, inline="always")
def _fuzzy_one(
    x: float, y: float, flat: np.ndarray, anti: np.ndarray, n: int
) -> tuple[bool, float]:
    """The table's value at grid point ``(x, y)`` (clamped to the grid), and False
    where either is NaN (:func:`fuzzy_force`'s corner)."""
    top = float(n - 1)
    last = n - 2
    if 0.0 <= x < top:
        i = int(x)
    elif x >= top:
        x, i = top, last
    elif x < 0.0:
        x, i = 0.0, 0
    else:
        return False, 0.0
    if 0.0 <= y < top:
        j = int(y)
    elif y >= top:
        y, j = top, last
    elif y < 0.0:
        y, j = 0.0, 0
    else:
        return False, 0.0
    fx = x - i
    fy = y - j
    k = i * n + j
    # Each triangle's interpolation in full, then one chosen: the same arithmetic as
    # branches, without the branches' mispredictions (which triangle varies car to car).
    f00, f10, f01, f11 = flat[k], flat[k + n], flat[k + 1], flat[k + n + 1]
    lower = f00 + (f10 - f00) * fx + (f01 - f00) * fy
    upper = f11 + (f01 - f11) * (1.0 - fx) + (f10 - f11) * (1.0 - fy)
    below = f00 + (f10 - f00) * fx + (f11 - f10) * fy
    above = f00 + (f01 - f00) * fy + (f11 - f01) * fx
    if anti[k]:
        return True, lower if fx + fy <= 1.0 else upper
    return True, below if fx >= fy else above


@numba.njit(cache=True)
def mr_deliver(
    u: np.ndarray,
    v: np.ndarray,
    current: np.ndarray,
    params: np.ndarray,
    force: np.ndarray,
) -> None:
    """One step of G cars' MR dampers: inverse model, limit, coil lag, device force.

    Args:
        u: demanded forces, (G, 4), N.
        v: extension rates, (G, 4), m/s.
        current: coil currents, (G, 4), A (read, then overwritten by the new ones).
        params: per car ``c0_off, c0_per_amp, fy_off, fy_per_amp, 1 / v0, i_max,
            exp(-dt / tau)``, (G, 7).
        force: delivered forces, (G, 4), N (written).
    """
    for g in range(u.shape[0]):
        for c in range(u.shape[1]):
            current[g, c], force[g, c] = _mr_one(params, g, u[g, c], v[g, c], current[g, c])


@numba.njit(cache=True, inline="always")
def _mr_one(
    params: np.ndarray, g: int, ug: float, vg: float, current: float
) -> tuple[float, float]:
    """One corner of :func:`mr_deliver`: the new coil current and the force, for the
    demand ``ug`` at the rate ``vg`` with the coil at ``current``, car ``g``'s ``params``."""
    c0_off, c0_amp = params[g, 0], params[g, 1]
    fy_off, fy_amp = params[g, 2], params[g, 3]
    inv_v0, i_max, decay = params[g, 4], params[g, 5], params[g, 6]
    if vg > 0.0:
        shape = math.tanh(vg * inv_v0)
        a0 = c0_off * vg + fy_off * shape
        a1 = c0_amp * vg + fy_amp * shape
        command = (-ug - a0) / a1 if -ug > a0 and a1 > 1e-9 else 0.0
    elif vg < 0.0:
        shape = math.tanh(-vg * inv_v0)
        a0 = -c0_off * vg + fy_off * shape
        a1 = -c0_amp * vg + fy_amp * shape
        command = (ug - a0) / a1 if ug > a0 and a1 > 1e-9 else 0.0
    else:
        a0 = a1 = command = 0.0
    if command > i_max:
        command = i_max
    i_new = command + (current - command) * decay
    f = a0 + i_new * a1
    return i_new, -f if vg > 0.0 else f


LAWS = {
    "fuzzy": 0,
    "passive": 1,
    "skyhook": 2,
    "skyhook on_off": 3,
    "groundhook": 4,
    "groundhook on_off": 5,
    "hybrid": 6,
    "add": 7,
    "sh_add": 8,
}
"""The control laws a compiled window runs, by number (``sim.batch.stacked`` names them)."""
_FUZZY, _PASSIVE, _SKY, _SKY_ON_OFF, _GROUND, _GROUND_ON_OFF, _HYBRID, _ADD, _SH_ADD = range(9)
DAMPERS = {"mr": 0, "ideal": 1, "clipped": 2}
"""The damper modes a compiled window runs, by number."""
_MR, _IDEAL, _CLIPPED = range(3)
if (tuple(LAWS.values()), tuple(DAMPERS.values())) != (tuple(range(9)), tuple(range(3))):
    raise ImportError("sim.batch.kernels: LAWS and DAMPERS must number 0, 1, ... in order")


@numba.njit(cache=True, inline="always")
def _command_one(
    kind: int, g0: float, g1: float, g2: float, o: np.ndarray, i: int, table: np.ndarray,
    anti: np.ndarray, s: float, n: int,
) -> float:  # fmt: skip
    """Corner ``i``'s demanded force under law ``kind`` (:data:`LAWS`): the fuzzy
    controller's lookup (:func:`fuzzy_force`'s, ``g0, g1, g2 = gx, gy, ku``) or
    :func:`_law_one`."""
    if kind == _FUZZY:
        _, v = _fuzzy_one(o[_EXT + i] * g0 + s, o[_EXT_RATE + i] * g1 + s, table, anti, n)
        return g2 * v
    return _law_one(kind, g0, g1, g2, o, i)


@numba.njit(cache=True, inline="always")
def _law_one(kind: int, g0: float, g1: float, g2: float, o: np.ndarray, i: int) -> float:
    """Corner ``i``'s demanded force under law ``kind`` (:data:`LAWS`, not ``fuzzy``:
    :func:`_command_one` looks its table up) from the packed observation ``o``, with
    the corner's gains ``g0, g1, g2``: the operations of the law's ``controllers``
    function for that corner, in its order (``np.where``'s untaken branch is not
    computed: it changes no bit of the taken one).

    * ``skyhook``, ``skyhook on_off``: ``g0 = c_sky`` (``skyhook_force``);
    * ``groundhook``, ``groundhook on_off``: ``g0 = c_ground`` (``groundhook_force``);
    * ``hybrid``: ``c_sky, c_ground, alpha`` (``HybridController.command``);
    * ``add``: ``g0 = c_on`` (``add_force``); ``sh_add``: ``c_on, alpha``
      (``sh_add_force``); ``passive``: zero.
    """
    er, bv, wv, ba = o[_EXT_RATE + i], o[_BODY_VEL + i], o[_WHEEL_VEL + i], o[_BODY_ACC + i]
    if kind == _SKY:
        return -g0 * bv if bv * er > 0.0 else 0.0
    if kind == _SKY_ON_OFF:
        return -g0 * er if bv * er > 0.0 else 0.0
    if kind == _GROUND:
        return g0 * wv if wv * er < 0.0 else 0.0
    if kind == _GROUND_ON_OFF:
        return -g0 * er if wv * er < 0.0 else 0.0
    if kind == _HYBRID:
        sky = -g0 * bv if bv * er > 0.0 else 0.0
        ground = g1 * wv if wv * er < 0.0 else 0.0
        return g2 * sky + (1.0 - g2) * ground
    if kind == _ADD:
        return -g0 * er if ba * er > 0.0 else 0.0
    if kind == _SH_ADD:
        low = ba * ba <= g1 * g1 * bv * bv
        on = bv * er > 0.0 if low else ba * er > 0.0
        return -g0 * er if on else 0.0
    return 0.0  # passive


@numba.njit(cache=True, inline="always")
def _damper_one(
    kind: int, adds: bool, c_passive: float, mr: np.ndarray, c: int, u: float, v: float,
    current: float,
) -> tuple[float, float]:  # fmt: skip
    """A corner of car ``c``: the damper mode ``kind`` (:data:`DAMPERS`) realising the
    demand ``u`` at the rate ``v``: the new coil current (NaN without a coil) and the
    force. With ``adds`` (topology ``replace`` of a law whose output adds to the
    passive damper ``c_passive``) the demand is ``u - c_passive v``
    (``ReplacingDamper``)."""
    d = u - c_passive * v if adds else u
    if kind == _MR:
        return _mr_one(mr, c, d, v, current)
    if kind == _CLIPPED:
        return math.nan, d * (d * v <= 0.0)  # a bool times a float, as numpy's
    return math.nan, d  # ideal


# --------------------------------------------------------------------------- plants


@numba.njit(cache=True)
def linear_advance(
    gemv: int,
    ilp64: bool,
    prev: np.ndarray,
    force: np.ndarray,
    start: np.ndarray,
    end: np.ndarray,
    group: np.ndarray,
    maps: np.ndarray,
    tb_maps: np.ndarray,
    wheels: np.ndarray,
    body: bool,
    z: np.ndarray,
    out: np.ndarray,
    obs: np.ndarray,
) -> None:
    """One step of N linear cars, as each :class:`LinearCar` steps and observes.

    Args:
        gemv, ilp64: :func:`natives`' BLAS function and its integer width.
        prev: the state before the step, rows ``[s (14), x'' (7)]``, (N, 21).
        force: damper forces held over the step, (N, 4), N.
        start, end: road heights at the step's ends, (N, 4), m.
        group: each car's vehicle, (N,) indices into the maps.
        maps: step matrices ``W`` of ``[s', x'', T x', T xdot'] = W [s; U; Q; Q+]``
            (``LinearCar._step_ext_map``), (G, 29, 26).
        tb_maps: body-corner matrices, (G, 4, 7).
        wheels: the wheel coordinates' indices, (4,).
        body: observe the body-corner velocities and accelerations too (two
            products a car; False leaves them as they are: no controller reads them).
        z: scratch, (26 + 29,).
        out: the state after the step, (N, 21) (written).
        obs: the packed observations after the step, (N, 34) (written; the
            layout of :data:`controllers.base.OBSERVATION_LAYOUT`).
    """
    for c in range(prev.shape[0]):
        g = group[c]
        _linear_step(gemv, ilp64, prev[c], force[c], start[c], end[c], maps[g], tb_maps[g],
                     wheels, body, z, out[c], obs[c])  # fmt: skip


@numba.njit(cache=True, inline="always")
def _linear_step(
    gemv: int, ilp64: bool, prev: np.ndarray, force: np.ndarray, start: np.ndarray,
    end: np.ndarray, step_map: np.ndarray, tb_map: np.ndarray, wheels: np.ndarray,
    body: bool, z: np.ndarray, row: np.ndarray, o: np.ndarray,
) -> None:  # fmt: skip
    """One car's step of :func:`linear_advance` (its arguments' rows, its vehicle's maps)."""
    ns = 2 * N_COORDS  # z = [s (14), U, Q, Q+ (4 each)]; one car's at a time: it stays in cache
    nz = ns + 3 * N_CORNERS
    for k in range(ns):
        z[k] = prev[k]
    for k in range(N_CORNERS):
        z[ns + k] = force[k]
        z[ns + N_CORNERS + k] = start[k]
        z[ns + 2 * N_CORNERS + k] = end[k]
    y = z[nz:]  # [s', x'', T x', T xdot']
    _gemv(gemv, ilp64, step_map, z[:nz], y)
    for k in range(3 * N_COORDS):
        row[k] = y[k]
    for k in range(N_CORNERS):
        o[_EXT + k] = y[3 * N_COORDS + k]
        o[_EXT_RATE + k] = y[3 * N_COORDS + N_CORNERS + k]
    if body:
        xdot, acc = row[_VEL : _VEL + N_COORDS], row[_ACC : _ACC + N_COORDS]
        _gemv(gemv, ilp64, tb_map, xdot, o[_BODY_VEL : _BODY_VEL + N_CORNERS])
        _gemv(gemv, ilp64, tb_map, acc, o[_BODY_ACC : _BODY_ACC + N_CORNERS])
    for k in range(N_CORNERS):
        o[_WHEEL_VEL + k] = y[_VEL + wheels[k]]
    for k in range(N_COORDS):
        o[_X + k] = y[_POS + k]
        o[_XDOT + k] = y[_VEL + k]


@numba.njit(cache=True)
def mujoco_advance(
    step: int,
    gemv: int,
    ilp64: bool,
    addresses: np.ndarray,
    sizes: np.ndarray,
    alive: np.ndarray,
    ctrl_at: np.ndarray,
    ctrl: np.ndarray,
    mocap_at: np.ndarray,
    mocap: np.ndarray,
    obs_maps: np.ndarray,
    template: np.ndarray,
    out: np.ndarray,
    obs: np.ndarray,
) -> None:
    """One ``mj_step`` of each live car, as :meth:`MujocoCar.advance` and ``observe``.

    Args:
        step, gemv, ilp64: :func:`natives`' addresses and the BLAS integer width.
        addresses: per car the ``mjModel *``, ``mjData *``, and its ``ctrl``,
            ``mocap_pos``, ``qpos``, ``qvel``, ``qacc`` arrays', (N, 7).
        sizes: ``nu``, ``3 nmocap``, ``nq``, ``nv``.
        alive: the cars to step, (N,).
        ctrl_at, ctrl: which ``ctrl`` entries to set, (N, K), and their values.
        mocap_at, mocap: which ``mocap_pos`` entries to set, (N, 4), and their values.
        obs_maps: each template's observation matrix, (T, 34, nq + 2 nv + 1).
        template: each car's, (N,).
        out: the record rows ``[qpos, qvel, qacc, 1]`` after the step, (N, width)
            (written, the last column left as it is).
        obs: the packed observations after the step, (N, 34) (written).
    """
    for c in range(addresses.shape[0]):
        if alive[c]:
            _mujoco_step(step, gemv, ilp64, addresses[c], sizes, ctrl_at[c], ctrl[c],
                         mocap_at[c], mocap[c], obs_maps[template[c]], out[c], obs[c])  # fmt: skip


@numba.njit(cache=True, inline="always")
def _mujoco_step(
    step: int, gemv: int, ilp64: bool, a: np.ndarray, sizes: np.ndarray, ctrl_at: np.ndarray,
    ctrl: np.ndarray, mocap_at: np.ndarray, mocap: np.ndarray, obs_map: np.ndarray,
    row: np.ndarray, obs: np.ndarray,
) -> None:  # fmt: skip
    """One car's step of :func:`mujoco_advance` (its arguments' rows)."""
    nu, nm, nq, nv = sizes[0], sizes[1], sizes[2], sizes[3]
    d_ctrl = numba.carray(_doubles(a[2]), nu)
    for k in range(ctrl_at.shape[0]):
        d_ctrl[ctrl_at[k]] = ctrl[k]
    d_mocap = numba.carray(_doubles(a[3]), nm)
    for k in range(mocap_at.shape[0]):
        d_mocap[mocap_at[k]] = mocap[k]
    _call(step, (a[0], a[1]))
    qpos = numba.carray(_doubles(a[4]), nq)
    qvel = numba.carray(_doubles(a[5]), nv)
    qacc = numba.carray(_doubles(a[6]), nv)
    for k in range(nq):
        row[k] = qpos[k]
    for k in range(nv):
        row[nq + k] = qvel[k]
        row[nq + nv + k] = qacc[k]
    _gemv(gemv, ilp64, obs_map, row, obs)


@numba.njit(cache=True)
def mujoco_window(
    natives: tuple[int, bool, int],
    addresses: np.ndarray,
    sizes: np.ndarray,
    ctrl_at: np.ndarray,
    mocap_at: np.ndarray,
    flat: np.ndarray,
    base: np.ndarray,
    obs_maps: np.ndarray,
    template: np.ndarray,
    counters: np.ndarray,
    kinds: np.ndarray,
    law: tuple[int, np.ndarray, np.ndarray, np.ndarray, float, int],
    damper: tuple[int, bool, np.ndarray, np.ndarray],
    timing: tuple[int, int, int, float, float],
    q: np.ndarray,
    q_mid: np.ndarray,
    alive: np.ndarray,
    u_cmd: np.ndarray,
    current: np.ndarray,
    rows: np.ndarray,
    obs: np.ndarray,
    logs: np.ndarray,
    stopped: np.ndarray,
    before: np.ndarray,
) -> None:
    """A window of steps of N MuJoCo cars under one control law through one damper
    mode, car after car (each car's ``MjData`` stays in cache over its window).

    Every step is the lockstep loop's (``sim.batch.loop``) for that car: the
    controller every ``every`` steps (:func:`_command_one`, its gains read as scalars:
    taking a corner's gains as an array cost the linear window 20 % more a car-step,
    measured), the damper (:func:`_damper_one`), the runaway test every
    ``check`` steps before the step and MuJoCo's warnings after it, then
    :func:`mujoco_advance`'s step. A car whose observation is not finite at a control step, or that
    fails a test, stops there: ``stopped`` says where and why, ``before`` holds
    its observation before that step, and the loop words the error.

    Args:
        natives: :func:`natives`' ``dgemv`` address, integer width, ``mj_step`` address.
        addresses, sizes, ctrl_at, mocap_at, obs_maps, template: as :func:`mujoco_advance`.
        flat, base: per car, whether the road pads' base height is zero, and it, (N,), (N, 4).
        counters, kinds: as :func:`mujoco_warned`.
        law: the law's number (:data:`LAWS`), its gains (N, 4, 3)
            (:func:`_command_one`), and the fuzzy table, its flags, ``s`` and ``n``
            (unread by the other laws).
        damper: the mode's number (:data:`DAMPERS`), whether the demand is
            ``u - c_passive d'``, ``c_passive`` (N, 4), and the MR dampers'
            parameters (N, 7) (:func:`mr_deliver`; unread by the other modes).
        timing: the window's first step index, the control and check periods in
            steps, and the runaway limits of the extension (m) and the angles (rad).
        q: the road at the window's step ends, (m + 1, N, 4), m: what the runaway
            test measures the heave and the wheels from (:func:`_coords_within`).
        q_mid: the road at each step's middle, (m, N, 4), m.
        alive: the cars to step, (N,).
        u_cmd, current: the held command (N) and the coil currents (A, NaN without a
            coil), (N, 4) (carried on).
        rows: the record window, (m + 1, N, width) (rows 1 .. m written).
        obs: the packed observations, (N, 34) (carried on).
        logs: command, force, current per step, (3, m, N, 4) (written).
        stopped: per car ``(step in the window, why)``, ``why`` 0 (ran through),
            1 (not finite at a control step), 2 (a runaway or a warning), (N, 2).
        before: the observation before the stopping step, (N, 34).
    """
    gemv, ilp64, step = natives
    k0, every, check, limit_ext, limit_angle = timing
    kind, gains, table, anti, s, n = law
    mode, adds, c_passive, mr = damper
    m = q_mid.shape[0]
    mocap = np.empty(4)
    for c in range(alive.shape[0]):
        stopped[c, 0], stopped[c, 1] = 0, 0
        if not alive[c]:
            continue
        o = obs[c]
        for j in range(m):
            k = k0 + j
            # The controller and the damper, as linear_window's car step (written out
            # in both windows: as one inlined numba helper taking the arrays it cost
            # 150 ns more a car-step in the linear window, measured).
            if k % every == 0:
                finite = True
                for i in range(o.shape[0]):
                    finite &= math.isfinite(o[i])
                if not finite:
                    stopped[c, 0], stopped[c, 1] = j, 1
                    break
                for i in range(N_CORNERS):
                    u_cmd[c, i] = _command_one(kind, gains[c, i, 0], gains[c, i, 1],
                                               gains[c, i, 2], o, i, table, anti, s, n)  # fmt: skip
            ok = True
            for i in range(N_CORNERS):
                current[c, i], f = _damper_one(mode, adds, c_passive[c, i], mr, c, u_cmd[c, i],
                                               o[_EXT_RATE + i], current[c, i])  # fmt: skip
                logs[0, j, c, i], logs[1, j, c, i], logs[2, j, c, i] = u_cmd[c, i], f, current[c, i]
                ok &= abs(f) < math.inf
            test = k % check == 0
            if test:
                for i in range(N_CORNERS):
                    ok &= abs(o[_EXT + i]) < limit_ext
                ok &= _coords_within(o, q[j, c], limit_angle)
                before[c] = o
            for i in range(N_CORNERS):
                mocap[i] = q_mid[j, c, i] if flat[c] else q_mid[j, c, i] + base[c, i]
            _mujoco_step(step, gemv, ilp64, addresses[c], sizes, ctrl_at[c], logs[1, j, c],
                         mocap_at[c], mocap, obs_maps[template[c]], rows[j + 1, c], o)  # fmt: skip
            if test and not (ok and not _warned(counters[c], kinds)):
                stopped[c, 0], stopped[c, 1] = j, 2
                break


@numba.njit(cache=True)
def linear_window(
    natives: tuple[int, bool, int],
    group: np.ndarray,
    maps: np.ndarray,
    tb_maps: np.ndarray,
    wheels: np.ndarray,
    body: bool,
    law: tuple[int, np.ndarray, np.ndarray, np.ndarray, float, int],
    damper: tuple[int, bool, np.ndarray, np.ndarray],
    timing: tuple[int, int, int, float, float],
    q: np.ndarray,
    alive: np.ndarray,
    u_cmd: np.ndarray,
    current: np.ndarray,
    rows: np.ndarray,
    obs: np.ndarray,
    logs: np.ndarray,
    stopped: np.ndarray,
    before: np.ndarray,
) -> None:
    """A window of steps of N linear cars under one control law through one damper
    mode: :func:`mujoco_window` with :func:`linear_advance`'s step, step after step
    over all cars (a car's record rows lie a step's whole row apart; one step's are
    contiguous).

    Args:
        natives: :func:`natives`' ``dgemv`` address and integer width (the third unused).
        group, maps, tb_maps, wheels, body: as :func:`linear_advance` (``body``
            False where the law reads no body-corner row: the fuzzy controller).
        law, damper, timing, alive, u_cmd, current, obs, logs, stopped, before: as
            :func:`mujoco_window`.
        q: the road at the window's step ends, (m + 1, N, 4), m.
        rows: the record window ``[s, x'']``, (m + 1, N, 21) (rows 1 .. m written).
    """
    gemv, ilp64 = natives[0], natives[1]
    k0, every, check, limit_ext, limit_angle = timing
    kind, gains, table, anti, s, n = law
    mode, adds, c_passive, mr = damper
    m = q.shape[0] - 1
    z = np.empty(2 * N_COORDS + 3 * N_CORNERS + maps.shape[1])
    for c in range(alive.shape[0]):
        stopped[c, 0], stopped[c, 1] = 0, 0 if alive[c] else -1
    for j in range(m):  # step after step, all cars: each step's rows are contiguous
        k = k0 + j
        control, test = k % every == 0, k % check == 0
        for c in range(alive.shape[0]):
            if stopped[c, 1]:
                continue
            o = obs[c]
            # The controller and the damper, as mujoco_window's car step.
            if control:
                finite = True  # no early exit: a vector loop
                for i in range(o.shape[0]):
                    finite &= math.isfinite(o[i])
                if not finite:
                    stopped[c, 0], stopped[c, 1] = j, 1
                    continue
                for i in range(N_CORNERS):
                    u_cmd[c, i] = _command_one(kind, gains[c, i, 0], gains[c, i, 1],
                                               gains[c, i, 2], o, i, table, anti, s, n)  # fmt: skip
            ok = True
            for i in range(N_CORNERS):
                current[c, i], f = _damper_one(mode, adds, c_passive[c, i], mr, c, u_cmd[c, i],
                                               o[_EXT_RATE + i], current[c, i])  # fmt: skip
                logs[0, j, c, i], logs[1, j, c, i], logs[2, j, c, i] = u_cmd[c, i], f, current[c, i]
                ok &= abs(f) < math.inf
            if test:
                for i in range(N_CORNERS):
                    ok &= abs(o[_EXT + i]) < limit_ext
                ok &= _coords_within(o, q[j, c], limit_angle)
                before[c] = o
            g = group[c]
            _linear_step(gemv, ilp64, rows[j, c], logs[1, j, c], q[j, c], q[j + 1, c],
                         maps[g], tb_maps[g], wheels, body, z, rows[j + 1, c], o)  # fmt: skip
            if test and not ok:
                stopped[c, 0], stopped[c, 1] = j, 2
    for c in range(alive.shape[0]):
        if stopped[c, 1] < 0:  # not alive: ran nothing
            stopped[c, 1] = 0


@numba.njit(cache=True, inline="always")
def _coords_within(o: np.ndarray, road: np.ndarray, limit: float) -> bool:
    """Whether the observation's coordinates are inside the runaway limit: roll and
    pitch as they are, the heave and the wheels from the road's mean height under
    the wheels (``road``, (4,)), as :func:`sim.runner.within_limits` tests them (the
    same sum, in the same order: the same line between a run and a runaway)."""
    level = (road[0] + road[1] + road[2] + road[3]) * 0.25
    ok = abs(o[_X + _HEAVE] - level) < limit
    ok &= abs(o[_X + _ROLL]) < limit
    ok &= abs(o[_X + _PITCH]) < limit
    for i in range(_X + _WHEELS, _X + N_COORDS):
        ok &= abs(o[i] - level) < limit
    return ok


@numba.njit(cache=True)
def mujoco_warned(counters: np.ndarray, kinds: np.ndarray, out: np.ndarray) -> None:
    """Which cars' MuJoCo counted a warning of ``kinds`` (``out``, (N,), written).

    Args:
        counters: per car the address of ``MjData.warning.number`` (``mjWarningStat``
            pairs of ints: ``lastinfo``, ``number``; its address is ``number``'s), (N,).
        kinds: the ``mjtWarning`` values that mean "unstable", (K,).
        out: whether any of them is non-zero, (N,) (written).
    """
    for c in range(counters.shape[0]):
        out[c] = _warned(counters[c], kinds)


@numba.njit(cache=True, inline="always")
def _warned(counter: int, kinds: np.ndarray) -> bool:
    """Whether the ``mjWarningStat`` array at address ``counter`` counts one of ``kinds``."""
    stats = numba.carray(_ints(counter), 2 * (kinds.max() + 1))
    warned = False  # a loop, not any(): numba compiles no generator here
    for k in kinds:
        if stats[2 * k] != 0:
            warned = True
    return warned


# --------------------------------------------------------------------------- metrics


@numba.njit(cache=True)
def fold_metrics(
    t: np.ndarray,
    settle: np.ndarray,
    sos: np.ndarray,
    zi: np.ndarray,
    acc: np.ndarray,
    pitch: np.ndarray,
    roll: np.ndarray,
    ext: np.ndarray,
    ext_rate: np.ndarray,
    tyre: np.ndarray,
    force: np.ndarray,
    tyre_force: np.ndarray,
    static: np.ndarray,
    bump: np.ndarray,
    rebound: np.ndarray,
    count: np.ndarray,
    per_car: np.ndarray,
    per_corner: np.ndarray,
    peak_acc: np.ndarray,
    peak_ext: np.ndarray,
) -> None:
    """Fold a window of N cars' signals into their running sums (``_RunningMetrics``).

    Args:
        t: the window's times, (m,), s; a car's sample counts from ``settle``.
        settle: each car's metric window start, (N,), s.
        sos: the ISO 2631 Wk filter's second-order sections, (S, 6).
        zi: each car's filter state, (N, S, 2) (carried on): every sample is
            filtered, counted or not, as ``scipy.signal.sosfilt`` does (its
            transposed direct form II, section by section).
        acc, pitch, roll: heave, pitch and roll accelerations, (m, N).
        ext, ext_rate, tyre, force, tyre_force: suspension extension and rate,
            tyre deflection, damper force, total tyre force, (m, N, 4).
        static: static tyre loads, (N, 4), N.
        bump, rebound: travel to the stops, (N,), m.
        count: samples counted per car, (N,) (added to).
        per_car: sums of acc^2, wk^2, wk^4, pitch^2, roll^2, (N, 5) (added to).
        per_corner: sums of ext^2, tyre^2, (tyre_force - static)^2, force^2,
            force * ext_rate, tyre_force <= 0, stop contact, (N, 7, 4) (added to).
        peak_acc, peak_ext: largest ``|acc|``, ``|ext|``, (N,), (N, 4) (raised).
    """
    for i in range(t.shape[0]):
        for c in range(acc.shape[1]):
            a = acc[i, c]
            w = a
            for k in range(sos.shape[0]):
                y = sos[k, 0] * w + zi[c, k, 0]
                zi[c, k, 0] = sos[k, 1] * w - sos[k, 4] * y + zi[c, k, 1]
                zi[c, k, 1] = sos[k, 2] * w - sos[k, 5] * y
                w = y
            if not t[i] >= settle[c] - 1e-12:
                continue
            count[c] += 1.0
            w2 = w * w
            per_car[c, 0] += a * a
            per_car[c, 1] += w2
            per_car[c, 2] += w2 * w2
            per_car[c, 3] += pitch[i, c] * pitch[i, c]
            per_car[c, 4] += roll[i, c] * roll[i, c]
            peak_acc[c] = max(peak_acc[c], abs(a))
            for k in range(4):
                e, f, tf = ext[i, c, k], force[i, c, k], tyre_force[i, c, k]
                load = tf - static[c, k]
                per_corner[c, 0, k] += e * e
                per_corner[c, 1, k] += tyre[i, c, k] * tyre[i, c, k]
                per_corner[c, 2, k] += load * load
                per_corner[c, 3, k] += f * f
                per_corner[c, 4, k] += f * ext_rate[i, c, k]
                if tf <= 0.0:
                    per_corner[c, 5, k] += 1.0
                if e < -bump[c] or e > rebound[c]:
                    per_corner[c, 6, k] += 1.0
                peak_ext[c, k] = max(peak_ext[c, k], abs(e))
