"""Lanes inner: a compiled batch's members as the inner loop of each block (issue 20).

``shad_blocks.cgen.lanes`` rewrites each block's member code for a struct of
arrays over 16 members; blocks whose code cannot be rewritten run their own
code on each member's struct within the lanes. The members are independent and
run the same statements in the same order, so a batch in lanes must give the
same bits as member by member, and the same first failure with the same
message. Checked here against the member-by-member loop
(``BATCH_LOOP = "members"``) and the interpreter, at batch sizes around the
group size, on one and two threads, over several calls of the C loop.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import control
import numpy as np
import pytest

import shad_blocks as sb
from shad_blocks.cgen import lanes as cl
from shad_blocks.cgen import run as crun


@pytest.fixture(autouse=True, scope="module")
def _cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    mp = pytest.MonkeyPatch()
    mp.setenv("SHAD_BLOCKS_CACHE_DIR", str(tmp_path_factory.mktemp("compiled_cache")))
    yield
    mp.undo()


# -- the rewrite of one line -----------------------------------------------------------
@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("m->S[3] = m->P[0] * m->X[1];", "m->S[3][l_] = m->P[0][l_] * m->X[1][l_];"),
        ("m->S[4 + (i)] = m->K[m->U[2] % 3];", "m->S[4 + (i)][l_] = m->K[m->U[2][l_] % 3][l_];"),
        ("const double on = (kh >= m->K[0]) ? 1.0 : 0.0;", "const double on = (kh >= m->K[0][l_]) ? 1.0 : 0.0;"),
        ("if (!m->sh[2] && m->tick > 0) m->X[0] += 1.0;", "if (!m->sh[2] && m->tick > 0) m->X[0][l_] += 1.0;"),
        ("const int b = m->P[1] == 2.0 && m->started;", "const int b = m->P[1][l_] == 2.0 && m->started;"),
        ("const int c = m->S[0] > 0.0 &&m->S[1] < 1.0;", "const int c = m->S[0][l_] > 0.0 &&m->S[1][l_] < 1.0;"),
    ],
)
def test_member_code_rewrites_to_one_row_of_lanes_per_value(line: str, expected: str) -> None:
    assert cl.lane_statement(line) == (expected, "")


@pytest.mark.parametrize(
    ("line", "why"),
    [
        ("sb_lti(&m->X[0], 2);", "it passes a pointer into m->X"),
        ('if (!(x > 0.0)) { snprintf(m->msg, sizeof m->msg, "bad"); return 1; }', "can fail the run"),
        ("m->K[3] = 2.0 * m->P[0];", "it writes m->K"),
        ("m->U[0]++;", "it writes m->U"),
        ("helper(m, 3);", "it passes the model struct itself"),
        ("m->XC[0] = 1.0;", "it uses m->XC"),
        ("memcpy(y, m->S + 4, 16);", "it uses m->S as an array"),
    ],
)
def test_member_code_that_cannot_run_in_lanes_says_why(line: str, why: str) -> None:
    code, reason = cl.lane_statement(line)
    assert code == ""
    assert why in reason


def test_a_run_time_check_becomes_a_lane_flag() -> None:
    check = (
        'if (!(m->S[2] > 0.0)) { snprintf(m->msg, sizeof m->msg, "block \'log\' (MathFunction): " "log of %g is '
        'undefined at tick %lld (t = %g s)", m->S[2], (long long)k, (double)k * SB_DT); return 1; }'
    )
    assert cl.lane_check(check) == ("f_[l_] |= (int64_t)((!(m->S[2][l_] > 0.0)));", "")
    assert cl.lane_check("m->S[1] = 2.0;") is None
    assert cl.lane_check("if (m->S[0] > 1.0) return 1;") is None  # not a CBlock.fail: stays a plain statement
    assert "can fail the run" in cl.lane_statement("if (m->S[0] > 1.0) return 1;")[1]
    assert "pointer into m->K" in cl.lane_check(check.replace("m->S[2] > 0.0", "f(&m->K[0])"))[1]


# -- whole runs ------------------------------------------------------------------------
def mixed(kp: object = 5.0, slope: object = 1.0, seed: object = 3) -> sb.Diagram:
    """Blocks that run in lanes (sources, sums, gains, LTI, a lookup table, delays, noise, a slow block, log
    with its check) and blocks that run member by member within them (a time table: a helper on whole
    vectors; a lookup table that fails outside its breakpoints: a check before a computed index)."""
    d = sb.Diagram("lanes_mixed", dt=1e-3)
    d.add("sine", sb.Sine(amplitude=2.0, frequency=1.0))
    d.add("noise", sb.WhiteNoise(std=0.5, seed=seed))
    d.add("slow", sb.WhiteNoise(std=1.0, seed=11, sample_period=3e-3))
    d.add("ramp", sb.Ramp(slope=slope, t_start=0.0, initial=0.2))
    d.add("table", sb.FromArray([0.0, 0.1, 0.25, 0.4], [0.0, 1.0, -2.0, 0.5], interpolation="linear"))
    d.add("sum", sb.Sum("++++"))
    d.add("lag", sb.TransferFunction(control.tf([1.0, 2.0], [0.05, 0.6, 1.0])))
    d.add("kp", sb.Gain(kp))
    d.add("lut", sb.Lookup1D(breakpoints=[-3.0, 0.0, 1.0, 3.0], table=[1.0, 0.0, 2.0, -1.0]))
    d.add("strict", sb.Lookup1D(breakpoints=[-3.0, 3.0], table=[0.0, 1.0], extrapolation="error"))
    d.add("log", sb.MathFunction("log"))
    d.add("delay", sb.UnitDelay())
    d.add("sat", sb.Saturation(lower=-0.5, upper=0.5))
    d.add("u", sb.Sum("++"))
    d.connect("sine", "sum.u1")
    d.connect("noise", "sum.u2")
    d.connect("slow", "sum.u3")
    d.connect("table", "sum.u4")
    d.connect("sum", "lag")
    d.connect("lag", "kp")
    d.connect("kp", "lut")
    d.connect("ramp", "log")
    d.connect("sine", "strict")
    d.connect("lut", "delay")
    d.connect("delay", "sat")
    d.export_input("f", "u.u1")
    d.connect("sat", "u.u2")
    return d


SIGNALS = ["sum", "lag", "kp", "lut", "strict", "log", "delay", "sat", "u"]


def _run(d: sb.Diagram, loop: str, t_end: float, monkeypatch: pytest.MonkeyPatch, **kw: object) -> sb.Results:
    monkeypatch.setattr(crun, "BATCH_LOOP", loop)
    return d.simulate(t_end, mode="compiled", log=SIGNALS, **kw)


@pytest.mark.parametrize("n", [3, 4, 15, 16, 17, 35])
@pytest.mark.parametrize("threads", [1, 2])
def test_a_batch_in_lanes_equals_member_by_member_to_the_bit(
    n: int, threads: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(crun, "THREADS", threads)
    kps = np.linspace(0.5, 9.0, n)
    d = mixed(kp=sb.Batch(kps), seed=sb.Batch(np.arange(n) + 1))
    # an input given per member (batch axis second) and the progress bar's chunks: several calls of the loop
    f = np.sin(np.arange(601)[:, None] * 1e-3 * (1.0 + np.arange(n)[None, :]))
    lanes = _run(d, "lanes", 0.6, monkeypatch, inputs={"f": f}, progress=False)
    members = _run(d, "members", 0.6, monkeypatch, inputs={"f": f})
    assert lanes.meta["batch_loop"] == ("lanes" if n >= 4 else "members")
    assert members.meta["batch_loop"] == "members"
    for name in SIGNALS:
        np.testing.assert_array_equal(lanes[name], members[name], err_msg=name)
    ref = d.simulate(0.6, mode="interpreted", log=SIGNALS, inputs={"f": f})
    for name in SIGNALS:
        np.testing.assert_allclose(lanes[name], ref[name], rtol=1e-12, atol=1e-12, err_msg=name)
    # the members differ (the check above is not between copies of one member)
    assert lanes["kp"].shape == (n, 601)
    assert not np.array_equal(lanes["kp"][0], lanes["kp"][-1])


def test_state_carries_over_between_calls_of_the_loop(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Streaming to files runs the loop in chunks: each call gathers the members into lanes and scatters back."""
    n = 20
    d = mixed(kp=sb.Batch(np.linspace(1.0, 4.0, n)))
    f = np.zeros(2001)
    whole = _run(d, "lanes", 2.0, monkeypatch, inputs={"f": f})
    chunked = _run(d, "lanes", 2.0, monkeypatch, inputs={"f": f}, log_to=tmp_path / "run", progress=True)
    for name in SIGNALS:
        np.testing.assert_array_equal(np.asarray(chunked[name]), whole[name], err_msg=name)


@pytest.mark.parametrize("t_end", [0.5, 1.5])  # one block of ticks (one group's struct at a time), several
def test_the_first_failure_and_its_message_are_the_member_loops(monkeypatch: pytest.MonkeyPatch, t_end: float) -> None:
    # log(ramp): ramp = 0.2 + slope * t crosses zero at t = -0.2 / slope for a negative slope. Members 21 and
    # 5 cross first (same tick), in different lane groups and on different threads; member 30 later.
    n = 40
    slopes = np.full(n, 1.0)
    slopes[[5, 21]] = -2.0  # 0.2 - 2 t <= 0 from t = 0.1 s
    slopes[30] = -1.0
    monkeypatch.setattr(crun, "THREADS", 2)
    d = mixed(slope=sb.Batch(slopes))
    messages = []
    for loop in ("lanes", "members"):
        monkeypatch.setattr(crun, "BATCH_LOOP", loop)
        with pytest.raises(sb.SimulationError) as err:
            d.simulate(t_end, mode="compiled", inputs={"f": 0.0})
        messages.append(str(err.value))
    assert messages[0] == messages[1]
    assert "block 'log' (MathFunction)" in messages[0] and "[batch member 5]" in messages[0]
    assert "tick 100 " in messages[0] or "tick 101 " in messages[0]
    # and the run after a failure in lanes is unaffected (the template, the library)
    monkeypatch.setattr(crun, "BATCH_LOOP", "lanes")
    ok = mixed(slope=sb.Batch(np.full(n, 1.0))).simulate(0.2, mode="compiled", inputs={"f": 0.0}, log=["log"])
    np.testing.assert_allclose(ok["log"][:, -1], np.log(0.2 + 0.2), rtol=1e-15)


def test_the_results_say_how_the_members_ran(monkeypatch: pytest.MonkeyPatch) -> None:
    d = mixed(kp=sb.Batch([1.0, 2.0, 3.0, 4.0, 5.0]))
    res = _run(d, "lanes", 0.01, monkeypatch, inputs={"f": 0.0})
    assert res.meta["batch_loop"] == "lanes"
    note = res.meta["batch_loop_note"]
    assert "member by member within the lanes" in note
    assert "'table' (FromArray) (it passes a pointer into m->K" in note
    assert "'strict' (Lookup1D) (it has a run-time check and computed indices)" in note
    assert "'lag'" not in note and "'kp'" not in note and "'lut'" not in note and "'log'" not in note
    two = _run(mixed(kp=sb.Batch([1.0, 2.0])), "lanes", 0.01, monkeypatch, inputs={"f": 0.0})
    assert two.meta["batch_loop"] == "members" and "fewer than 4 members" in two.meta["batch_loop_note"]
    # one run is not a batch: nothing to say
    assert "batch_loop" not in _run(mixed(), "lanes", 0.01, monkeypatch, inputs={"f": 0.0}).meta


def test_auto_runs_lanes_only_when_every_block_does(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(crun, "BATCH_LOOP", "auto")
    kps = sb.Batch([1.0, 2.0, 3.0, 4.0, 5.0])
    with_members = mixed(kp=kps).simulate(0.01, mode="compiled", inputs={"f": 0.0}, log=["u"])
    assert with_members.meta["batch_loop"] == "members"
    assert "BATCH_LOOP = 'lanes' runs them so" in with_members.meta["batch_loop_note"]
    assert "'table' (FromArray)" in with_members.meta["batch_loop_note"]
    d = sb.Diagram("all_lanes", dt=1e-3)
    d.add("noise", sb.WhiteNoise(std=1.0, seed=sb.Batch([1, 2, 3, 4, 5])))
    d.add("lag", sb.TransferFunction(control.tf([1.0], [0.05, 1.0])))
    d.add("kp", sb.Gain(kps))
    d.connect("noise", "lag")
    d.connect("lag", "kp")
    all_lanes = d.simulate(0.2, mode="compiled", log=["kp"])
    assert all_lanes.meta["batch_loop"] == "lanes" and all_lanes.meta["batch_loop_note"] == ""
    ref = d.simulate(0.2, mode="interpreted", log=["kp"])
    np.testing.assert_array_equal(all_lanes["kp"], ref["kp"])


def test_continuous_states_keep_the_member_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    d = sb.Diagram("lanes_continuous", dt=1e-3)
    d.add("step", sb.Step(amplitude=1.0, t_step=0.0))
    d.add("plant", sb.TransferFunction(control.tf([1.0], [0.1, 1.0]), method="continuous"))
    d.add("kp", sb.Gain(sb.Batch([1.0, 2.0, 3.0, 4.0, 5.0])))
    d.connect("step", "plant")
    d.connect("plant", "kp")
    monkeypatch.setattr(crun, "BATCH_LOOP", "lanes")
    res = d.simulate(0.05, mode="compiled", log=["kp"])
    assert res.meta["batch_loop"] == "members"
    assert "continuous states" in res.meta["batch_loop_note"] and "'plant'" in res.meta["batch_loop_note"]
    ref = d.simulate(0.05, mode="interpreted", log=["kp"])
    np.testing.assert_allclose(res["kp"], ref["kp"], rtol=1e-12, atol=1e-15)


def test_an_unknown_batch_loop_is_refused_by_name(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(crun, "BATCH_LOOP", "simd")
    with pytest.raises(ValueError, match=r"BATCH_LOOP = 'simd': use 'auto', 'lanes' or 'members'"):
        mixed(kp=sb.Batch([1.0, 2.0, 3.0, 4.0])).simulate(0.01, mode="compiled", inputs={"f": 0.0})


def test_the_lane_code_is_compiled_only_for_a_batch_that_runs_in_lanes(monkeypatch: pytest.MonkeyPatch) -> None:
    """A single run (or a stepper) and a batch share one source without the lane code; a batch that runs
    in lanes gets the variant with it, built once; BATCH_LOOP = 'lanes' builds it for a model with blocks
    that would run member by member within the lanes, 'auto' does not."""
    from shad_blocks.core.plan import plan_of

    d = sb.Diagram("all_lanes_source", dt=1e-3)
    d.add("sine", sb.Sine(amplitude=1.0, frequency=1.0))
    d.add("kp", sb.Gain(2.0))
    d.connect("sine", "kp")
    plan = plan_of(d.compile())
    single, _ = crun.prepared(plan, None, None)
    batch, _ = crun.prepared(plan, {"kp.k": sb.Batch([1.0, 2.0, 3.0, 4.0])}, None)
    lane_fn = "static int sb_outputs_lanes("
    assert single.source == batch.source and lane_fn not in single.source and not single.gm.has_lanes
    assert single.gm.lane_blocker == "" and not single.gm.lanes_per_member  # it could run in lanes
    monkeypatch.setattr(crun, "BATCH_LOOP", "auto")
    assert crun.for_batch_loop(plan, single) is single  # one member: no lanes
    variant = crun.for_batch_loop(plan, batch)
    assert variant is not batch and variant.gm.has_lanes and lane_fn in variant.source
    assert crun.for_batch_loop(plan, batch) is variant  # built once
    monkeypatch.setattr(crun, "BATCH_LOOP", "members")
    assert crun.for_batch_loop(plan, batch) is batch

    mplan = plan_of(mixed().compile())
    mbatch, _ = crun.prepared(mplan, {"kp.k": sb.Batch([1.0, 2.0, 3.0, 4.0])}, None)
    assert mbatch.gm.lanes_per_member
    monkeypatch.setattr(crun, "BATCH_LOOP", "auto")
    assert crun.for_batch_loop(mplan, mbatch) is mbatch
    monkeypatch.setattr(crun, "BATCH_LOOP", "lanes")
    forced = crun.for_batch_loop(mplan, mbatch)
    assert forced.gm.has_lanes and lane_fn in forced.source and "sb_member_output_" in forced.source
