"""The fitted Fig. 5 trajectory and Fig. 7-8: figures recomputed from the logs, plotted data equals logged data."""

from __future__ import annotations

import json

import numpy as np
import pytest
import shad_diagrams.fit_trajectory as ft
from shad_diagrams.obstacle import ObstacleStudy, drive_experiment, fig7, fig8_drive, run_tracking

import shad_blocks as sb
from shad_blocks.shad import kinematics as K
from shad_blocks.shad.avoidance import link_clearances


@pytest.fixture(scope="module")
def runs() -> dict[str, sb.Results]:
    study = ObstacleStudy()
    return {name: run_tracking(study, avoidance=(name == "with")) for name in ("without", "with")}


def _clearances_mm(res: sb.Results, mode: str) -> np.ndarray:
    # independent of the controller block: the library function on the logged joints
    return link_clearances(res["q_abs"], ObstacleStudy().obstacle, mode=mode) * 1e3


def test_committed_fit_is_what_the_study_runs() -> None:
    fit = json.loads(ft.PARAMS_FILE.read_text())
    s = ObstacleStudy()
    assert (s.th4_start, s.hold, s.end_hold, s.kg) == tuple(
        fit["study"][k] for k in ("th4_start", "hold", "end_hold", "kg")
    )
    assert s.duration == pytest.approx(15.0)
    assert np.allclose(s.waypoints()[0][0, :2], (1.3, 0.0))


def test_paper_clearances_at_the_paper_times(runs) -> None:
    mode = ObstacleStudy().mode
    D = _clearances_mm(runs["without"], mode)
    t = runs["without"].t
    assert abs(np.interp(9.7, t, D[:, 1]) + 56.65) < 1.0
    assert abs(np.interp(10.4, t, D[:, 2]) + 106.0) < 1.0


def test_paper_speeds(runs) -> None:
    for res in runs.values():  # the null-space term leaves the task motion, so both runs share the speed
        x = K.forward_kinematics(res["q_abs"])[:, :2]
        speed = np.hypot(*np.diff(x, axis=0).T) / np.diff(res.t) * 1e3
        assert 18.7 - 0.5 < speed.mean() < 20.4 + 0.5
        assert abs(speed.max() - 46.6) < 0.5


def test_with_avoidance_every_clearance_stays_positive(runs) -> None:
    assert np.all(_clearances_mm(runs["with"], ObstacleStudy().mode) > 0)


@pytest.mark.xfail(strict=True, reason="no trajectory found keeps y_a falling while the links enter without avoidance")
def test_with_avoidance_ya_decreases(runs) -> None:
    ya = runs["with"]["vc.ya"]
    assert np.all(np.diff(ya) <= 1e-12)
    assert ya[-1] < 0.9 * ya[0]


def test_fig7_plots_the_logged_data(runs) -> None:
    import matplotlib.pyplot as plt

    fig = fig7(runs)
    try:
        a, b, c = fig.axes
        for ax, name in ((a, "without"), (b, "with")):
            for i in range(3):
                x, y = ax.lines[i].get_data()
                assert np.array_equal(x, runs[name].t)
                assert np.allclose(y, runs[name]["vc.D"][:, i] * 1e3, rtol=0, atol=1e-12)
        x, y = c.lines[0].get_data()
        assert np.array_equal(y, runs["with"]["vc.ya"])
    finally:
        plt.close(fig)


@pytest.mark.slow
def test_fig8_drive_experiment_plots_and_summarises_the_logged_run() -> None:
    import matplotlib.pyplot as plt

    res = run_tracking(ObstacleStudy(), avoidance=True, plant="drive", command_noise=True, compensation=True)
    summary = drive_experiment(res)
    e = res["vc.e"][:, :2] * 1e3
    early = res.t <= 1.0
    assert summary["initial_peak_mm"] == np.abs(e[early]).max(axis=0).tolist()
    assert summary["min_clearance_mm"] > 0 and np.all(res["vc.D"] > 0)
    fig = fig8_drive(res)
    try:
        for i in range(2):
            assert np.allclose(fig.axes[0].lines[i].get_ydata(), e[:, i], rtol=0, atol=1e-12)
    finally:
        plt.close(fig)


def test_fit_command_writes_parameters_that_reproduce_their_figures(tmp_path) -> None:
    out = tmp_path / "fit.json"
    assert ft.main(["--restarts", "1", "--maxfev", "20", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    x = np.array([data["params"][k] for k in ft.NAMES])
    again = ft.figures(ft.study_from(x, data["mode"]))
    assert again["D2_at_9.7s_mm"] == pytest.approx(data["figures"]["D2_at_9.7s_mm"], abs=1e-9)


def test_missing_fit_file_is_a_clear_error(monkeypatch, tmp_path) -> None:
    monkeypatch.setattr(ft, "PARAMS_FILE", tmp_path / "absent.json")
    with pytest.raises(sb.ParameterError, match="cannot read 'th4_start' from the trajectory fit absent.json"):
        ObstacleStudy()
