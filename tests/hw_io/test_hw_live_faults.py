"""Fault injection on the fake Q8-USB: every safety trigger, checked from the recorded log.

Each test runs the live admittance controller on the fake card (virtual
clock: deterministic, as fast as the code), injects one fault at tick
``K`` from the runner's ``on_tick`` hook, and checks with
:func:`hw_rig.check_stop`: which trigger stopped the run and how many ticks
after the fault, that the command ramped to exactly zero in ``ramp_ticks - 1``
ticks from the trip, that the drives were disabled after the hold, that the
log holds every tick to the end, and that the card's outputs are at 0 V
with the enable line high.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hw_rig import Rig, check_stop, controller, make_rig, safety
from shad_diagrams.controllers import admittance_controller
from shad_hw.runner import LiveRun, run_live
from shad_hw.safety import Trigger

import shad_blocks as sb
from shad_blocks.shad import params as P

K = 150  # tick of the injected fault
TH = np.array(P.TH_I)


def live(
    tmp: Path,
    inject: Callable[[Rig, LiveRun], None] | None = None,
    *,
    force: Any = (20.0, 0.0, 0.0),
    duration: float = 0.4,
    diagram: Any = controller,
    rig: Rig | None = None,
    at: int = K,
    every: range | None = None,
    **safety_kw: Any,
) -> tuple[Rig, Any]:
    r = rig if rig is not None else make_rig(force=force)
    ticks = set(every) if every is not None else {at}

    def on_tick(k: int, run: LiveRun) -> None:
        if inject is not None and k in ticks:
            inject(r, run)

    res = run_live(diagram, r.backend, duration, tmp, safety=safety(**safety_kw), on_tick=on_tick)
    return r, res


def test_normal_end_runs_the_same_stop_sequence(tmp_path: Path) -> None:
    r, res = live(tmp_path)
    assert res.normal and res.outputs_safe
    log = check_stop(res, Trigger.END, inject=400, max_detect=0, card=r.card)
    assert np.abs(log["w_out"][399]).max() > 1e-3  # it was moving when the stop began
    assert "normal end after 400 ticks" in res.message() and "safe state" in res.message()
    assert (tmp_path / "timing.json").exists() and (tmp_path / "run.json").exists()


def test_s1_limit(tmp_path: Path) -> None:
    # F_S = +80 N in z: the admittance moves the handle down; s1's lower limit is 1 mm below the start
    def push(r: Rig, run: LiveRun) -> None:
        r.plant.force[:] = [0.0, 0.0, 80.0]

    r, res = live(tmp_path, push, force=(0.0, 0.0, 0.0), q_min=(TH[0] - 1e-3, -7, -7, -7), limit_margin=0.0)
    check_stop(res, Trigger.S1_LIMIT, K, 100, r.card)
    assert "s1 = " in res.detail


def test_joint_limit(tmp_path: Path) -> None:
    def push(r: Rig, run: LiveRun) -> None:
        r.plant.force[:] = [0.0, -80.0, 0.0]

    r, res = live(
        tmp_path,
        push,
        force=(0.0, 0.0, 0.0),
        q_min=(-1, *(TH[1:] - 5e-4)),
        q_max=(3, *(TH[1:] + 5e-4)),
        limit_margin=0.0,
    )
    check_stop(res, Trigger.JOINT_LIMIT, K, 100, r.card)


def test_joint_speed(tmp_path: Path) -> None:
    def push(r: Rig, run: LiveRun) -> None:
        r.plant.force[:] = [0.0, -40.0, 0.0]

    r, res = live(tmp_path, push, force=(0.0, 0.0, 0.0), joint_speed_max=(0.25, 0.01, 0.01, 0.01))
    check_stop(res, Trigger.JOINT_SPEED, K, 100, r.card)


def test_end_effector_speed(tmp_path: Path) -> None:
    def push(r: Rig, run: LiveRun) -> None:
        r.plant.force[:] = [-60.0, 0.0, 0.0]

    r, res = live(tmp_path, push, force=(0.0, 0.0, 0.0), ee_speed_max=0.02)
    log = check_stop(res, Trigger.EE_SPEED, K, 100, r.card)
    assert "handle speed" in res.detail
    assert log["ee_speed_cmd"][res.trip_tick] > 0.02 or log["ee_speed_meas"][res.trip_tick] > 0.02


@pytest.mark.parametrize("f", [[0.0, 130.0, 0.0], [0.0, 0.0, 1500.0]], ids=["over-range", "saturated"])
def test_force(tmp_path: Path, f: list[float]) -> None:
    def push(r: Rig, run: LiveRun) -> None:
        r.plant.force[:] = f  # 1500 N drives the gauges past the converter's +-10 V: saturated

    r, res = live(tmp_path, push)
    log = check_stop(res, Trigger.FORCE, K, 0, r.card)
    if f[2] > 500:
        assert log["f_saturated"][K].all() and "saturated" in res.detail


def test_nan_sensor_data(tmp_path: Path) -> None:
    def nan(r: Rig, run: LiveRun) -> None:
        r.plant.nan_ft = True

    r, res = live(tmp_path, nan)
    log = check_stop(res, Trigger.NAN, K, 0, r.card)
    assert np.isnan(log["f_meas"][K:]).all()
    assert np.isfinite(log["w_cmd"]).all()  # NaN never reached the diagram: the last good force is held


def test_stale_sensor_data(tmp_path: Path) -> None:
    def freeze(r: Rig, run: LiveRun) -> None:
        r.plant.freeze_ft = True  # the converter returns the same 16-bit codes forever

    r, res = live(tmp_path, freeze, stale_ticks=10)
    # 25 identical readings make a sample stale, 10 stale samples in a row trip
    check_stop(res, Trigger.STALE, K, 25 + 10, r.card)


def test_encoder_jump(tmp_path: Path) -> None:
    def glitch(r: Rig, run: LiveRun) -> None:
        r.plant.encoder_glitch[1] = 50_000  # 0.45 rad in 1 ms

    r, res = live(tmp_path, glitch)
    check_stop(res, Trigger.ENCODER_JUMP, K, 0, r.card)
    assert "joint 1 moved" in res.detail


def test_overruns(tmp_path: Path) -> None:
    def stall(r: Rig, run: LiveRun) -> None:
        r.card.clock.advance(2_500_000)  # the tick takes 2.5 ms: it ends after the next deadline

    r, res = live(tmp_path, stall, every=range(K, K + 30), max_overruns=10)
    log = check_stop(res, Trigger.OVERRUN, K, 11, r.card)
    assert res.trip_tick == K + 11 and log["overrun"][K : K + 11].all()  # the 11th overrun acts on the next tick
    assert res.timing["overruns"] >= 11


def _clearance_diagram() -> sb.Diagram:
    d = admittance_controller(avoidance=False, export_clearance=False)
    d.add("clear", sb.Step(amplitude=[-0.29, 0.0, 0.0], t_step=K * 1e-3, initial=[0.3, 0.25, 0.2], unit="m"))
    d.export_output("D", "clear")
    return d


def test_clearance(tmp_path: Path) -> None:
    r, res = live(tmp_path, diagram=_clearance_diagram)
    log = check_stop(res, Trigger.CLEARANCE, K, 0, r.card)
    assert "D_1 = 10.0 mm" in res.detail and log["diagram.D"][K, 0] == pytest.approx(0.01)


def _raising_diagram() -> sb.Diagram:
    d = admittance_controller(avoidance=False)

    def check(t: float, q: np.ndarray) -> np.ndarray:
        if t >= K * 1e-3:
            raise RuntimeError("simulated defect")
        return q

    d.add("guard", sb.Function(check, inputs={"q": 4}, outputs={"y": 4}))
    d.connect("q_abs.q", "guard.q")
    return d


def test_exception_in_the_diagram(tmp_path: Path) -> None:
    r, res = live(tmp_path, diagram=_raising_diagram)
    check_stop(res, Trigger.EXCEPTION, K, 0, r.card)
    assert "block 'guard' (Function) raised RuntimeError: simulated defect" in res.detail


def _nan_output_diagram() -> sb.Diagram:
    d = admittance_controller(avoidance=False, export_clearance=False)
    d2 = sb.Diagram("nan_out", dt=1e-3)
    d2.add("ctrl", d)
    d2.add("spoil", sb.Function(lambda t, w: w if t < K * 1e-3 else w * np.nan, inputs={"w": 4}, outputs={"y": 4}))
    d2.connect("ctrl.w_cmd", "spoil.w")
    d2.export_input("q_enc", "ctrl.q_enc")
    d2.export_input("f_meas", "ctrl.f_meas")
    d2.export_output("w_cmd", "spoil")
    return d2


def test_non_finite_command(tmp_path: Path) -> None:
    r, res = live(tmp_path, diagram=_nan_output_diagram)
    check_stop(res, Trigger.BAD_OUTPUT, K, 0, r.card)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signals(tmp_path: Path, sig: int) -> None:
    def send(r: Rig, run: LiveRun) -> None:
        os.kill(os.getpid(), sig)

    before = signal.getsignal(sig)
    r, res = live(tmp_path, send)
    check_stop(res, Trigger.SIGINT if sig == signal.SIGINT else Trigger.SIGTERM, K, 0, r.card)
    assert signal.getsignal(sig) is before  # handlers restored


def test_watchdog_expiry_mid_run(tmp_path: Path) -> None:
    def hang(r: Rig, run: LiveRun) -> None:
        r.card.clock.advance(60_000_000)  # the process hung for 60 ms: the 50 ms card watchdog expires

    r, res = live(tmp_path, hang)
    log = res.results()
    assert res.trigger == Trigger.IO_ERROR and res.trip_tick == K and "watchdog expired" in res.detail
    np.testing.assert_array_equal(r.card.effective_analog_outputs()[:4], 0.0)  # the card did it
    assert r.card.effective_digital_levels()[0] == 1
    assert res.outputs_safe is True
    assert np.array_equal(log["tick"], np.arange(len(log.t)))
    assert np.all(log["w_out"][res.zero_tick :] == 0) and not log["enable"][-1]


def test_buffer_overflow_mid_run(tmp_path: Path) -> None:
    def hang(r: Rig, run: LiveRun) -> None:
        r.card.clock.advance(150_000_000)  # 150 samples behind a 100-sample buffer

    rig = make_rig(force=(20.0, 0.0, 0.0), watchdog_timeout=1.0)
    r, res = live(tmp_path, hang, rig=rig)
    check_stop(res, Trigger.IO_ERROR, K, 0, r.card)  # the stop ramp then runs on software deadlines
    assert "buffer overflow" in res.detail
