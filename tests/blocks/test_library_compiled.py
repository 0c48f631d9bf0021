"""The new blocks compiled (C) against interpreted, batched and not, and in exported FMUs (FMI 2 and 3).

One diagram uses every block of the PID, nonlinear, lookup, logic, timing and selection modules
(``every_block.py``). Every logged signal of the compiled run equals the interpreted one bit for
bit, except the MathFunction outputs whose libm and numpy SIMD kernels differ by an ulp (held
to 1e-12).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from block_harness import compiled_cache  # noqa: F401  (autouse)
from every_block import every_block_diagram

import shad_blocks as sb
from shad_blocks.cgen import C_EMITTERS

NEW_BLOCKS = [
    sb.PID, sb.Derivative, sb.Switch, sb.Relay, sb.Lookup1D, sb.Lookup2D, sb.MinMax, sb.Abs, sb.Sign,
    sb.MathFunction, sb.Clock, sb.Memory, sb.Counter, sb.TransportDelay, sb.RelationalOperator,
    sb.LogicalOperator, sb.Selector, sb.Concatenate,
]  # fmt: skip


def _compare(ref: sb.Results, got: sb.Results) -> float:
    assert got.meta["mode"] == "compiled"
    assert got.names == ref.names
    worst = 0.0
    for name in ref.names:
        a, b = ref[name], got[name]
        assert a.shape == b.shape, name
        if name.startswith("f_"):  # MathFunction: libm against numpy's kernels
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-12, err_msg=name)
        else:
            np.testing.assert_array_equal(b, a, err_msg=name)
        worst = max(worst, float(np.max(np.abs(a - b))))
    return worst


def test_every_new_block_is_in_the_diagram_and_has_a_c_emitter() -> None:
    d = every_block_diagram()
    used = {type(b) for b in d.compile().plan.leaves.values()}
    assert set(NEW_BLOCKS) <= used
    assert all(cls in C_EMITTERS for cls in NEW_BLOCKS)


def test_compiled_equals_interpreted() -> None:
    d = every_block_diagram()
    ref = d.simulate(1.0, mode="interpreted")
    got = d.simulate(1.0, mode="compiled")
    assert _compare(ref, got) <= 1e-12
    # the run exercises the branches: the relay switches, both PIDs saturate, the counters count (1 + two
    # rising edges of the 2 Hz sine through 0.1; the tick counter wraps at 37)
    assert set(np.unique(ref["relay"])) == {2.0, -1.0}
    assert (
        ref["pid"].max() == 1.5
        and ref["pid_clamp"].min() == -0.5
        and ref["edges"][-1] == 3.0
        and ref["ticks"].max() == 37.0
    )


def test_batched_compiled_equals_interpreted_and_the_single_runs() -> None:
    kps, ons = [0.5, 2.0, 8.0], [0.1, 0.3, 0.9]
    tables = [[0.0, 1.0, 4.0, 9.0], [1.0, 0.0, 1.0, 0.0], [-1.0, 2.0, 2.0, 5.0]]
    d = every_block_diagram(kp=sb.Batch(kps), table=sb.Batch(tables), on_point=sb.Batch(ons))
    ref = d.simulate(0.5, mode="interpreted")
    got = d.simulate(0.5, mode="compiled")
    assert _compare(ref, got) <= 1e-12
    assert ref.batched
    for i in (0, 2):
        single = every_block_diagram(kp=kps[i], table=tables[i], on_point=ons[i]).simulate(0.5, mode="compiled")
        for name in ("pid", "lut", "relay", "xor", "sw0"):
            np.testing.assert_array_equal(got[name][i], single[name], err_msg=name)
    assert not np.array_equal(got["pid"][0], got["pid"][2])


def test_every_block_in_lanes_equals_member_by_member(monkeypatch: pytest.MonkeyPatch) -> None:
    """A batch of 19 (a group of 16 and one of 3 lanes): the lanes give the member loop's bits, every signal."""
    from shad_blocks.cgen import run as crun

    n = 19
    kps = np.linspace(0.5, 8.0, n)
    ons = np.linspace(0.1, 0.9, n)
    tables = [[0.0, 1.0, 4.0, float(i)] for i in range(n)]
    d = every_block_diagram(kp=sb.Batch(kps), table=sb.Batch(tables), on_point=sb.Batch(ons))
    runs = {}
    for loop in ("lanes", "members"):
        monkeypatch.setattr(crun, "BATCH_LOOP", loop)
        runs[loop] = d.simulate(0.3, mode="compiled")
        assert runs[loop].meta["batch_loop"] == loop
    for name in runs["members"].names:
        np.testing.assert_array_equal(runs["lanes"][name], runs["members"][name], err_msg=name)
    assert not np.array_equal(runs["lanes"]["pid"][0], runs["lanes"]["pid"][-1])


def test_parameters_set_at_run_time_in_c_never_recompile() -> None:
    d = every_block_diagram()
    params = {"pid.kp": 4.0, "pid.kd": 0.0, "lut.table": [0.0, -1.0, 1.0, 3.0], "relay.on_point": 0.6}
    ref = d.simulate(0.3, mode="interpreted", params=params)
    got = d.simulate(0.3, mode="compiled", params=params)
    _compare(ref, got)
    with pytest.raises(
        sb.ParameterError, match=r"block 'relay' \(Relay\): parameter 'off_point' must be <= 'on_point'"
    ):
        d.simulate(0.3, mode="compiled", params={"relay.on_point": -0.5})


def _pid_loop() -> sb.Diagram:
    d = sb.Diagram("pid_loop", dt=1e-3)
    d.add("pid", sb.PID(kp=2.0, ki=4.0, kd=0.05, n=100.0, lower=-1.0, upper=1.0, anti_windup="back_calculation"))
    d.add("lut", sb.Lookup1D([-1.0, 0.0, 1.0], [-2.0, 0.0, 1.0]))
    d.add("plant", sb.Integrator())
    d.add("delay", sb.TransportDelay(delay=0.0025))
    d.export_input("r", "pid.r")
    d.connect("delay", "pid.y")
    d.connect("pid", "lut")
    d.connect("lut", "plant")
    d.connect("plant", "delay")
    d.export_output("y", "plant.y")
    d.export_output("u", "pid.u")
    return d


@pytest.mark.parametrize("version", [2, 3])
def test_pid_coefficients_are_tunable_in_an_exported_fmu(version: int, tmp_path: Path) -> None:
    shad_fmi = pytest.importorskip("shad_fmi")
    d = _pid_loop()
    path = shad_fmi.export_fmu(d, tmp_path / f"pid{version}.fmu", version)
    n = 600
    r = np.where(np.arange(n + 1) < 50, 0.0, 0.8)
    tuned = {"pid.kp": 5.0, "pid.ki": 1.0, "pid.upper": 0.7, "lut.table": [-1.0, 0.0, 2.0]}
    ref = d.simulate(n * 1e-3, inputs={"r": r}, params=tuned)
    m = sb.Diagram("importer", dt=1e-3)
    m.add("fmu", sb.FMU(str(path)))
    m.export_input("r", "fmu.r")
    m.export_output("y", "fmu.y")
    got = m.simulate(n * 1e-3, inputs={"r": r}, params={"fmu." + k.replace(".", "_"): v for k, v in tuned.items()})
    np.testing.assert_allclose(got["y"], ref["y"], rtol=0, atol=1e-12)
    untuned = d.simulate(n * 1e-3, inputs={"r": r})
    assert np.max(np.abs(untuned["y"] - ref["y"])) > 1e-2  # the tuned values did change the run


def test_every_new_block_round_trips_through_a_diagram_file(tmp_path: Path) -> None:
    # non-default, batched constructor arguments: the blocks are rebuilt from their plain-data keywords
    d = every_block_diagram(kp=sb.Batch([0.5, 2.0]), table=sb.Batch([[0.0, 1.0, 4.0, 9.0], [1.0, 0.0, 1.0, 0.0]]))
    d.save(tmp_path / "every.json")
    loaded = sb.load_diagram(tmp_path / "every.json")
    ref, got = d.simulate(0.3, mode="interpreted"), loaded.simulate(0.3, mode="interpreted")
    assert got.names == ref.names
    for name in ref.names:
        np.testing.assert_array_equal(got[name], ref[name], err_msg=name)
