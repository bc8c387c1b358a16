"""The plant's compiled functions (plant_emulator.plant.compiled) give the pure ones'
bits: on random states, on the golden logs, on a smoke campaign's rows, and where Python
raises."""

from __future__ import annotations

import math
import random
import struct

import pytest

from controller.laws import _model_generated as model
from plant_emulator.plant import _still_generated as still
from plant_emulator.plant import compiled as jit
from plant_emulator.plant import motion, moving_step
from plant_emulator.plant.motion import AngleSignal, Sinusoid

pytest.importorskip("numba")

PAPER_INERTIA = (2000.0, 2100.0, 2200.0, 1500.0, 1400.0, 1300.0, 900.0, 800.0, 700.0)


def _bits(out) -> bytes:
    (a, b, c), (d, e, f) = out
    return struct.pack("<6d", a, b, c, d, e, f)


@pytest.fixture
def compiled(monkeypatch):
    monkeypatch.delenv(jit.ENV_VAR, raising=False)
    jit.enable()
    yield
    jit.enable(False)


def _state(rng: random.Random) -> tuple:
    def vec(scale: float) -> tuple[float, float, float]:
        return tuple(rng.uniform(-scale, scale) for _ in range(3))

    inertia = tuple(rng.uniform(100.0, 5000.0) for _ in range(9))
    frictions = tuple(rng.uniform(0.0, 500.0) for _ in range(3))
    h = rng.choice([0.0002, 0.0008, 0.001, rng.uniform(1e-5, 2e-3)])
    return (inertia, *frictions, vec(4.0), vec(3.0), vec(6e4), vec(10.0), vec(10.0),
            vec(10.0), h)


def test_x_squared_is_pow_not_a_product():
    """The case LLVM would get wrong (pow(x, 2.0) -> x * x): a value whose glibc pow
    differs from x * x, through the compiled step's first stage (dpsi ** 2.0)."""
    rng = random.Random(2)
    x = next(v for v in (rng.uniform(-3, 3) for _ in range(100_000)) if v ** 2.0 != v * v)
    fast = jit.compiled("rk4_still")
    args = (PAPER_INERTIA, 100.0, 110.0, 120.0, (0.1, 0.2, 0.3), (0.01, x, 0.03),
            (100.0, -50.0, 20.0), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, 0.001)
    assert _bits(fast(*args)) == _bits(still.rk4_still(*args))


def test_compiled_bias_has_the_pure_bits_on_random_states():
    fast = jit.compiled("bias_vector")
    rng = random.Random(19)

    def vec(scale: float) -> tuple[float, float, float]:
        return tuple(rng.uniform(-scale, scale) for _ in range(3))

    for _ in range(20_000):
        args = (vec(4.0), vec(3.0), vec(1.0), vec(10.0),
                tuple(rng.uniform(100.0, 5000.0) for _ in range(9)))
        a, b = fast(*args), model.bias_vector(*args)
        assert struct.pack("<3d", *a) == struct.pack("<3d", *b), args


def test_bound_step_is_compiled_only_when_enabled(monkeypatch):
    monkeypatch.delenv(jit.ENV_VAR, raising=False)
    jit.enable(False)
    assert not getattr(jit.rk4_still_step(PAPER_INERTIA, 1.0, 2.0, 3.0), "compiled", False)
    monkeypatch.setenv(jit.ENV_VAR, "1")
    assert jit.rk4_still_step(PAPER_INERTIA, 1.0, 2.0, 3.0).compiled
    monkeypatch.setenv(jit.ENV_VAR, "0")
    jit.enable()
    try:
        assert not getattr(jit.rk4_still_step(PAPER_INERTIA, 1.0, 2.0, 3.0), "compiled",
                           False)
    finally:
        jit.enable(False)


@pytest.mark.parametrize(("qd", "error"), [
    ((0.0, 1e160, 0.0), OverflowError),  # dpsi ** 2.0 overflows: Python raises
    ((0.0, math.inf, 0.0), ValueError),  # math.sin of an infinite stage angle
])
def test_where_python_raises_the_compiled_step_raises_the_same(compiled, qd, error):
    step = jit.rk4_still_step(PAPER_INERTIA, 100.0, 110.0, 120.0)
    assert step.compiled
    args = ((0.1, 0.2, 0.3), qd, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, 0.001)
    with pytest.raises(error):
        still.rk4_still(PAPER_INERTIA, 100.0, 110.0, 120.0, *args)
    with pytest.raises(error):
        step(*args)


def test_singular_mass_matrix_raises_as_the_pure_step(compiled):
    step = jit.rk4_still_step((0.0,) * 9, 0.0, 0.0, 0.0)
    args = ((0.0,) * 3,) * 6 + (0.001,)
    with pytest.raises(ZeroDivisionError):
        step(*args)


def _moving_state(rng: random.Random) -> tuple:
    """A moving case's step arguments: either disturbance mode; one env in ten still
    (w = wdot = 0: the still bias), the rest turning."""
    def vec(scale: float) -> tuple[float, float, float]:
        return tuple(rng.uniform(-scale, scale) for _ in range(3))

    def env() -> tuple:
        if rng.random() < 0.1:
            return ((0.0,) * 3, (-0.0, 0.0, 0.0), vec(10.0))
        return (vec(1.0), vec(10.0), vec(rng.choice([10.0, 2e4])))

    inertia = tuple(rng.uniform(100.0, 5000.0) for _ in range(9))
    frictions = tuple(rng.uniform(0.0, 500.0) for _ in range(3))
    h = rng.choice([0.0002, 0.0008, 0.001, rng.uniform(1e-5, 2e-3)])
    return (inertia, *frictions, rng.random() < 0.5, vec(4.0), vec(3.0), vec(6e4), env(),
            env(), env(), h)


@pytest.mark.parametrize(("name", "pure", "draw"), [
    ("rk4_still", still.rk4_still, _state),
    # a moving case's step: the mass matrix with int 0 entries, solve3, the full or the
    # still bias, both disturbance modes
    ("rk4_moving", moving_step.rk4_moving, _moving_state),
])
def test_compiled_step_has_the_pure_bits_on_random_states(name, pure, draw):
    fast = jit.compiled(name)
    assert fast is not None
    rng = random.Random(18)
    for _ in range(20_000):
        args = draw(rng)
        assert _bits(fast(*args)) == _bits(pure(*args)), args


def test_bound_moving_step_is_compiled_only_when_enabled_and_raises_as_python(monkeypatch):
    monkeypatch.setenv(jit.ENV_VAR, "0")
    assert not getattr(jit.rk4_moving_step(PAPER_INERTIA, 1.0, 2.0, 3.0, False), "compiled",
                       False)
    monkeypatch.setenv(jit.ENV_VAR, "1")
    assert jit.rk4_moving_step(PAPER_INERTIA, 1.0, 2.0, 3.0, True).compiled
    env = ((0.1, 0.0, 0.0), (0.0, 0.2, 0.0), (0.0,) * 3)
    singular = jit.rk4_moving_step((0.0,) * 9, 0.0, 0.0, 0.0, False)
    with pytest.raises(ZeroDivisionError):
        singular((0.0,) * 3, (0.0,) * 3, (0.0,) * 3, env, env, env, 0.001)
    step = jit.rk4_moving_step(PAPER_INERTIA, 100.0, 110.0, 120.0, False)
    with pytest.raises(OverflowError):  # dpsi ** 2.0 overflows: Python raises
        step((0.1, 0.2, 0.3), (0.0, 1e160, 0.0), (0.0,) * 3, env, env, env, 0.001)


@pytest.mark.parametrize("design", ["pd", "ude"])
def test_golden_logs_with_the_compiled_step(compiled, tmp_path, design):
    """tools/regen_golden.py's runs with the compiled plant: the committed logs, byte for
    byte (the pure path: tests/test_replay.py and regen_golden --check)."""
    import importlib.util
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("regen_golden",
                                                  root / "tools" / "regen_golden.py")
    regen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(regen)
    fresh = regen.generate(design, tmp_path / f"golden_{design}.asc")
    assert regen.difference(regen.golden_path(design), fresh) is None


def test_smoke_campaign_rows_are_the_same_compiled_or_not(monkeypatch):
    """Every run of campaigns/smoke.toml (still and moving vehicles, faults, both UDE
    designs), executed with the compiled functions and without: the same row, wall time,
    CPU time and worker aside."""
    from pathlib import Path

    from plant_emulator.bench.campaign.runner import execute
    from plant_emulator.bench.campaign.spec import load_campaign

    campaign = load_campaign(Path(__file__).resolve().parents[1] / "campaigns" / "smoke.toml")
    timing = {"wall_time_s", "cpu_time_s", "worker"}

    def row(run_id: int, env: str) -> dict:
        monkeypatch.setenv(jit.ENV_VAR, env)
        r = execute(campaign, run_id)
        assert r["status"] != "error", r["error"]
        return {k: v for k, v in r.items() if k not in timing}

    vehicles = set()
    for run_id in range(campaign.runs):
        pure, fast = row(run_id, "0"), row(run_id, "1")
        assert repr(fast) == repr(pure), run_id  # repr: NaN == NaN, -0.0 != 0.0
        vehicles.add(pure.get("vehicle"))
    assert len(vehicles) > 1  # a moving case ran: the compiled bias was exercised


def _signal(rng: random.Random, terms: int) -> AngleSignal:
    return AngleSignal(rng.uniform(-90.0, 90.0), rng.uniform(-2.0, 2.0), tuple(
        Sinusoid(rng.uniform(0.0, 10.0), rng.uniform(0.0, 5.0), rng.uniform(-360.0, 360.0))
        for _ in range(terms)))


def _hex(v) -> list[str]:
    return [x.hex() for x in v]


def test_compiled_sinusoid_sums_have_the_pure_bits_on_random_signals():
    fast = jit.compiled("sinusoid_sums")
    assert fast is not None
    rng = random.Random(31)
    for _ in range(2_000):
        sig = _signal(rng, rng.randrange(1, 40))
        for t in (0.0, rng.uniform(0.0, 10.0), rng.uniform(0.0, 86400.0)):
            want = motion.sinusoid_sums(sig._products, t, 0.25, -0.5)
            assert _hex(fast(sig._rows, t, 0.25, -0.5)) == _hex(want)


def test_angle_signal_is_compiled_only_when_enabled_and_keeps_pythons_raise(monkeypatch):
    monkeypatch.delenv(jit.ENV_VAR, raising=False)
    rng = random.Random(5)
    sig = _signal(rng, 24)
    times = [rng.uniform(0.0, 100.0) for _ in range(200)]
    jit.enable(False)
    assert motion._fast_sums[0] is None
    pure = [sig.evaluate(t) for t in times]
    try:
        jit.enable()
        assert motion._fast_sums[0] is not None
        assert [_hex(sig.evaluate(t)) for t in times] == [_hex(v) for v in pure]
        with pytest.raises(ValueError, match="math domain"):  # sin(inf), as in Python
            sig.evaluate(math.inf)
        monkeypatch.setenv(jit.ENV_VAR, "0")
        jit.use_sinusoid_sums()  # what each moving case's Dynamics does
        assert motion._fast_sums[0] is None
    finally:
        monkeypatch.delenv(jit.ENV_VAR, raising=False)
        jit.enable(False)


def _state_hex(state) -> list[str]:
    quat, w, wd = state
    return _hex((*quat, *w, *wd))


def test_euler_motion_state_compiled_has_the_pure_bits_and_keeps_pythons_raise(monkeypatch):
    """EulerMotion.state as one compiled call (euler_signals_state: the three angles' sums
    and the Euler kinematics): the pure path's attitude, rate and acceleration, bit for bit,
    for still, rocking and random-like angles; the sine of an infinity raises as in Python."""
    monkeypatch.delenv(jit.ENV_VAR, raising=False)
    rng = random.Random(8)
    motions = [motion.EulerMotion(*(_signal(rng, rng.choice([0, 1, 3, 24])) for _ in range(3)))
               for _ in range(300)]
    times = [0.0] + [rng.uniform(0.0, 3600.0) for _ in range(5)]
    jit.enable(False)
    assert motion._fast_state[0] is None
    pure = [[_state_hex(m.state(t)) for t in times] for m in motions]
    try:
        jit.enable()
        assert motion._fast_state[0] is not None
        assert [[_state_hex(m.state(t)) for t in times] for m in motions] == pure
        with pytest.raises(ValueError, match="math domain"):
            motion.EulerMotion(roll=_signal(rng, 2)).state(math.inf)
    finally:
        jit.enable(False)
    assert motion._fast_state[0] is None


def _split_case(rng: random.Random, torque_mode: bool):
    """A plant on a random Euler-motion case (0, 1, 3 or 24 sinusoids an angle) under a
    random disturbance of either mode, and one period's arguments."""
    from controller.laws.model import GimbalParams
    from controller.spec.scenario import DisturbanceSpec
    from plant_emulator.plant.dynamics import Exogenous, PlantState
    from plant_emulator.plant.motion import CaseMotion

    def vec(scale: float) -> tuple[float, float, float]:
        return tuple(rng.uniform(-scale, scale) for _ in range(3))

    profile = motion.EulerMotion(*(_signal(rng, rng.choice([0, 1, 3, 24])) for _ in range(3)))
    dist = DisturbanceSpec("torque" if torque_mode else "acceleration", vec(2e4),
                           tuple(rng.uniform(100.0, 5000.0) for _ in range(3)),
                           rng.uniform(0.0, 3.0), rng.uniform(0.0, 6.3))
    params = GimbalParams(PAPER_INERTIA[0:3], PAPER_INERTIA[3:6], PAPER_INERTIA[6:9],
                          tuple(rng.uniform(0.0, 500.0) for _ in range(3)))
    period = rng.choice([0.001, rng.uniform(1e-4, 2e-3)])
    args = (PlantState(vec(math.pi), vec(3.0)), rng.randrange(10_000) * period, vec(6e4),
            rng.uniform(1e-6, period), vec(6e4), period, 1)
    return params, Exogenous(dist, CaseMotion(profile)), args


@pytest.mark.parametrize("torque_mode", [False, True])
def test_split_moving_period_has_the_step_by_step_bits(monkeypatch, torque_mode):
    """A moving case's period as one compiled call (moving_step.split_moving): the state
    Dynamics.step_split gives step by step, compiled and pure, bit for bit."""
    from plant_emulator.plant.dynamics import Dynamics

    monkeypatch.delenv(jit.ENV_VAR, raising=False)
    rng = random.Random(5)
    cases = [_split_case(rng, torque_mode) for _ in range(200)]
    try:
        jit.enable()
        fused, steps = [], []
        for params, exo, args in cases:
            d = Dynamics(params, exo)
            assert d._split_moving is not None
            fused.append(_bits(astuple(d.step_split(*args))))
            d._split_moving = None  # the step by step path (its steps compiled)
            steps.append(_bits(astuple(d.step_split(*args))))
        assert fused == steps
        jit.enable(False)
        pure = []
        for params, exo, args in cases:
            d = Dynamics(params, exo)
            assert d._split_moving is None
            pure.append(_bits(astuple(d.step_split(*args))))
        assert fused == pure
    finally:
        jit.enable(False)


@pytest.mark.parametrize("fused", [True, False])
def test_consecutive_moving_periods_have_the_pure_bits(monkeypatch, fused):
    """Periods one after the other, as the emulator runs them (each start the previous end,
    its case state kept by the fused call), and the case state sampled at each t_k (the
    truth's attitude, the gyros' rates): the pure path's floats, fused or step by step."""
    from plant_emulator.plant.dynamics import Dynamics, Exogenous

    monkeypatch.delenv(jit.ENV_VAR, raising=False)
    rng = random.Random(11)
    cases = [_split_case(rng, rng.random() < 0.5) for _ in range(20)]

    def trajectory(params, exo, args) -> list:
        exo = Exogenous(exo.disturbance, exo.vehicle)  # its own kept states
        d = Dynamics(params, exo)
        if jit.wanted():
            assert d._split_moving is not None
            if not fused:
                d._split_moving = None  # the step by step path (its steps compiled)
        state, _, held, delay, torque, period, _ = args
        out = []
        for k in range(200):
            state = d.step_split(state, k * period, held, delay, torque, period, 1)
            q, w, wd = exo.case_state((k + 1) * period)
            out.append(_bits(astuple(state)) + struct.pack("<10d", *q, *w, *wd))
            held, torque = torque, (torque[1], torque[2], -torque[0])
        return out

    try:
        jit.enable()
        got = [trajectory(*c) for c in cases]
        jit.enable(False)
        assert got == [trajectory(*c) for c in cases]
    finally:
        jit.enable(False)


def test_split_still_period_has_the_step_by_step_bits(monkeypatch):
    """A still case's period as one compiled call (moving_step.split_still): the state
    Dynamics.step_split gives with its two steps, compiled and pure, bit for bit; where the
    period overflows the fused call gives no state and the steps raise as Python does."""
    from controller.laws.model import GimbalParams
    from controller.spec.scenario import DisturbanceSpec
    from controller.spec.vehicle import VehicleSpec
    from plant_emulator.plant.dynamics import Dynamics, Exogenous, PlantState

    monkeypatch.delenv(jit.ENV_VAR, raising=False)
    rng = random.Random(7)

    def vec(scale: float) -> tuple[float, float, float]:
        return tuple(rng.uniform(-scale, scale) for _ in range(3))

    cases = []
    for _ in range(500):
        params = GimbalParams(*(tuple(rng.uniform(100.0, 5000.0) for _ in range(3))
                                for _ in range(3)), tuple(rng.uniform(0.0, 500.0)
                                                          for _ in range(3)))
        dist = DisturbanceSpec("acceleration", vec(2e4), tuple(rng.uniform(100.0, 5000.0)
                               for _ in range(3)), rng.uniform(0.0, 3.0), rng.uniform(0.0, 6.3))
        period = rng.choice([0.001, rng.uniform(1e-4, 2e-3)])
        cases.append((params, Exogenous(dist, VehicleSpec()),
                      (PlantState(vec(math.pi), vec(3.0)), rng.randrange(10_000) * period,
                       vec(6e4), rng.uniform(1e-6, period), vec(6e4), period, 1)))

    def run(params, exo, args, fused: bool) -> bytes:
        d = Dynamics(params, exo)
        assert (d._split_fast is not None) == jit.wanted()
        if not fused:
            d._split_fast = None  # the two steps (compiled)
        return _bits(astuple(d.step_split(*args)))

    try:
        jit.enable()
        fused = [run(*c, True) for c in cases]
        assert fused == [run(*c, False) for c in cases]
        d = Dynamics(*cases[0][:2])
        state = PlantState((0.1, 0.2, 0.3), (0.0, 1e160, 0.0))
        assert d._split_fast(state.angle_rad, state.rate_rad_s, (0.0,) * 3, (0.0,) * 3,
                             0.0, 0.0002, 0.001) is None
        with pytest.raises(OverflowError):
            d.step_split(state, 0.0, (0.0,) * 3, 0.0002, (0.0,) * 3, 0.001, 1)
        jit.enable(False)
        assert fused == [run(*c, True) for c in cases]
    finally:
        jit.enable(False)


def test_split_moving_period_leaves_pythons_raise_to_the_step_by_step_path(compiled):
    """Where the period overflows (dpsi ** 2.0), the fused call gives no state and the steps
    raise as Python does."""
    from plant_emulator.plant.dynamics import Dynamics, PlantState

    params, exo, args = _split_case(random.Random(3), False)
    d = Dynamics(params, exo)
    assert d._split_moving is not None
    state = PlantState((0.1, 0.2, 0.3), (0.0, 1e160, 0.0))
    assert d._split_moving(state.angle_rad, state.rate_rad_s, (0.0,) * 3, (0.0,) * 3, 0.0,
                           0.0002, 0.001, None) is None
    with pytest.raises(OverflowError):
        d.step_split(state, 0.0, (0.0,) * 3, 0.0002, (0.0,) * 3, 0.001, 1)


def astuple(state) -> tuple:
    return state.angle_rad, state.rate_rad_s


def test_a_loop_over_rows_reads_them_by_index_and_keeps_unpackings_width():
    """_RowsByIndex: sinusoid_sums compiled loops over its rows' index (no row views); a
    row of another width raises ValueError, as unpacking it in Python does."""
    import ast
    import inspect
    import textwrap

    import numpy as np

    tree = jit._RowsByIndex().visit(ast.parse(textwrap.dedent(inspect.getsource(
        motion.sinusoid_sums))))
    text = ast.unparse(ast.fix_missing_locations(tree))
    assert "for _terms_index in range(terms.shape[0]):" in text
    assert "w = terms[_terms_index, 0]" in text and "aww = terms[_terms_index, 4]" in text
    fast = jit.compiled("sinusoid_sums")
    with pytest.raises(ValueError):
        fast(np.zeros((2, 4)), 1.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        motion.sinusoid_sums(((0.0,) * 4,) * 2, 1.0, 0.0, 0.0)
    assert fast(np.zeros((0, 5)), 1.0, 0.25, 0.5) == (0.25, 0.5, 0.0)


def test_a_compiled_functions_name_follows_its_callees_sources():
    """numba's cache knows a function's own bytecode, not its callees': the compiled name
    carries a hash of both, so a callee's change is a new cache entry of its caller."""
    def callee_a(x):
        return x + 1.0

    def callee_b(x):
        return x + 2.0

    def caller(x):
        return callee(x) * 2.0  # noqa: F821 (compiled with a callee of that name)

    a = jit._compile(callee_a, None)
    b = jit._compile(callee_b, None)
    with_a = jit._compile(caller, None, {"callee": a})
    with_b = jit._compile(caller, None, {"callee": b})
    assert with_a.__name__.startswith("caller__") and with_a.__name__ != with_b.__name__
    assert with_a.__name__ == jit._compile(caller, None, {"callee": a}).__name__
    assert (with_a(1.0), with_b(1.0)) == (4.0, 6.0)
