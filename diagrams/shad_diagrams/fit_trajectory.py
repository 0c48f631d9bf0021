"""Design the lost Fig. 5 trajectory of Sec. 4.1 as an optimisation; write its parameters.

``python -m shad_diagrams.fit_trajectory [--mode segment|paper] [--out FILE] [--check]``

The paper gives, for its reference trajectory (start (1300, 0) mm, 15 s):
without avoidance D2 = -56.65 mm at 9.7 s and D3 = -106 mm at 10.4 s, a
nominal end-effector speed of 18.7 / 20.4 mm/s (two runs of one task motion)
and a maximum of 46.6 mm/s; with avoidance every D_i > 0 and y_a "decreased
exponentially". The trajectory here is a start hold, two rest-to-rest
minimum-jerk moves and an end hold; the optimiser (scipy's Nelder-Mead, a
few restarts) varies the redundant start angle th4, the start hold, each
move's length, direction and duration, and the avoidance gains kg (eq. 7a)
and gamma (eq. 7b), which the paper does not give. Stage 1 minimises the
squared misses of the without-avoidance figures in mm and mm/s; stage 2
continues from there and adds penalties for the with-avoidance conditions
(:func:`~shad_diagrams.fit_objective.ya_penalty`: a clearance below 5 mm, y_a rebounding, not falling, or
not fitting a decaying exponential) and for exceeding the motion limits of
``data/motion_limits.json`` anywhere in the run with avoidance
(:func:`~shad_diagrams.fit_objective.limit_penalty`: joint speed, joint acceleration including the step
from rest on the first tick, link-point speed). The study runs stage 2's
result when it meets every condition (:func:`~shad_diagrams.fit_objective.meets`), or every one but y_a's
decrease, else stage 1's. Every evaluation runs
the study's own diagram (the compiled tracking loop), so the fitted figures
are the study's figures. ``--check`` re-runs a written file's parameters and
compares every figure, without fitting (the committed files must pass it).

This module holds the search, the fit files and the command line; what a
candidate costs (its parameters, figures, penalties and conditions) is
:mod:`shad_diagrams.fit_objective`, whose names are importable from here too.

"Nominal" speed is the mean end-effector speed over the 15 s run (path length
/ 15 s): the paper does not define it, and the mean is the only figure that
two runs of one task motion could report differently only by rounding.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

import shad_blocks as sb

from .fit_objective import (
    DURATION,
    LIMIT_MARGIN,
    NAMES,
    TARGETS,
    TOLERANCES,
    cost,
    figures,
    limit_penalty,
    limits_with,
    meets,
    misses,
    study_from,
    ya_penalty,
)

__all__ = [
    "DURATION",
    "LIMIT_MARGIN",
    "NAMES",
    "PAPER_STAGE1_STARTS",
    "PARAMS_FILE",
    "STAGE2_STARTS",
    "TARGETS",
    "TOLERANCES",
    "check",
    "command_line",
    "cost",
    "figures",
    "fit",
    "limit_penalty",
    "limits_with",
    "main",
    "meets",
    "misses",
    "params_file",
    "start_vector",
    "study_from",
    "ya_penalty",
]

#: the committed result of ``python -m shad_diagrams.fit_trajectory`` (read by ``ObstacleStudy``)
PARAMS_FILE = Path(__file__).with_name("data") / "obstacle_trajectory.json"


def start_vector() -> np.ndarray:
    """The hand design this project used before the fit (the optimiser's first start), gamma 3 1/m."""
    return np.array([-0.2, 1.5, 0.15, 210.0, 6.0, 0.15, 230.0, 6.0, math.log10(5.0), math.log10(3.0)])


#: further starts of stage 2 (same order as ``NAMES``), the with-avoidance candidates of earlier searches:
#: session 4's stage 2 (gamma was fixed at 3 1/m then) and a first run of this stage 2 with a penalty in
#: absolute units of y_a; rounded. Nelder-Mead is local: these put it in the regions where y_a fell most.
STAGE2_STARTS = (
    (0.0289, 0.201, 0.1334, 257.86, 5.336, 0.1442, 162.55, 6.112, 0.310, math.log10(3.0)),
    (0.0250, 0.541, 0.1243, 248.17, 5.764, 0.1685, 171.91, 6.781, 3.513, 1.049),
    # the previous (unconstrained) stage 2 optimum with kg 30 and 300 times smaller: its start step from
    # rest (3.4 rad/s in 1 ms) scales with kg, so these are nearer the motion limits
    (0.0249, 0.551, 0.1277, 251.93, 5.545, 0.1685, 169.16, 6.780, 2.0, 1.06),
    (0.0249, 0.551, 0.1277, 251.93, 5.545, 0.1685, 169.16, 6.780, 1.0, 1.06),
)


#: a further start of stage 1 with eq. 8 as printed (``--mode paper``): the best of session 4's search
#: for that clearance model (then D3(10.4 s) = -83.1 mm), rounded, so this search is no weaker than that one
PAPER_STAGE1_STARTS = ((0.0442, 0.200, 0.1217, 205.64, 4.812, 0.1725, 211.06, 6.819, 1.300, math.log10(3.0)),)


def fit(
    mode: str = "segment",
    restarts: int = 2,
    seed: int = 0,
    maxfev: int = 1000,
    stage1_from: Path | None = None,
    joint_acceleration: float | None = None,
) -> dict[str, Any]:
    """Run the optimisation; return both stages' parameters, figures and which conditions each meets.

    Stage ``without_only`` fits the without-avoidance figures alone (can this clearance
    model reach them at all?); stage ``all`` continues from it with the with-avoidance
    conditions (:func:`~shad_diagrams.fit_objective.ya_penalty`) and the motion limits over
    the run with avoidance (:func:`~shad_diagrams.fit_objective.limit_penalty`). The study
    runs the stage ``all`` result if it meets every condition, or every condition but y_a's
    decrease (a trajectory within the motion limits that meets the paper's numbers), else
    the ``without_only`` one.

    Parameters
    ----------
    mode : {"segment", "paper"}
        Clearance model (the segment distance, or eq. 8 as printed).
    restarts : int
        Nelder-Mead runs per stage from the best so far and perturbed copies of it (stage 2 runs
        one more from each of :data:`STAGE2_STARTS`).
    seed : int
        Seed of the perturbations.
    maxfev : int
        Evaluations per Nelder-Mead run.
    stage1_from : Path, optional
        Take stage ``without_only``'s parameters from this fit file instead of fitting them again (stage 1
        does not see the avoidance or the limits, so it finds the same result); its figures are recomputed.
    joint_acceleration : float, optional
        Revolute-joint acceleration limit (rad/s^2) instead of the committed one
        (:func:`~shad_diagrams.fit_objective.limits_with`).
    """
    from scipy.optimize import minimize

    limits = limits_with(joint_acceleration)
    rng = np.random.default_rng(seed)
    scale = np.array([0.3, 0.5, 0.03, 20.0, 1.0, 0.03, 20.0, 1.0, 0.3, 0.3])
    best = start_vector()
    stages = {}
    opts = {"maxfev": maxfev, "xatol": 1e-4, "fatol": 1e-4}
    for stage, weight in (("without_only", 0.0), ("all", 1.0)):
        if stage == "without_only" and stage1_from is not None:
            earlier = _read_fit(stage1_from)["stages"]["without_only"]
            best = np.array([earlier["params"][k] for k in NAMES])
            f = figures(study_from(best, mode), limits=limits)
            stages[stage] = {
                "cost": float(earlier["cost"]),
                "params": earlier["params"],
                "figures": f,
                "meets": meets(f),
            }
            continue
        best_cost = cost(best, mode, weight, limits)
        # stage 2 also starts from earlier candidates; then perturbed copies of the best so far
        extra = STAGE2_STARTS if weight else (PAPER_STAGE1_STARTS if mode == "paper" else ())
        starts = [best] + [np.array(x) for x in extra]
        for k in range(len(starts) + restarts - 1):
            x0 = starts[k] if k < len(starts) else best + scale * rng.normal(size=best.size) * 0.5
            r = minimize(cost, x0, args=(mode, weight, limits), method="Nelder-Mead", options=opts)
            if r.fun < best_cost:
                best, best_cost = r.x, float(r.fun)
        f = figures(study_from(best, mode), limits=limits)
        stages[stage] = {
            "cost": best_cost,
            "params": dict(zip(NAMES, (float(v) for v in best))),
            "figures": f,
            "meets": meets(f),
        }
    # stage 2 when it meets every condition, or every one but y_a's decrease (then the study runs a safe
    # trajectory that meets the paper's numbers and reports y_a as a mismatch); else stage 1
    safe = all(v for k, v in stages["all"]["meets"].items() if k != "ya_decreases")
    chosen = "all" if safe else "without_only"
    best = np.array([stages[chosen]["params"][k] for k in NAMES])
    study = study_from(best, mode)
    return {
        "command": command_line(mode, restarts, maxfev, seed, stage1_from, joint_acceleration),
        "mode": mode,
        "chosen_stage": chosen,
        "cost": stages[chosen]["cost"],
        "params": stages[chosen]["params"],
        "stages": stages,
        "study": {
            "th4_start": study.th4_start,
            "hold": study.hold,
            "moves": [list(m) for m in study.moves],
            "end_hold": study.end_hold,
            "kg": study.kg,
            "gamma": study.gamma,
        },
        "figures": stages[chosen]["figures"],
        "meets": stages[chosen]["meets"],
        "targets": TARGETS,
        "tolerances": TOLERANCES,
        "motion_limits": {k: np.asarray(v).tolist() for k, v in limits.items()},
    }


def command_line(
    mode: str,
    restarts: int,
    maxfev: int,
    seed: int,
    stage1_from: Path | None = None,
    joint_acceleration: float | None = None,
) -> str:
    """The command that writes a fit file with these settings (recorded in the file).

    Parameters
    ----------
    mode : str
        Clearance model.
    restarts, maxfev, seed : int
        Settings of :func:`fit`.
    stage1_from : Path, optional
        The fit file stage 1 was taken from (recorded by name, in the repository's data folder).
    joint_acceleration : float, optional
        The revolute-joint acceleration limit, when not the committed one.
    """
    cmd = f"python -m shad_diagrams.fit_trajectory --mode {mode} --restarts {restarts} --maxfev {maxfev} --seed {seed}"
    if stage1_from is not None:
        cmd += f" --stage1-from {Path(stage1_from).name}"
    if joint_acceleration is not None:
        cmd += f" --joint-acceleration {joint_acceleration:g}"
    return cmd


def _read_fit(path: Path) -> dict[str, Any]:
    """A fit file's content; a one-line error naming the file if it is not one."""
    try:
        data = json.loads(Path(path).read_text())
        data["stages"]["without_only"]["params"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{Path(path).name}: not a fit file of this command ({exc})") from None
    return dict(data)


def params_file(mode: str) -> Path:
    """Where the committed fit of a clearance model lives (the study reads the ``segment`` one).

    Parameters
    ----------
    mode : {"segment", "paper"}
        Clearance model.
    """
    return PARAMS_FILE if mode == "segment" else PARAMS_FILE.with_name(f"obstacle_trajectory_{mode}.json")


def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested figures as one level, ``"ya_exponential_fit.a"``."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def check(path: Path) -> list[str]:
    """Re-run a fit file's stage parameters (no re-fit); list every figure that differs from the file.

    The runs are deterministic, so the figures must agree to rounding (1e-9 relative);
    a difference means the code changed since the file was written: re-run the command.

    Parameters
    ----------
    path : Path
        A file written by this command.
    """
    try:
        data = json.loads(path.read_text())
        stages, mode, chosen = data["stages"], data["mode"], data["chosen_stage"]
    except (OSError, ValueError, KeyError) as exc:
        return [f"{path.name}: not a fit file of this command ({exc})"]
    limits = None
    if "motion_limits" in data:  # the limits the file was fitted against (a scan's may differ from the committed)
        limits = {
            k: (np.asarray(v, dtype=float) if isinstance(v, list) else float(v))
            for k, v in data["motion_limits"].items()
        }
    problems = []
    for name, stage in stages.items():
        x = np.array([stage["params"][k] for k in NAMES])
        again, stored = _flat(figures(study_from(x, mode), limits=limits)), _flat(stage["figures"])
        for key in sorted(set(again) | set(stored)):
            a, b = again.get(key), stored.get(key)
            # a second difference of the 1 ms log turns rounding of q (1e-16 rad) into 1e-10 rad/s^2: the
            # accelerations agree to that, not to 1e-12
            atol = 1e-8 if "acceleration" in key else 1e-12
            if isinstance(a, str) or isinstance(b, str):  # a name (which link point): equal, not close
                same = a == b
            else:
                same = (
                    a is not None
                    and b is not None
                    and np.allclose(
                        np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=1e-9, atol=atol, equal_nan=True
                    )
                )
            if not same:
                problems.append(f"{path.name}: stage {name!r} figure {key!r} is {b!r} in the file, {a!r} now")
    if data.get("params") != stages[chosen]["params"]:
        problems.append(f"{path.name}: 'params' are not those of the chosen stage {chosen!r}")
    return problems


def main(argv: list[str] | None = None) -> int:
    """Command line: fit and write the parameters (JSON), or ``--check`` a written file without re-fitting.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default: ``sys.argv[1:]``).
    """
    p = argparse.ArgumentParser(prog="python -m shad_diagrams.fit_trajectory", description=__doc__.splitlines()[0])
    p.add_argument("--mode", choices=("segment", "paper"), default="segment", help="clearance model")
    p.add_argument("--restarts", type=int, default=2, help="Nelder-Mead runs per stage")
    p.add_argument("--maxfev", type=int, default=1000, help="evaluations per Nelder-Mead run")
    p.add_argument("--seed", type=int, default=0, help="seed of the restarts' perturbations")
    p.add_argument(
        "--out", type=Path, default=None, help="where to write the parameters (JSON; default: the committed file)"
    )
    p.add_argument("--check", action="store_true", help="re-run the file's parameters and compare, without fitting")
    p.add_argument(
        "--stage1-from",
        type=Path,
        default=None,
        help="take stage 1 (without avoidance) from this fit file (a path, or a file name in the data folder)",
    )
    p.add_argument(
        "--joint-acceleration",
        type=float,
        default=None,
        help="revolute-joint acceleration limit, rad/s^2 (default: the committed motion_limits.json)",
    )
    p.add_argument(
        "--explain",
        action="store_true",
        help="print how the task motion and the null-space term changed y_a's exponent in each stage of the file",
    )
    a = p.parse_args(argv)
    out = a.out or params_file(a.mode)
    if a.explain:
        from .obstacle_limits import explain

        return explain(out)
    if a.check:
        problems = check(out)
        for line in problems:
            print(line)
        print(f"{out.name}: {'differs' if problems else 'reproduced by the current code'}")
        return 1 if problems else 0
    stage1 = a.stage1_from
    if stage1 is not None and not stage1.exists() and (PARAMS_FILE.parent / stage1.name).exists():
        stage1 = PARAMS_FILE.parent / stage1.name
    try:
        result = fit(
            a.mode,
            restarts=a.restarts,
            seed=a.seed,
            maxfev=a.maxfev,
            stage1_from=stage1,
            joint_acceleration=a.joint_acceleration,
        )
    except (ValueError, sb.ParameterError) as exc:  # bad option or file: one line, nothing written
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".part")  # a fit interrupted or failing never leaves a half-written file
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    tmp.replace(out)
    print(json.dumps({k: {"cost": v["cost"], "meets": v["meets"]} for k, v in result["stages"].items()}, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
