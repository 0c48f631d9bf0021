"""Van der Pol (mu = 1, 20 s) through the continuous-time solvers: speed and error, printed (never asserted).

* ``ode4``, dt = 1 ms, interpreted: the fixed-step classic Runge-Kutta, 4 derivative evaluations per tick;
* ``dopri5`` at several tolerances, dt = 1 ms (the internal steps land on every tick, so at most one
  step per tick at loose tolerances) and dt = 0.1 s (the base grid only bounds the step);
* the error: max over the logged ticks of ``|x - x_ref|``, the reference ``solve_ivp`` (DOP853,
  rtol = atol = 1e-13) evaluated on the same ticks by its dense output.

``steps/s`` counts base steps (ticks) per second of wall time; ``solver steps`` are the
variable-step solver's accepted internal steps. Best of ``--repeats`` runs.

Run: python benchmarks/continuous.py [--repeats R] [--t-end T]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import scipy.integrate

import shad_blocks as sb


def vdp(t: float, x: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Van der Pol, batch-aware: ``x'' - mu (1 - x^2) x' + x = 0``."""
    return np.stack((x[:, 1], mu * (1.0 - x[:, 0] ** 2) * x[:, 1] - x[:, 0]), axis=1)


def diagram(dt: float) -> sb.Diagram:
    d = sb.Diagram("vdp", dt=dt)
    d.add("vdp", sb.ODE(vdp, x0=[2.0, 0.0], params={"mu": 1.0}))
    return d


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--t-end", type=float, default=20.0)
    args = ap.parse_args()
    t_end = args.t_end
    ref = scipy.integrate.solve_ivp(
        lambda t, x: [x[1], (1 - x[0] ** 2) * x[1] - x[0]],
        (0, t_end),
        [2.0, 0.0],
        method="DOP853",
        rtol=1e-13,
        atol=1e-13,
        dense_output=True,
    ).sol
    cases: list[tuple[str, float, dict[str, object]]] = [("ode4", 1e-3, {"solver": "ode4"})]
    for tol in (1e-6, 1e-9):
        cases.append((f"dopri5 rtol=atol={tol:g}", 1e-3, {"solver": "dopri5", "rtol": tol, "atol": tol}))
    for tol in (1e-6, 1e-9, 1e-12):
        cases.append((f"dopri5 rtol=atol={tol:g}", 0.1, {"solver": "dopri5", "rtol": tol, "atol": tol}))
    print(
        f"Van der Pol mu = 1, {t_end:g} s, interpreted; {platform.processor() or platform.machine()}, "
        f"Python {platform.python_version()}; best of {args.repeats}"
    )
    print(f"{'solver':<28} {'dt':>7} {'steps/s':>12} {'solver steps':>13} {'evaluations':>12} {'max error':>10}")
    for name, dt, kw in cases:
        d = diagram(dt)
        d.simulate(10 * dt, **kw)  # warm the compile cache
        best, res = np.inf, None
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            res = d.simulate(t_end, **kw)
            best = min(best, time.perf_counter() - t0)
        assert res is not None
        err = float(np.max(np.abs(res["vdp"] - ref(res.t).T)))
        n = len(res.t) - 1
        steps = res.meta.get("steps", n)
        evals = res.meta.get("evaluations", 4 * n)
        print(f"{name:<28} {dt:>7g} {n / best:>12,.0f} {steps:>13,} {evals:>12,} {err:>10.2e}")


if __name__ == "__main__":
    main()
