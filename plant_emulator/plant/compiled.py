"""The plant's generated hot functions compiled from their own source (numba, optional).

Two functions carry most of the emulated plant's arithmetic, one RK4 step each (two calls
per emulated period: the actuation delay's step and the rest of the period): on a still
case the generated ``_still_generated.rk4_still``, on a moving case
``moving_step.rk4_moving`` (its four stages call the model's mass matrix, its full bias
``controller.laws._model_generated.bias_vector`` and ``solve3``, compiled with it).  Both
are straight-line Python.  :func:`rk4_still_step` and :func:`rk4_moving_step` give them
compiled when this process has enabled it and numba is installed (the bench extra), else
the pure functions themselves.  On an Euler-motion case without the Earth rate a whole
period is one compiled call, :func:`split_moving_step` (``moving_step.split_moving``: the
case's motion and the disturbance at the period's five stage times and the two steps, in
place of seven compiled calls and their Python layers).  A moving case's Euler angles
are sums of sinusoids (``motion.sinusoid_sums``, 24 per angle for a random motion,
evaluated several times a period): :func:`use_sinusoid_sums` has AngleSignal.evaluate
call them compiled likewise, and EulerMotion.state its three angles and the Euler
kinematics as one compiled call (``motion.euler_signals_state``).

A compiled function is the same function, not a copy: its own source (inspect), parsed,
with each ``a ** b`` made a call of the C library's pow and each loop over a 2-d array's
rows made a loop over their index (the same values read in place, without a view of each
row), then compiled by numba without fast-math.  The same floats, because

* the model's mass matrix holds int 0 at its structural zeros: numba keeps them int64
  as Python keeps them int, and converts them exactly where they meet a float, as Python
  does (0 * 0 stays an int 0 in both);
* CPython's float ``**`` calls the C library's pow(a, b) (an int exponent as a float);
  LLVM would rewrite ``x ** 2.0`` (a call it knows by the name ``pow``) into x * x, which
  differs from glibc's pow in about one value of 1200; the call goes to glibc's alias
  ``powf64`` (the same function: glibc exports pow under its _Float64 names too), a name
  LLVM does not rewrite;
* math.sin and math.cos are the C library's in both; without fast-math LLVM neither
  reassociates nor contracts a * b + c into a fused multiply-add; the rest is IEEE
  arithmetic in the source's order (an int literal is converted exactly, as Python does);
* where Python raises (an overflow, a singular mass matrix, the sine of an infinity) numba
  gives an infinity or a NaN: a compiled call that raises or returns a non-finite value is
  computed again by the pure function, which then raises or returns what the pure path
  does.

``tests/test_plant_compiled.py`` compares the bits on random states and the golden logs
with the compiled path on and off; the compiled functions are checked on a few states
before they are used (a C library without powf64, or with another pow, keeps the pure
ones).  numba caches the machine code beside the generated files (``cache=True``, keyed by
the bytecode, the file's stamp and the CPU), so a process pays the compilation (seconds)
once per install and numba's import (~0.5 s) once: worth it for a campaign worker
(hundreds of runs), not for one short run. So it is off unless a process enables it
(:func:`enable`: the campaign runner does) or the environment says: ``GIMBAL_HIL_JIT=1``
on everywhere, ``GIMBAL_HIL_JIT=0`` off everywhere, enable() too.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import inspect
import math
import os
import random
import sys
import textwrap
from collections.abc import Callable

from controller.laws import _model_generated as model
from controller.laws.model import solve3
from plant_emulator.plant import _still_generated as still
from plant_emulator.plant import motion, moving_step
from plant_emulator.plant.attitude import quat_from_euler_zyx

ENV_VAR = "GIMBAL_HIL_JIT"
"""The environment's say: "1" compiled everywhere, "0" never, unset: as enable() says."""
CHECK_STATES = 32
"""States on which a compiled function's bits are compared with the pure one's first."""
_POW_NAME = "_libm_pow"
_SOURCE_HASH = "gimbal_source_hash"  # a compiled function's hash of its sources (_compile)

_enabled = False

Vec3 = tuple[float, float, float]
Step = Callable[..., tuple[Vec3, Vec3]]


def enable(on: bool = True) -> None:
    """Use the compiled functions in the Dynamics this process builds from now on (unless
    GIMBAL_HIL_JIT=0, or numba is missing: then the pure ones); numba's import and the
    compilation (or cache load) happen here, once per process, not in a run."""
    global _enabled
    _enabled = on
    if wanted():
        _compiled()
    use_sinusoid_sums()


def wanted() -> bool:
    """Whether the compiled functions are tried (the environment first, then enable())."""
    env = os.environ.get(ENV_VAR, "")
    if env in ("0", "1"):
        return env == "1"
    return _enabled


class _PowToCall(ast.NodeTransformer):
    """``a ** b`` -> ``_libm_pow(a, b)`` (the C library's pow, as CPython calls it)."""

    def visit_BinOp(self, node: ast.BinOp) -> ast.AST:
        self.generic_visit(node)
        if isinstance(node.op, ast.Pow):
            call = ast.Call(ast.Name(_POW_NAME, ast.Load()), [node.left, node.right], [])
            return ast.copy_location(call, node)
        return node


class _RowsByIndex(ast.NodeTransformer):
    """``for a, b, c in rows:`` over a 2-d array -> ``for i in range(rows.shape[0]):`` with
    ``a = rows[i, 0]``, ``b = rows[i, 1]``, ... first in the body (the same floats, read
    in place: numba's loop over the rows builds a view of each row, reference-counted,
    which took more than half of a 24-term sum's time); a row of another width raises
    ValueError, as unpacking it would. The compiled functions' only such loop is
    motion.sinusoid_sums's over an AngleSignal's _rows."""

    def visit_For(self, node: ast.For) -> ast.AST:
        self.generic_visit(node)
        names = node.target.elts if isinstance(node.target, ast.Tuple) else None
        if (names is None or not all(isinstance(n, ast.Name) for n in names)
                or not isinstance(node.iter, ast.Name) or node.orelse):
            return node
        rows, i = node.iter.id, f"_{node.iter.id}_index"
        width = len(names)
        prologue = ast.parse(
            f"if {rows}.shape[1] != {width}:\n"
            f"    raise ValueError('rows of {width} values expected')\n").body
        reads = [ast.parse(f"{n.id} = {rows}[{i}, {j}]").body[0] for j, n in enumerate(names)]
        loop = ast.For(target=ast.Name(i, ast.Store()),
                       iter=ast.parse(f"range({rows}.shape[0])", mode="eval").body,
                       body=reads + node.body, orelse=[])
        return [*(ast.copy_location(p, node) for p in prologue), ast.copy_location(loop, node)]


def _compile(fn: Callable, signature, callees: dict[str, Callable] | None = None) -> Callable:
    """`fn` (a generated function of this package: only math, its arguments and the
    compiled `callees` by their names in its source) compiled from its own source with
    `**` as the C library's pow and each loop over a 2-d array's rows by index
    (_RowsByIndex); signature None: typed at its first call (a callee)."""
    import numba
    from numba import types

    tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    tree = ast.fix_missing_locations(_RowsByIndex().visit(_PowToCall().visit(tree)))
    ast.increment_lineno(tree, fn.__code__.co_firstlineno - 1)
    # numba's cache is keyed by the function's own file, name and bytecode, not by its
    # callees': the name carries a hash of what it is compiled from (its transformed
    # source and its callees', recursively), so that a cache never hands out machine code
    # of older callees (or of an older transformation)
    digest = hashlib.sha256(ast.dump(tree).encode())
    for name, callee in sorted((callees or {}).items()):
        digest.update(f"{name}={getattr(callee, _SOURCE_HASH, repr(callee))};".encode())
    source_hash = digest.hexdigest()[:16]
    tree.body[0].name = named = f"{fn.__name__}__{source_hash}"
    f64 = types.float64
    namespace = {"math": math, "__name__": fn.__module__,
                 _POW_NAME: types.ExternalFunction("powf64", f64(f64, f64)), **(callees or {})}
    # the generated file's name: numba's cache sits beside it and follows its stamp
    filename = sys.modules[fn.__module__].__file__
    exec(compile(tree, filename, "exec"), namespace)  # noqa: S102 (our own source)
    jit = numba.njit(cache=True) if signature is None else numba.njit(signature, cache=True)
    dispatcher = jit(namespace[named])
    setattr(dispatcher, _SOURCE_HASH, source_hash)
    return dispatcher


@functools.cache
def _compiled() -> dict[str, Callable] | None:
    """{"rk4_still", "bias_vector", "sinusoid_sums", "euler_signals_state", "rk4_moving",
    "split_moving", "split_still"} compiled (see the module), or None without numba."""
    try:
        from numba import types
    except ImportError:
        return None
    f64 = types.float64
    v3, v9 = types.UniTuple(f64, 3), types.UniTuple(f64, 9)
    env = types.UniTuple(v3, 3)  # (w, wdot, disturbance)
    rows = types.Array(f64, 2, "C")  # AngleSignal._rows
    callees = {fn.__name__: _compile(fn, None) for fn in (
        model.bias_vector, model.mass_matrix, still.bias_vector_still, solve3)}
    accel = _compile(moving_step.accel_moving, None, callees)
    case = types.Tuple((types.UniTuple(f64, 4), v3, v3))  # a CaseState
    dist = _compile(moving_step.disturbance, None)
    disturbed = _compile(moving_step.disturbed, None, {"disturbance": dist})
    state = _compile(motion.euler_signals_state, None, {
        "sinusoid_sums": _compile(motion.sinusoid_sums, None), "_DEG": motion._DEG,
        "euler_zyx_state": _compile(motion.euler_zyx_state, None, {
            "quat_from_euler_zyx": _compile(quat_from_euler_zyx, None)})})
    return {
        "rk4_moving": _compile(moving_step.rk4_moving, types.UniTuple(v3, 2)(
            v9, f64, f64, f64, types.boolean, v3, v3, v3, env, env, env, f64),
            {"accel_moving": accel}),
        "split_moving": _compile(moving_step.split_moving, types.Tuple((v3, v3, case))(
            v9, f64, f64, f64, types.boolean, *(rows, f64, f64) * 3, f64, f64, v3,
            v3, v3, v3, v3, f64, f64, f64, types.boolean, case),
            {"rk4_moving": _compile(moving_step.rk4_moving, None, {"accel_moving": accel}),
             "disturbed": disturbed,
             "moving_env": _compile(moving_step.moving_env, None,
                                    {"euler_signals_state": state, "disturbed": disturbed})}),
        "rk4_still": _compile(still.rk4_still, types.UniTuple(v3, 2)(
            v9, f64, f64, f64, v3, v3, v3, v3, v3, v3, f64)),
        "split_still": _compile(moving_step.split_still, types.UniTuple(v3, 2)(
            v9, f64, f64, f64, f64, f64, v3, v3, v3, v3, v3, f64, f64, f64),
            {"disturbance": dist, "rk4_still": _compile(still.rk4_still, None)}),
        "bias_vector": _compile(model.bias_vector, v3(v3, v3, v3, v3, v9)),
        "sinusoid_sums": _compile(motion.sinusoid_sums, v3(rows, f64, f64, f64)),
        "euler_signals_state": _compile(
            motion.euler_signals_state,
            case(*(rows, f64, f64) * 3, f64),
            {"sinusoid_sums": _compile(motion.sinusoid_sums, None), "_DEG": motion._DEG,
             "euler_zyx_state": _compile(motion.euler_zyx_state, None, {
                 "quat_from_euler_zyx": _compile(quat_from_euler_zyx, None)})}),
    }


def compiled(name: str) -> Callable | None:
    """The compiled function `name` ("rk4_still", "bias_vector", "sinusoid_sums",
    "euler_signals_state", "rk4_moving", "split_moving", "split_still"), or None without
    numba."""
    fns = _compiled()
    return None if fns is None else fns[name]


def _vec(rng: random.Random, scale: float) -> Vec3:
    return (rng.uniform(-scale, scale), rng.uniform(-scale, scale), rng.uniform(-scale, scale))


def _same_bits(fast: Callable, pure: Callable, draw: Callable[[random.Random], tuple]) -> bool:
    """`fast` gives `pure`'s floats on CHECK_STATES states drawn by `draw` (states where
    the pure function raises are left to the fallback)."""
    rng = random.Random(0)
    for _ in range(CHECK_STATES):
        args = draw(rng)
        try:
            want = pure(*args)
        except (ArithmeticError, ValueError):
            continue
        if fast(*args) != want:
            return False
    return True


def _guarded_step(fast: Step, pure: Step) -> Step:
    """An RK4 step that calls `fast` (a compiled step, its plant bound) and gives `pure`'s
    value or raise where `fast` raises ZeroDivisionError or returns a non-finite value."""
    isfinite = math.isfinite

    def step(q, qd, torque, e_start, e_mid, e_end, h):
        try:
            out = fast(q, qd, torque, e_start, e_mid, e_end, h)
        except ZeroDivisionError:  # the pure step raises it, or what Python raises first
            return pure(q, qd, torque, e_start, e_mid, e_end, h)
        (a, b, c), (d, e, f) = out
        if isfinite(a + b + c + d + e + f):
            return out
        return pure(q, qd, torque, e_start, e_mid, e_end, h)  # Python's raise or value

    step.compiled = True  # type: ignore[attr-defined]
    return step


def rk4_still_step(inertia: tuple, d0: float, d1: float, d2: float) -> Step:
    """The still RK4 step of one plant, step(q, qd, torque, e_start, e_mid, e_end, h) ->
    (q, qd): compiled if wanted() and it gives the pure bits here, else the pure one."""
    pure = functools.partial(still.rk4_still, inertia, d0, d1, d2)
    fast = compiled("rk4_still") if wanted() else None
    if fast is None:
        return pure
    fast = functools.partial(fast, inertia, d0, d1, d2)
    if not _same_bits(  # angles to +-pi, rates 3 rad/s, torques 60 kN m
            fast, pure,
            lambda rng: (_vec(rng, math.pi), _vec(rng, 3.0), _vec(rng, 6e4), _vec(rng, 10.0),
                         _vec(rng, 10.0), _vec(rng, 10.0), rng.uniform(1e-5, 2e-3))):
        return pure
    return _guarded_step(fast, pure)


def rk4_moving_step(inertia: tuple, d0: float, d1: float, d2: float,
                    torque_mode: bool) -> Step:
    """The moving case's RK4 step of one plant, step(q, qd, torque, e0, e_mid, e_end, h) ->
    (q, qd) (moving_step.rk4_moving, each env a (w, wdot, disturbance) of float 3-tuples):
    compiled if wanted() and it gives the pure bits here, else the pure one."""
    pure = functools.partial(moving_step.rk4_moving, inertia, d0, d1, d2, torque_mode)
    fast = compiled("rk4_moving") if wanted() else None
    if fast is None:
        return pure
    fast = functools.partial(fast, inertia, d0, d1, d2, torque_mode)
    dist = 2e4 if torque_mode else 10.0  # N m or rad/s^2

    def draw(rng: random.Random) -> tuple:  # vehicle rates 1 rad/s, accelerations 10 rad/s^2
        def env() -> tuple:
            return (_vec(rng, 1.0), _vec(rng, 10.0), _vec(rng, dist))
        return (_vec(rng, math.pi), _vec(rng, 3.0), _vec(rng, 6e4), env(), env(), env(),
                rng.uniform(1e-5, 2e-3))

    if not _same_bits(fast, pure, draw):
        return pure
    return _guarded_step(fast, pure)


_split_checked: dict[bool, bool] = {}
"""Per disturbance mode (torque_mode), whether split_moving compiled gave the pure bits."""
StillSplit = Callable[[Vec3, Vec3, Vec3, Vec3, float, float, float],
                      tuple[Vec3, Vec3] | None]
_still_split_checked: list[bool] = []
"""Whether split_still compiled gave the pure bits (once per process), if checked yet."""


def split_still_step(inertia: tuple, d0: float, d1: float, d2: float, omega: float,
                     phase: float, amplitude: Vec3) -> StillSplit | None:
    """One period of the plant on a still case under the acceleration disturbance
    amplitude * sin(omega t + phase), rad/s^2, as one compiled call
    (moving_step.split_still), split(q, qd, held, torque, t, delay, period) -> (q, qd), or
    None where the caller is to take its own path (as split_moving_step's). None instead
    of a function unless wanted(), numba is there and it gives the pure bits here."""
    fast = compiled("split_still") if wanted() else None
    if fast is None:
        return None
    plant = (inertia, d0, d1, d2)
    amplitude = (float(amplitude[0]), float(amplitude[1]), float(amplitude[2]))

    def draw(rng: random.Random) -> tuple:  # angles to +-pi, rates 3 rad/s, 60 kN m
        period = rng.uniform(1e-4, 2e-3)
        return (rng.uniform(0.0, 20.0), rng.uniform(-7.0, 7.0), _vec(rng, 10.0),
                _vec(rng, math.pi), _vec(rng, 3.0), _vec(rng, 6e4), _vec(rng, 6e4),
                rng.uniform(0.0, 3600.0), rng.uniform(0.0, period), period)

    if not _still_split_checked:  # the machine's bits: once per process, on the first plant
        _still_split_checked.append(_same_bits(
            functools.partial(fast, *plant), functools.partial(moving_step.split_still, *plant),
            draw))
    if not _still_split_checked[0]:
        return None
    isfinite = math.isfinite

    def split(q, qd, held, torque, t, delay, period):
        try:
            out = fast(*plant, omega, phase, amplitude, q, qd, held, torque, t, delay, period)
        except ZeroDivisionError:
            return None
        (a, b, c), (d, e, f) = out
        return out if isfinite(a + b + c + d + e + f) else None

    return split


CaseState = tuple[tuple[float, float, float, float], Vec3, Vec3]
Split = Callable[[Vec3, Vec3, Vec3, Vec3, float, float, float, CaseState | None],
                 tuple[Vec3, Vec3, CaseState] | None]
_NO_CASE: CaseState = ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def split_moving_step(inertia: tuple, d0: float, d1: float, d2: float, torque_mode: bool,
                      profile: motion.EulerMotion, omega: float, phase: float,
                      amplitude: Vec3) -> Split | None:
    """One period of the plant on the Euler-motion case `profile` (no Earth rate) under the
    disturbance amplitude * sin(omega t + phase) as one compiled call
    (moving_step.split_moving), split(q, qd, held, torque, t, delay, period, case0) ->
    (q, qd, the case state at the period's end) (case0: the case state at t if known, or
    None), or None where the caller is to take its own path (the compiled call raised
    ZeroDivisionError or gave a non-finite value: the step by step path then raises or
    gives what Python does). None instead of a function unless wanted(), numba is there
    and it gives the pure function's bits here (the pure split_moving is the operations
    of Dynamics' step by step path, so it is not worth calling for itself)."""
    fast = compiled("split_moving") if wanted() else None
    if fast is None:
        return None
    plant = (inertia, d0, d1, d2, torque_mode)
    amplitude = (float(amplitude[0]), float(amplitude[1]), float(amplitude[2]))

    def draw(rng: random.Random) -> tuple:  # a period of 0.1 to 2 ms, the delay within it
        period = rng.uniform(1e-4, 2e-3)
        known = rng.random() < 0.5
        case0 = (_vec(rng, 1.0) + (rng.uniform(-1.0, 1.0),), _vec(rng, 1.0), _vec(rng, 10.0))
        return (*(_signal(rng) for _ in range(3)), rng.uniform(0.0, 20.0),
                rng.uniform(-7.0, 7.0), _vec(rng, 10.0), _vec(rng, math.pi), _vec(rng, 3.0),
                _vec(rng, 6e4), _vec(rng, 6e4), rng.uniform(0.0, 3600.0),
                rng.uniform(0.0, period), period, known, case0 if known else _NO_CASE)

    def run(call: Callable, rows: str) -> Callable:
        return lambda r, p, y, *rest: call(*plant, *_signal_args((r, p, y), rows), *rest)

    # the machine's bits, not the plant's: checked once per process and disturbance mode,
    # on the first plant (a campaign worker builds one Dynamics a run)
    ok = _split_checked.get(torque_mode)
    if ok is None:
        ok = _split_checked[torque_mode] = _same_bits(
            run(fast, "_rows"), run(moving_step.split_moving, "_products"), draw)
    if not ok:
        return None
    signals = (*_signal_args((profile.roll, profile.pitch, profile.yaw), "_rows"), omega,
               phase, amplitude)
    isfinite = math.isfinite

    def split(q, qd, held, torque, t, delay, period, case0):
        try:
            out = fast(*plant, *signals, q, qd, held, torque, t, delay, period,
                       case0 is not None, _NO_CASE if case0 is None else case0)
        except ZeroDivisionError:
            return None
        (q0, q1, q2), (r0, r1, r2), ((c0, c1, c2, c3), w, wd) = out
        if isfinite(q0 + q1 + q2 + r0 + r1 + r2 + c0 + c1 + c2 + c3 + w[0] + w[1] + w[2]
                    + wd[0] + wd[1] + wd[2]):
            return out
        return None

    return split


def _sinusoid_rows(rng: random.Random) -> tuple:
    """A signal's rows as AngleSignal forms them: amplitudes to 10 deg, up to 5 Hz, 24 terms."""
    rows = []
    for _ in range(24):
        a, w = rng.uniform(0.0, 0.2), 2.0 * math.pi * rng.uniform(0.0, 5.0)
        rows.append((w, rng.uniform(-7.0, 7.0), a, a * w, a * w * w))
    return tuple(rows)


def use_sinusoid_sums() -> None:
    """AngleSignal.evaluate's sums, and EulerMotion.state as one call
    (motion.euler_signals_state), compiled from now on if wanted() (enable(), or
    GIMBAL_HIL_JIT) and they give the pure bits here, else the pure functions (set by
    enable() and by each moving case's Dynamics)."""
    motion._fast_sums[0] = _checked_sums() if wanted() else None
    motion._fast_state[0] = _checked_state() if wanted() else None


def _checked(name: str, call: Callable[[Callable], Callable], pure: Callable,
             draw: Callable[[random.Random], tuple]) -> Callable | None:
    """The compiled function `name` if call(it) gives `pure`'s bits on the states `draw`
    draws here, else None."""
    fast = compiled(name)
    if fast is None or not _same_bits(call(fast), pure, draw):
        return None
    return fast


@functools.cache
def _checked_sums() -> Callable | None:
    """motion.sinusoid_sums compiled, taking the rows as a 2-d array (AngleSignal._rows),
    if it gives the pure bits here; else None."""
    import numpy as np

    return _checked(
        "sinusoid_sums", lambda fast: lambda rows, t, a, r: fast(np.array(rows), t, a, r),
        motion.sinusoid_sums,
        lambda rng: (_sinusoid_rows(rng), rng.uniform(0.0, 3600.0), rng.uniform(-1.0, 1.0),
                     rng.uniform(-1.0, 1.0)))


def _signal(rng: random.Random) -> motion.AngleSignal:
    """An Euler angle as a motion profile forms it: an offset to 180 deg, a rate to 5 deg/s,
    0 to 24 sinusoids to 10 deg and 5 Hz."""
    return motion.AngleSignal(
        offset_deg=rng.uniform(-180.0, 180.0), rate_deg_s=rng.choice([0.0, rng.uniform(-5, 5)]),
        sinusoids=tuple(motion.Sinusoid(rng.uniform(0.0, 10.0), rng.uniform(0.0, 5.0),
                                        rng.uniform(0.0, 360.0))
                        for _ in range(rng.choice([0, 1, 24]))))


def _signal_args(signals: tuple, rows: str) -> tuple:
    """euler_signals_state's arguments but the time, each angle's rows as `rows` holds them
    ("_rows": arrays, "_products": tuples)."""
    return tuple(x for a in signals for x in (getattr(a, rows), a.offset_deg, a.rate_deg_s))


@functools.cache
def _checked_state() -> Callable | None:
    """motion.euler_signals_state compiled (EulerMotion._signals: the rows as 2-d arrays),
    if it gives the pure bits here; else None."""
    return _checked(
        "euler_signals_state",
        lambda fast: lambda r, p, y, t: fast(*_signal_args((r, p, y), "_rows"), t),
        lambda r, p, y, t: motion.euler_signals_state(*_signal_args((r, p, y), "_products"), t),
        lambda rng: (*(_signal(rng) for _ in range(3)), rng.uniform(0.0, 3600.0)))
