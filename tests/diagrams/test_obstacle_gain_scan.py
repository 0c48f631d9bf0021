"""``fit_trajectory --explain``: the gain scan and the budget it prints, against direct runs of the study.

The direct runs build the :class:`~shad_diagrams.obstacle.ObstacleStudy` from the fit file's fields (not
through ``study_from``), take the clearances from the library function on the logged joints (not the
controller's ``vc.D``) and test the motion limits with this file's own finite differences and planar
trigonometry against the limits read from the JSON file.
"""

from __future__ import annotations

import functools
import json
import math

import numpy as np
import pytest
import shad_diagrams.fit_trajectory as ft
import shad_diagrams.obstacle as obstacle
import shad_diagrams.obstacle_limits as ol
from shad_diagrams.obstacle import ObstacleStudy, run_tracking
from shad_diagrams.obstacle_metrics import MOTION_LIMITS_FILE

from shad_blocks.shad.avoidance import link_clearances

LINKS_M = (0.8, 0.7, 0.5)  # Table II of the paper: a2, a3, a4
# a coarse grid whose best kg within the committed limits is a middle one or the last; at gamma 1 the start step
# from rest (which scales with kg) takes kg = 10**-1.5 to 0.94 of the acceleration limit and 10**-1.4 to 1.18
GAMMAS = (0.0, 0.8, 1.6)
KGS = (-2.0, -1.5, -1.4, -1.0, 0.0, 1.0, 2.0)


@pytest.fixture(scope="module")
def fit() -> dict:
    return json.loads(ft.PARAMS_FILE.read_text())


def _x(fit: dict) -> np.ndarray:
    return np.array([fit["params"][k] for k in ft.NAMES])


def _limits_from_file(joint_acceleration: float | None = None) -> dict[str, np.ndarray]:
    data = json.loads(MOTION_LIMITS_FILE.read_text())
    limits = {k: np.asarray(data[k]["value"], dtype=float) for k in ("joint_speed", "joint_acceleration")}
    limits["link_point_speed_m_s"] = np.asarray(data["link_point_speed_m_s"]["value"], dtype=float)
    if joint_acceleration is not None:  # th2, th3, th4, as the --joint-acceleration option
        limits["joint_acceleration"][1:] = joint_acceleration
    return limits


def _extremes(t: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Largest joint speeds, joint accelerations (from rest before t = 0) and link-point speed of a logged run;
    the points are the base axis, joints 3 and 4 and the end effector, by plain trigonometry."""
    dt = t[1] - t[0]  # a fixed step
    speed = np.diff(q, axis=0) / dt
    accel = np.diff(np.vstack([np.zeros(4), speed]), axis=0) / dt
    phi = np.cumsum(q[:, 1:], axis=1)
    steps = np.stack([np.cos(phi), np.sin(phi)], axis=-1) * np.array(LINKS_M)[None, :, None]
    points = np.concatenate([np.zeros((q.shape[0], 1, 2)), np.cumsum(steps, axis=1)], axis=1)
    planar = np.linalg.norm(np.diff(points, axis=0), axis=-1) / dt
    point_speed = np.hypot(planar, np.abs(speed[:, :1]))  # the vertical axis moves every point alike
    return np.abs(speed).max(axis=0), np.abs(accel).max(axis=0), float(point_speed.max())


@functools.cache
def _direct_run(lkg: float, lgamma: float) -> tuple[float, np.ndarray, np.ndarray, float]:
    """Smallest clearance (mm) and the motion extremes of the committed task motion at these gains."""
    fit = json.loads(ft.PARAMS_FILE.read_text())
    fields = {**fit["study"], "moves": [tuple(m) for m in fit["study"]["moves"]], "kg": 10.0**lkg}
    study = ObstacleStudy(**{**fields, "gamma": 10.0**lgamma}, mode=fit["mode"])
    res = run_tracking(study, avoidance=True)
    clearance = float(link_clearances(res["q_abs"], study.obstacle, mode=study.mode).min() * 1e3)
    return (clearance, *_extremes(res.t, res["q_abs"]))


def _direct_scan(gammas, kgs, limits) -> tuple[dict[float, float | None], dict[float, float | None]]:
    """Per gamma: the largest direct clearance within the limits (None if none) and the kg that gives it."""
    best, where = {}, {}
    for lgamma in gammas:
        runs = []
        for lkg in kgs:
            clearance, speed, accel, point_speed = _direct_run(float(lkg), float(lgamma))
            ratio = max(
                np.max(speed / limits["joint_speed"]),
                np.max(accel / limits["joint_acceleration"]),
                point_speed / limits["link_point_speed_m_s"],
            )
            assert abs(ratio - 1.0) > 1e-6  # no run of the grid sits on a limit, so "within" is unambiguous
            runs.append((clearance, float(lkg), ratio <= 1.0))
        within = [(c, k) for c, k, ok in runs if ok]
        key = round(10.0**lgamma, 3)
        best[key], where[key] = max(within) if within else (None, None)
    return best, where


def test_gain_scan_is_the_best_direct_run_within_the_limits(fit) -> None:
    scan = ol.gain_scan(_x(fit), fit["mode"], ft.limits_with(), log10_gammas=GAMMAS, log10_kgs=KGS)
    expected, best_kg = _direct_scan(GAMMAS, KGS, _limits_from_file())
    assert list(scan) == [round(10.0**g, 3) for g in GAMMAS] == [1.0, 6.31, 39.811]  # in the grid's order
    for gamma, clearance in expected.items():
        assert scan[gamma] == pytest.approx(clearance, rel=1e-14, abs=0)
    # the grid exercises the argmax at a middle and at the last kg, and the limits matter: at gamma 1 and
    # 6.31 the largest kg would keep the links farther off the operator, but exceeds them
    assert list(best_kg.values()) == [-1.5, -1.0, 2.0]
    for lgamma in GAMMAS[:2]:
        assert _direct_run(KGS[-1], lgamma)[0] > scan[round(10.0**lgamma, 3)]
    # the best of the kgs, not the last one within the limits (the clearance grows with kg here)
    backwards = ol.gain_scan(_x(fit), fit["mode"], ft.limits_with(), log10_gammas=GAMMAS, log10_kgs=KGS[::-1])
    assert backwards == scan


def test_gain_scan_applies_the_limits_it_is_given(fit) -> None:
    # a 1 rad/s^2 acceleration limit leaves kg = 0.01 (the first) at gamma 6.31; a 1e-3 rad/s^2 limit no run
    for acceleration, gammas, kgs in ((1.0, (0.8,), (-2.0, -1.0, 0.0)), (1e-3, GAMMAS, (-2.0, -1.0))):
        scan = ol.gain_scan(_x(fit), fit["mode"], ft.limits_with(acceleration), log10_gammas=gammas, log10_kgs=kgs)
        expected, best_kg = _direct_scan(gammas, kgs, _limits_from_file(acceleration))
        assert list(scan) == list(expected)
        for gamma, clearance in expected.items():
            assert scan[gamma] == (None if clearance is None else pytest.approx(clearance, rel=1e-14, abs=0))
        if acceleration == 1.0:
            assert best_kg == {6.31: -2.0}
        else:
            assert set(scan.values()) == {None}


@pytest.mark.slow
def test_explain_prints_the_scan_of_the_default_grid(fit, capsys) -> None:
    # the grid --explain prints (gamma 1 ... 40 1/m, kg 1e-4 ... 1e4): 297 runs by the scan, 297 direct ones
    assert ft.main(["--explain"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()][len(fit["stages"]) :]
    expected, _ = _direct_scan(np.linspace(0.0, 1.6, 9), np.linspace(-4.0, 4.0, 33), _limits_from_file())
    assert [line["chosen_task_motion_gamma"] for line in lines] == list(expected)
    for line, clearance in zip(lines, expected.values(), strict=True):
        printed = line["best_min_clearance_with_within_limits_mm"]
        assert printed == (None if clearance is None else pytest.approx(clearance, rel=1e-14, abs=0))


BAD_ARGUMENTS = [
    pytest.param({"x": np.zeros(8)}, r"gain_scan: argument 'x' must be 10 finite numbers \(NAMES\)", id="x-short"),
    pytest.param({"x": np.full(10, np.nan)}, r"gain_scan: argument 'x' must be 10 finite numbers", id="x-nan"),
    pytest.param({"x": "th4"}, r"gain_scan: argument 'x' must be numbers, got 'th4'", id="x-text"),
    pytest.param(
        {"mode": "straight"}, r"gain_scan: argument 'mode' must be 'segment' or 'paper', got 'straight'", id="mode"
    ),
    pytest.param(
        {"limits": None}, r"gain_scan: argument 'limits' must be a dict \(see limits_with\), got NoneType", id="limits"
    ),
    pytest.param(
        {"limits": {"joint_speed": 1.0}},
        r"gain_scan: argument 'limits' lacks \['joint_acceleration', 'link_point_speed_m_s'\]",
        id="limits-keys",
    ),
    pytest.param(
        {"log10_gammas": []},
        r"gain_scan: argument 'log10_gammas' must be a non-empty list of numbers in \[-300, 300\], got \[\]",
        id="gammas-empty",
    ),
    pytest.param(
        {"log10_kgs": [0.0, math.nan]}, r"gain_scan: argument 'log10_kgs' must be a non-empty list", id="kgs-nan"
    ),
    pytest.param({"log10_kgs": [[0.0, 1.0]]}, r"gain_scan: argument 'log10_kgs' must be a non-empty list", id="kgs-2d"),
    pytest.param(
        {"log10_kgs": [400.0]},
        r"gain_scan: argument 'log10_kgs' must be .* in \[-300, 300\], got \[400.0\]",
        id="kgs-big",
    ),
    pytest.param({"log10_kgs": ["a"]}, r"gain_scan: argument 'log10_kgs' must be numbers, got \['a'\]", id="kgs-text"),
    pytest.param(
        {"log10_gammas": [0.0, 1e-5]},
        r"gain_scan: argument 'log10_gammas' gives gammas equal to 3 decimals: \[1.0, 1.0\]",
        id="gammas-same",
    ),
]


@pytest.mark.parametrize(("bad", "match"), BAD_ARGUMENTS)
def test_gain_scan_refuses_bad_arguments_before_any_run(fit, monkeypatch, bad, match) -> None:
    def no_run(*args, **kwargs):
        raise AssertionError("gain_scan ran the study before checking its arguments")

    monkeypatch.setattr(obstacle, "run_tracking", no_run)
    args = {"x": _x(fit), "mode": fit["mode"], "limits": ft.limits_with(), **bad}
    with pytest.raises(ValueError, match=match):
        ol.gain_scan(**args)


def _clearance_sum_gradient(q: np.ndarray, study: ObstacleStudy, h: float = 1e-7) -> np.ndarray:
    """dS/dq (N, 4) of S = sum U_i D_i by central differences of the library clearances (not their Jacobian)."""
    U = np.asarray(study.U)
    grad = np.empty_like(q)
    for j in range(4):
        step = np.zeros(4)
        step[j] = h
        up = link_clearances(q + step, study.obstacle, mode=study.mode) @ U
        down = link_clearances(q - step, study.obstacle, mode=study.mode) @ U
        grad[:, j] = (up - down) / (2 * h)
    return grad


def test_explain_budget_against_eq_7_and_a_direct_run(fit, monkeypatch, capsys) -> None:
    # the scan part on a 1 x 2 grid here (the full one is the slow test above)
    monkeypatch.setattr(ol, "gain_scan", functools.partial(ol.gain_scan, log10_gammas=(0.8,), log10_kgs=(-2.0, -1.0)))
    assert ft.main(["--explain"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    stages, scan = lines[:-1], lines[-1]
    assert [s["stage"] for s in stages] == list(fit["stages"])
    for printed in stages:
        p = fit["stages"][printed["stage"]]["params"]
        study = ObstacleStudy(
            th4_start=p["th4_start"],
            hold=p["hold"],
            moves=[(p["L1"], p["dir1"], p["T1"]), (p["L2"], p["dir2"], p["T2"])],
            end_hold=15.0 - p["hold"] - p["T1"] - p["T2"],
            kg=10.0 ** p["log10_kg"],
            gamma=10.0 ** p["log10_gamma"],
            mode=fit["mode"],
        )
        assert printed["kg"] == pytest.approx(study.kg, rel=1e-15) and printed["gamma"] == pytest.approx(
            study.gamma, rel=1e-15
        )
        res = run_tracking(study, avoidance=True)
        q, f, t = res["q_abs"], res["vc.f"], res.t
        S = link_clearances(q, study.obstacle, mode=study.mode) @ np.asarray(study.U)
        assert S[0] == pytest.approx(link_clearances(study.th_i, study.obstacle, mode=study.mode).sum(), rel=1e-15)
        assert printed["S_start_m"] == pytest.approx(S[0], rel=1e-14)
        assert printed["S_end_m"] == pytest.approx(S[-1], rel=1e-14)
        assert printed["duration_s"] == pytest.approx(15.0, rel=1e-12)
        assert printed["max_null_space_joint_speed"] == pytest.approx(np.abs(f).max(), rel=1e-14)
        # eq. 7a with y_a = exp(-gamma S) (eq. 7b): the null-space gain kg gamma y_a^2 at the start
        ya0 = math.exp(-study.gamma * printed["S_start_m"])
        assert printed["null_space_gain_at_start"] == pytest.approx(study.kg * study.gamma * ya0**2, rel=1e-6)
        # the two parts of the change of S: dS/dq . dt f and dS/dq . (dq - dt f), summed over the ticks
        grad = _clearance_sum_gradient(q[:-1], study)
        null = f[:-1] * np.diff(t)[:, None]
        assert printed["S_change_by_null_space_m"] == pytest.approx(np.sum(grad * null), rel=1e-6)
        assert printed["S_change_by_task_m"] == pytest.approx(np.sum(grad * (np.diff(q, axis=0) - null)), rel=1e-6)
        parts = abs(printed["S_change_by_task_m"]) + abs(printed["S_change_by_null_space_m"])
        change = printed["S_end_m"] - printed["S_start_m"]
        assert abs(printed["S_change_by_task_m"] + printed["S_change_by_null_space_m"] - change) < 0.01 * parts
    # the scan runs the chosen stage's task motion: at gamma 6.31, kg 0.1 is within the limits
    expected, best_kg = _direct_scan((0.8,), (-2.0, -1.0), _limits_from_file())
    assert best_kg == {6.31: -1.0}
    assert scan["chosen_task_motion_gamma"] == 6.31
    assert scan["best_min_clearance_with_within_limits_mm"] == pytest.approx(expected[6.31], rel=1e-14, abs=0)


def test_explain_of_a_file_that_is_no_fit_is_one_line(tmp_path, capsys) -> None:
    bad = tmp_path / "other.json"
    bad.write_text('{"stages": {}}')
    assert ft.main(["--explain", "--out", str(bad)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err == "error: other.json: not a fit file of this command ('without_only')\n"


def test_explain_of_a_missing_file_is_one_line(tmp_path, capsys) -> None:
    assert ft.main(["--explain", "--out", str(tmp_path / "absent.json")]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("error: absent.json: not a fit file of this command (") and err.count("\n") == 1


def test_fit_trajectory_still_exports_the_objective() -> None:
    import shad_diagrams.fit_objective as fo

    for name in ("NAMES", "TARGETS", "TOLERANCES", "DURATION", "LIMIT_MARGIN", "study_from", "figures", "limits_with"):
        assert getattr(ft, name) is getattr(fo, name)
    for name in ("misses", "ya_penalty", "limit_penalty", "meets", "cost"):
        assert getattr(ft, name) is getattr(fo, name)
