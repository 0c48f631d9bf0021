"""The Sec. 4.2 admittance study: one batched run of 8 terms x 10 simulated subjects."""

from __future__ import annotations

import json

import numpy as np
import pytest
from shad_diagrams.admittance import AdmittanceStudy, findings, records, run, simulate_study
from shad_station.metrics import trial_effort, trial_mse

import shad_blocks as sb
from shad_blocks.shad.human import SimulatedOperator, TrialProcedure, operator_population


@pytest.fixture(scope="module")
def study_records() -> list[dict]:
    study = AdmittanceStudy()
    res = simulate_study(study, progress=False)
    assert res["x_handle_x.y1"].shape[0] == 80  # one batched run, not 80 separate ones
    return records(study, res)


@pytest.mark.slow  # the study_records fixture simulates the whole 80-run study (about 15 s)
def test_the_four_findings_of_the_paper(study_records) -> None:
    found = findings(study_records)
    by = {r["experiment"]: r for r in study_records}
    # (a) at fixed B, MSE grows with M
    assert by[1]["mse_mean"] < by[2]["mse_mean"] < by[3]["mse_mean"] < by[4]["mse_mean"]
    assert by[5]["mse_mean"] < by[6]["mse_mean"] < by[7]["mse_mean"] < by[8]["mse_mean"]
    # (b) at fixed M, MSE falls as B grows
    for m in range(1, 5):
        assert by[m + 4]["mse_mean"] < by[m]["mse_mean"]
    # (c) equal corner frequency, about equal MSE (pairs 1-6 and 2-8, within 15 %)
    for a, b in ((1, 6), (2, 8)):
        assert abs(by[a]["mse_mean"] - by[b]["mse_mean"]) / max(by[a]["mse_mean"], by[b]["mse_mean"]) < 0.15
    # (d) effort grows with M and with B
    for base in (1, 5):
        e = [by[base + i]["effort_mean"] for i in range(4)]
        assert e == sorted(e) and len(set(e)) == 4
    for m in range(1, 5):
        assert by[m + 4]["effort_mean"] > by[m]["effort_mean"]
    assert all(v["holds"] for v in found.values())


@pytest.mark.slow  # shares the 80-run study_records fixture
def test_records_follow_the_schema_and_recompute(study_records) -> None:
    assert [r["experiment"] for r in study_records] == list(range(1, 9))
    for r in study_records:
        assert r["corner_frequency"] == pytest.approx(r["B"] / r["M"])
        mses = [s["mse"] for s in r["subjects"]]
        assert len(mses) == 10
        assert r["mse_mean"] == pytest.approx(np.mean(mses), rel=1e-12)
        assert r["mse_std"] == pytest.approx(np.std(mses, ddof=1), rel=1e-12)
        assert r["min_clearance_mm"] > 0  # the avoidance keeps the links off the operator throughout
        assert r["limit_hits"] == 0


@pytest.mark.slow  # runs the study end to end (about 7 s)
def test_study_run_writes_json_and_figure(tmp_path) -> None:
    study = AdmittanceStudy(table=((100.0, 100.0), (200.0, 200.0)), n_subjects=2)
    run(tmp_path, study)
    recs = json.loads((tmp_path / "admittance_study.json").read_text())
    assert [
        set(r)
        >= {"experiment", "M", "B", "corner_frequency", "mse_mean", "mse_std", "effort_mean", "effort_std", "subjects"}
        for r in recs
    ] == [True, True]
    for r, (M, B) in zip(recs, study.table):  # the unit-suffixed copies, in the README's units (MSE in cm^2)
        assert (r["M_kg"], r["B_Ns_per_m"], r["corner_frequency_rad_s"]) == (M, B, pytest.approx(B / M))
        assert r["mse_mean_cm2"] == pytest.approx(1e4 * np.mean([s["mse"] for s in r["subjects"]]), rel=1e-12)
        assert r["mse_std_cm2"] == pytest.approx(1e4 * r["mse_std"], rel=1e-12)
        assert r["effort_mean_Ns"] == pytest.approx(np.mean([s["effort"] for s in r["subjects"]]), rel=1e-12)
    assert (tmp_path / "fig10_admittance_study.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "admittance_findings.json").read_text())


# -- the operator model and the procedure -------------------------------------------------


def test_procedure_timing_and_targets() -> None:
    proc = TrialProcedure()
    assert proc.duration == 24.0
    t = np.array([0.0, 3.999, 4.0, 9.9, 13.999, 14.0, 23.9])
    np.testing.assert_array_equal(proc.target_index(t), [0, 0, 1, 1, 1, 0, 0])
    np.testing.assert_allclose(proc.target_x(t, 1.3), 1.3 + 0.3 * np.array([0, 0, 1, 1, 1, 0, 0]))
    assert proc.instruction(5.0) == ("move up", pytest.approx(5.0))
    assert proc.instruction(30.0) == ("done", 0.0)
    assert proc.target_diameter == 0.06  # the paper's "6 mm" read as 60 mm


def test_population_is_reproducible_and_plausible() -> None:
    a, b = operator_population(10, seed=5), operator_population(10, seed=5)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert not np.array_equal(operator_population(10, seed=6)["w_co"], a["w_co"])
    assert np.all((a["reaction_delay"] >= 0.12) & (a["reaction_delay"] <= 0.3))
    assert np.all(a["move_time"] <= TrialProcedure().move)


def test_operator_moves_an_ideal_damper_to_the_target() -> None:
    # pure damper 1/B (M -> 0): the handle should reach the upper target and settle there
    d = sb.Diagram("op", dt=1e-3)
    op = d.add("op", SimulatedOperator(B_felt=100.0, M_felt=1e-3, x_lower=1.0, c_sd=0.0, c_0=0.0))
    d.add("fx", sb.Demux([1, 2]))
    d.add("v", sb.Gain(1 / 100.0))
    d.add("x", sb.Integrator(x0=1.0))
    d.add("mux", sb.Mux([1, 2]))
    d.add("zero", sb.Constant(np.zeros(2)))
    d.connect("op.f_human", "fx")
    d.connect("fx.y1", "v")
    d.connect("v", "x")
    d.connect("x", "mux.u1")
    d.connect("zero", "mux.u2")
    d.connect("mux", "op.x_handle")
    res = d.simulate(14.0, log=["x", "op.x_target"])
    assert isinstance(op, SimulatedOperator)
    assert res["x"][-1] == pytest.approx(1.3, abs=5e-3)
    assert res["x"][:4000].max() == pytest.approx(1.0, abs=1e-9)  # nothing before the instruction + delay


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"B_felt": 0.0}, "parameter 'B_felt' must be > 0"),
        ({"reaction_delay": 0.5}, r"parameter 'reaction_delay' must be in \(0, max_delay"),
        ({"move_time": 7.0}, r"parameter 'move_time' must be in \(0, move\]"),
        ({"w_co": float("nan")}, "parameter 'w_co' contains NaN"),
    ],
)
def test_operator_parameter_errors(kwargs, message) -> None:
    with pytest.raises(sb.ParameterError, match=message):
        SimulatedOperator(**kwargs)


def test_metrics_against_hand_computation() -> None:
    x = np.array([[0.0, 1.0, 2.0, 3.0]])
    assert trial_mse(x, np.zeros((1, 4)))[0] == pytest.approx((0 + 1 + 4 + 9) / 4)
    integral, total = trial_effort(np.array([1.0, -1.0, 2.0]), dt=0.5)
    assert integral == pytest.approx(0.5 * (1 + 1) / 2 + 0.5 * (1 + 2) / 2) and total == 4.0
    with pytest.raises(ValueError, match="x has shape"):
        trial_mse(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="dt must be > 0"):
        trial_effort(np.zeros(3), 0.0)
