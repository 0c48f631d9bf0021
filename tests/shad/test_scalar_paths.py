"""The scalar (batch of one) paths of the SHAD blocks and the scalar run loop.

A batch of one is computed in Python floats (the blocks' ``scalar_*``
methods, used by the generated scalar loop and by the array methods for a
batch of one). They must give exactly the floats of the vectorised numpy
code: compared bit for bit here (signed zeros included) against the
vectorised path, which a block takes for a batch of two.
"""

from __future__ import annotations

import numpy as np
import pytest
from shad_diagrams.factories import admittance_loop

import shad_blocks as sb
from shad_blocks.core import codegen
from shad_blocks.core.errors import SimulationError
from shad_blocks.shad import (
    Admittance,
    DrivePlant,
    Encoder,
    EncoderToAbsolute,
    ForwardKinematics,
    FTSensor,
    IdealKinematicPlant,
    PCompensation,
    VelocityCommand,
    params,
    simulated_robot,
)
from shad_blocks.shad import avoidance as av
from shad_blocks.shad import kinematics as kin


def same_bits(a: object, b: object) -> bool:
    """Equal as IEEE doubles, bit for bit (so 0.0 and -0.0 differ; NaN equals NaN)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


def f_human(t: np.ndarray) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    w = 2.0 * np.pi * 0.2
    return np.stack((4.0 * np.sin(w * t), 4.0 * (1.0 - np.cos(w * t)), 2.0 * np.sin(0.5 * w * t)), axis=-1)


def shad_loop() -> sb.Diagram:
    """The full admittance loop: drive plant, command and F/T noise, avoidance, P compensation."""
    return admittance_loop(simulated_robot(plant="drive", command_noise=True), avoidance=True, compensation=True)


def consts_of(block: sb.Block, inputs: dict[str, int], params_: dict | None = None) -> object:
    """The run constants ``c`` of ``block`` alone in a diagram (inputs exported, a batch of one)."""
    d = sb.Diagram("one", dt=1e-3)
    d.add("b", block)
    for port in inputs:
        d.export_input(port, f"b.{port}")
    cd = d.compile()
    ctx = cd.create_context(params_, None)
    return ctx.consts[[e.path for e in cd.entries].index("b")]


def check_block(block: sb.Block, c: object, t: float, x: list[float] | None, u: tuple[list[float], ...]) -> None:
    """scalar_output/scalar_update and output/update for a batch of one against row 0 of a batch of two."""
    other = [np.asarray(v) * 0.5 + 0.25 for v in u]  # a different second member: the vectorised path
    u2 = tuple(np.array([v, o]) for v, o in zip(u, other))
    x2 = None if x is None else np.array([x, np.asarray(x) * 0.5])
    assert block.scalar_ready(c)
    ref = block.output(t, x2, u2, c)
    got = block.scalar_output(t, x, c, *u)
    one = block.output(t, None if x is None else np.array([x]), tuple(np.array([v]) for v in u), c)
    assert len(got) == len(ref) == len(one)
    for g, o, r in zip(got, one, ref):
        r0 = np.broadcast_to(r, (2, *np.shape(r)[1:]))[0]
        assert same_bits(g, r0.reshape(-1)), (type(block).__name__, g, r0)
        assert same_bits(o, r0[None]), (type(block).__name__, o, r0)
    if x is not None:
        ref_x = block.update(t, x2, u2, c)[0]
        assert same_bits(block.scalar_update(t, x, c, *u), ref_x)
        assert same_bits(block.update(t, np.array([x]), tuple(np.array([v]) for v in u), c), ref_x[None])


def test_drive_plant_scalar_step_is_bit_identical() -> None:
    rng = np.random.default_rng(1)
    block = DrivePlant(q_min=[0.0, -1.0, -1.0, -1.0], q_max=[2.0, 1.0, 1.0, 1.0])
    c = consts_of(block, {"w_cmd": 4, "v_noise": 4}, {"b.q0": [1.0, 0.0, 0.0, 0.0]})
    for i in range(400):
        w = rng.normal(0.0, 1.0, 4).tolist()
        q = rng.uniform(-1.02, 1.02, 4).tolist()  # some at or beyond a limit
        sat = rng.integers(0, 2, 4).astype(float).tolist()
        x = w + q + sat
        w_cmd = (rng.normal(0.0, 0.3, 4) * 10.0 ** rng.integers(-2, 2, 4)).tolist()  # some saturate
        if i % 50 == 0:
            w_cmd[i % 4] = float("nan")  # NaN propagates as in numpy
        if i % 37 == 0:
            w_cmd[(i + 1) % 4], x[(i + 2) % 4] = -0.0, -0.0
        check_block(block, c, 0.0, x, (w_cmd, rng.normal(0.0, 0.01, 4).tolist()))


def test_sensor_and_controller_scalar_steps_are_bit_identical() -> None:
    rng = np.random.default_rng(2)
    enc, absolute, fk = Encoder(), EncoderToAbsolute(), ForwardKinematics()
    c_enc, c_abs, c_fk = consts_of(enc, {"q": 4}), consts_of(absolute, {"q_enc": 4}), consts_of(fk, {"q": 4})
    ft = FTSensor(ranges=[5.0, 5.0, 20.0], noise_std=[0.5, 0.5, 1.0])
    c_ft = consts_of(ft, {"f_true": 3})
    ft_lp = FTSensor(cutoff=20.0, bias=[0.1, -0.2, 0.3])
    c_ft_lp = consts_of(ft_lp, {"f_true": 3})
    adm = Admittance(M=[100.0, 50.0, 20.0], B=[100.0, 80.0, 30.0])
    c_adm = consts_of(adm, {"f_d": 3, "f_s": 3})
    adm_tustin = Admittance(method="tustin")  # with a direct term
    c_tustin = consts_of(adm_tustin, {"f_d": 3, "f_s": 3})
    pc = PCompensation()
    c_pc = consts_of(pc, {"w_cmd": 4, "q": 4})
    ideal = IdealKinematicPlant()
    c_ideal = consts_of(ideal, {"w_cmd": 4})
    for i in range(300):
        q = np.concatenate((rng.uniform(0.0, 2.0, 1), rng.uniform(-7.0, 7.0, 3))).tolist()
        t = 1e-3 * i
        check_block(enc, c_enc, t, None, (q,))
        check_block(absolute, c_abs, t, None, (rng.normal(0.0, 0.1, 4).tolist(),))
        check_block(fk, c_fk, t, None, (q,))
        f = (rng.normal(0.0, 4.0, 3) * 10.0 ** rng.integers(-1, 2, 3)).tolist()  # some clip
        check_block(ft, c_ft, t, [0.0, 0.0, 0.0], (f,))
        check_block(ft_lp, c_ft_lp, t, rng.normal(0.0, 1.0, 3).tolist(), (f,))
        x6 = rng.normal(0.0, 1.0, 6).tolist()
        check_block(adm, c_adm, t, x6, (rng.normal(0.0, 1.0, 3).tolist(), f))
        check_block(adm_tustin, c_tustin, t, x6, (rng.normal(0.0, 1.0, 3).tolist(), f))
        check_block(pc, c_pc, t, rng.normal(0.0, 1.0, 4).tolist(), (rng.normal(0.0, 1.0, 4).tolist(), q))
        check_block(ideal, c_ideal, t, q, (rng.normal(0.0, 1.0, 4).tolist(),))
    nan_q = [0.5, float("nan"), 0.1, 0.2]
    check_block(enc, c_enc, 0.0, None, (nan_q,))  # math.floor refuses NaN: the numpy path answers
    with pytest.raises(ValueError, match="q contains non-finite values"):
        fk.scalar_output(0.0, None, c_fk, nan_q)


@pytest.mark.parametrize("pinv", ["exact", "damped"])
@pytest.mark.parametrize("form", ["sum", "softmin"])
@pytest.mark.parametrize("mode", ["segment", "paper"])
def test_scalar_velocity_command_is_bit_identical(mode: str, form: str, pinv: str) -> None:
    """Random configurations (a sixth near a singularity, which the scalar path leaves to numpy)."""
    rng = np.random.default_rng([9, len(mode), len(form), len(pinv)])
    block = VelocityCommand(
        mode=mode, subtask_form=form, pinv_method=pinv, U=[1.0, 0.5, 2.0], kg=4.0, center=(0.6, 0.3), radius=0.2
    )
    c = consts_of(block, {"x_d": 3, "v_d": 3, "q": 4})
    left = 0
    for _ in range(300):
        th = rng.uniform(-np.pi, np.pi, 3)
        if rng.random() < 0.15:  # wrist and elbow nearly aligned: ill-conditioned
            th[1:] = rng.choice([0.0, np.pi], 2) + rng.normal(0.0, 1e-3, 2)
        q = np.concatenate((rng.uniform(0.0, 2.0, 1), th))
        x_d = kin.forward_kinematics(q) + rng.normal(0.0, 0.02, 3)
        u = (x_d.tolist(), rng.normal(0.0, 0.05, 3).tolist(), q.tolist())
        cache = block._fast_cache_of(c)
        left += av._velocity_command_scalar(u[2], u[0], u[1], cache[3], cache[2]) is None
        arrays = tuple(np.array([v]) for v in u)
        try:
            ref = block._vectorised(*arrays, c, cache)  # the numpy path, as a batch would take it
        except kin.SingularConfigurationError as exc:
            with pytest.raises(kin.SingularConfigurationError, match=str(exc)):
                block.scalar_output(0.0, None, c, *u)
            continue
        for got, one, r in zip(block.scalar_output(0.0, None, c, *u), block.output(0.0, None, arrays, c), ref):
            assert same_bits(got, np.ravel(r)) and same_bits(one, r)
    assert 0 < left < 150  # both the scalar path and its fallback were exercised


def test_batch_members_do_not_take_the_scalar_path() -> None:
    block = VelocityCommand()
    assert not block.scalar_ready(consts_of(block, {"x_d": 3, "v_d": 3, "q": 4}, {"b.gamma": sb.Batch([2.0, 3.0])}))
    plant = DrivePlant()
    assert not plant.scalar_ready(consts_of(plant, {"w_cmd": 4, "v_noise": 4}, {"b.tau": sb.Batch([0.01, 0.02])}))


def run_both(d: sb.Diagram, monkeypatch: pytest.MonkeyPatch, t_end: float, **kw: object) -> tuple:
    """The same run through the scalar loop and through the array loop."""
    calls = []
    vc = d["vc"]
    original = vc.scalar_output
    monkeypatch.setattr(vc, "scalar_output", lambda *a: calls.append(1) or original(*a), raising=False)
    scalar = d.simulate(t_end, **kw)
    assert len(calls) > 0.3 * t_end * 1000  # the scalar loop ran (all but the checked first tick)
    monkeypatch.setattr(codegen, "SCALAR_LOOP", False)
    calls.clear()
    array = d.simulate(t_end, **kw)
    assert not calls
    return scalar, array


@pytest.mark.parametrize("decimation", [1, 7])
def test_scalar_loop_reproduces_the_array_loop(monkeypatch: pytest.MonkeyPatch, decimation: int) -> None:
    """Every signal of the full admittance loop, over two chunks of the run (4096 ticks each)."""
    scalar, array = run_both(shad_loop(), monkeypatch, 5.0, inputs={"f_human": f_human}, decimation=decimation)
    assert scalar.names == array.names and len(scalar.names) > 15
    for name in array.names:
        assert same_bits(scalar[name], array[name]), name
    assert np.max(np.abs(scalar["vc.f"])) > 1e-4  # the avoidance acts


def test_batched_members_equal_their_scalar_single_runs() -> None:
    batch = {"adm.M": sb.Batch([100.0, 40.0]), "vc.gamma": sb.Batch([3.0, 2.0]), "robot/ft.seed": sb.Batch([0.0, 5.0])}
    d = shad_loop()
    res = d.simulate(1.5, inputs={"f_human": f_human}, params=batch, log=["vc.w_cmd", "vc.f", "vc.D", "q_abs"])
    for m in range(2):
        one = d.simulate(
            1.5,
            inputs={"f_human": f_human},
            params={k: v.values[m] for k, v in batch.items()},
            log=["vc.w_cmd", "vc.f", "vc.D", "q_abs"],
        )
        for name in one.names:
            assert same_bits(res[name][m], one[name]), (m, name)


def test_scalar_loop_errors_name_the_block_as_the_array_loop_does(monkeypatch: pytest.MonkeyPatch) -> None:
    """A target out of reach stretches the arm: the exact pseudo-inverse refuses, naming the block."""
    d = sb.Diagram("reach", dt=1e-3)
    d.add("vc", VelocityCommand(Kp=20.0, min_manipulability=0.3))  # (1.09 m^2 at the start)
    d.add("plant", IdealKinematicPlant(q0=params.TH_I))
    d.add("vd", sb.Constant([0.0, 0.0, 0.0]))
    d.connect("vd", "vc.v_d")
    d.connect("plant.q", "vc.q")
    d.connect("vc.w_cmd", "plant.w_cmd")
    d.export_input("x_d", "vc.x_d")
    messages = []
    for scalar in (True, False):
        monkeypatch.setattr(codegen, "SCALAR_LOOP", scalar)
        with pytest.raises(SimulationError, match=r"block 'vc' \(VelocityCommand\) raised SingularConfiguration"):
            d.simulate(5.0, inputs={"x_d": [3.0, 0.0, 0.5]})
        with pytest.raises(SimulationError) as singular:
            d.simulate(5.0, inputs={"x_d": [3.0, 0.0, 0.5]})
        nan_after = {"x_d": lambda t: np.where(np.asarray(t)[..., None] < 0.3, 1.0, np.nan) * [1.0, 1.0, 0.5]}
        with pytest.raises(SimulationError, match=r"block 'vc' .* at tick 300 ") as nan:
            d.simulate(1.0, inputs=nan_after)
        messages.append((str(singular.value), str(nan.value)))
    assert messages[0] == messages[1]


def test_scalar_loop_holds_the_outputs_of_slower_blocks(monkeypatch: pytest.MonkeyPatch) -> None:
    """A velocity command every 3 ms on a 1 ms plant, logged with decimation 2."""
    d = sb.Diagram("multirate", dt=1e-3)
    vc = d.add("vc", VelocityCommand(subtask_form="softmin", pinv_method="damped"))
    vc.sample_period = 3e-3
    d.add("plant", IdealKinematicPlant(q0=params.TH_I))
    d.add("vd", sb.Constant([0.02, -0.01, 0.0]))
    d.connect("vd", "vc.v_d")
    d.connect("plant.q", "vc.q")
    d.connect("vc.w_cmd", "plant.w_cmd")
    d.export_input("x_d", "vc.x_d")
    x0 = kin.forward_kinematics(np.array(params.TH_I))
    inputs = {"x_d": lambda t: x0 + np.array([0.02, -0.01, 0.0]) * np.asarray(t)[..., None]}
    scalar, array = run_both(d, monkeypatch, 0.5, inputs=inputs, decimation=2)
    held = scalar["vc.w_cmd"]
    assert np.array_equal(held[0], held[1]) and not np.array_equal(held[1], held[2])  # ticks 0, 2 | 4
    for name in array.names:
        assert same_bits(scalar[name], array[name]), name
