"""The variable-step solver (Dormand-Prince 5(4)) against solve_ivp and exact solutions; its options and errors."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

import shad_blocks as sb


def _vdp(t: float, x: np.ndarray, mu: np.ndarray) -> np.ndarray:
    return np.stack((x[:, 1], mu * (1.0 - x[:, 0] ** 2) * x[:, 1] - x[:, 0]), axis=1)


def _van_der_pol(dt: float, mu: object = 1.0) -> sb.Diagram:
    d = sb.Diagram("vdp", dt=dt)
    d.add("vdp", sb.ODE(_vdp, x0=[2.0, 0.0], params={"mu": mu}))
    return d


def _vdp_reference(t_end: float, mu: float = 1.0) -> object:
    return scipy.integrate.solve_ivp(
        lambda t, x: [x[1], mu * (1 - x[0] ** 2) * x[1] - x[0]],
        (0, t_end),
        [2.0, 0.0],
        method="DOP853",
        rtol=1e-13,
        atol=1e-13,
        dense_output=True,
    ).sol


def test_van_der_pol_against_solve_ivp_at_tight_tolerance() -> None:
    ref = _vdp_reference(10.0)
    errs = {}
    for tol in (1e-6, 1e-10):
        res = _van_der_pol(0.1).simulate(10.0, solver="dopri5", rtol=tol, atol=tol)
        np.testing.assert_array_equal(res.t, np.arange(101) * 0.1)  # the results sit on the base grid
        errs[tol] = float(np.max(np.abs(res["vdp"] - ref(res.t).T)))
        assert res.meta["solver"] == "dopri5" and res.meta["steps"] >= 100
    assert errs[1e-10] < 1e-8, errs
    assert errs[1e-6] < 1e-4, errs
    assert errs[1e-10] < errs[1e-6] / 1000  # the error follows the tolerance


def test_a_stiff_ish_linear_system_against_the_matrix_exponential() -> None:
    A = np.array([[0.0, 1.0], [-1000.0, -1001.0]])  # eigenvalues -1 and -1000
    x0 = np.array([1.0, 0.0])
    d = sb.Diagram("stiff", dt=0.05)
    d.add("zero", sb.Constant(0.0))
    d.add("ss", sb.StateSpace(control.ss(A, [[0.0], [1.0]], np.eye(2), np.zeros((2, 1))), method="continuous", x0=x0))
    d.connect("zero", "ss")
    res = d.simulate(2.0, solver="dopri5", rtol=1e-9, atol=1e-12)
    exact = np.array([scipy.linalg.expm(A * t) @ x0 for t in res.t])
    np.testing.assert_allclose(res["ss"], exact, rtol=0, atol=1e-8)
    # the same run in scipy's own Dormand-Prince takes a similar number of steps (explicit RK on a stiff mode)
    ivp = scipy.integrate.solve_ivp(lambda t, x: A @ x, (0, 2.0), x0, method="RK45", rtol=1e-9, atol=1e-12)
    assert 0.5 < res.meta["steps"] / (len(ivp.t) - 1) < 2.0, (res.meta["steps"], len(ivp.t))


def _sampled_plant(K: float, dt: float) -> sb.Diagram:
    # x' = -x^3 + u with u_k = -K x_{k-1} (a UnitDelay: held over each base step)
    d = sb.Diagram("sampled", dt=dt)
    d.add(
        "x",
        sb.ODE(
            lambda t, x, u: -(x**3) + u.reshape(-1, 1),
            x0=[1.0],
            inputs={"u": ()},
            outputs={"y": ()},
            output=lambda t, x, u: x[:, 0],
        ),
    )
    d.add("z", sb.UnitDelay())
    d.add("k", sb.Gain(-K))
    d.connect("x", "z")
    d.connect("z", "k")
    d.connect("k", "x")
    return d


def test_a_mixed_diagram_is_exact_at_the_ticks() -> None:
    # independent computation: solve_ivp over each base step with the delayed input held
    K, dt, n = 2.0, 0.05, 40
    res = _sampled_plant(K, dt).simulate(n * dt, solver="dopri5", rtol=1e-12, atol=1e-14)
    x, xprev, want = 1.0, 0.0, [1.0]
    for k in range(n):
        u = -K * xprev
        sol = scipy.integrate.solve_ivp(
            lambda t, y, u=u: -(y**3) + u, (k * dt, (k + 1) * dt), [x], method="DOP853", rtol=1e-13, atol=1e-15
        )
        xprev, x = x, float(sol.y[0, -1])
        want.append(x)
    np.testing.assert_allclose(res["x"], want, rtol=0, atol=1e-11)
    # and a held input integrated exactly: x_{k+1} = x_k + dt u_k for an integrator, as with the fixed-step solvers
    d = sb.Diagram("held", dt=dt)
    d.add("x", sb.Integrator(x0=1.0, method="continuous"))
    d.add("z", sb.UnitDelay())
    d.add("k", sb.Gain(-4.0))
    d.connect("x", "z")
    d.connect("z", "k")
    d.connect("k", "x")
    got = d.simulate(n * dt, solver="dopri5")["x"]
    ref = d.simulate(n * dt, solver="ode1")["x"]
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-14)


def test_a_batch_shares_its_steps_and_every_member_meets_the_tolerance() -> None:
    mus = [0.5, 1.0, 2.0]
    tol = 1e-9
    batch = _van_der_pol(0.1, sb.Batch(mus)).simulate(5.0, solver="dopri5", rtol=tol, atol=tol)
    steps = []
    for i, mu in enumerate(mus):
        single = _van_der_pol(0.1, mu).simulate(5.0, solver="dopri5", rtol=tol, atol=tol)
        steps.append(single.meta["steps"])
        exact = _vdp_reference(5.0, mu)(single.t).T
        assert np.max(np.abs(batch["vdp"][i] - exact)) < 1e-7
        assert np.max(np.abs(batch["vdp"][i] - single["vdp"])) < 1e-7
    assert batch.meta["steps"] >= max(steps)  # one step for all: the worst member's


def test_the_solver_steps_and_max_step() -> None:
    d = sb.Diagram("decay", dt=0.5)
    d.add("ode", sb.ODE(lambda t, x: -2.0 * x, x0=[1.0]))
    res = d.simulate(2.0, solver="dopri5", rtol=1e-8, solver_steps=True)
    steps = res.meta["solver_steps"]
    t = steps["t"]
    assert np.all(np.diff(t) > 0) and len(t) == res.meta["steps"]
    assert set(np.arange(1, 5) * 0.5) <= set(t.tolist())  # the steps land on every tick
    np.testing.assert_allclose(steps["ode.x"][:, 0, 0], np.exp(-2.0 * t), rtol=1e-7)
    capped = d.simulate(2.0, solver="dopri5", max_step=0.01)
    assert capped.meta["steps"] >= 200 and capped.meta["max_step"] == 0.01


def test_a_tolerance_that_cannot_be_met_names_the_block_and_the_time() -> None:
    d = sb.Diagram("sing", dt=0.1)
    d.add("calm", sb.ODE(lambda t, x: -x, x0=[1.0]))
    d.add("sing", sb.ODE(lambda t, x: 1.0 / np.abs(t - 0.5 - 1 / 30) + 0 * x, x0=[0.0]))  # not integrable
    with pytest.raises(
        sb.SimulationError,
        match=r"solver 'dopri5' cannot meet rtol = 1e-10, atol = 1e-10 at t = 0\.53333.* s: the step fell to .*; "
        r"the largest error contribution is block 'sing' \(ODE\)",
    ):
        d.simulate(1.0, solver="dopri5", rtol=1e-10, atol=1e-10)


def test_a_chattering_derivative_stops_after_a_bounded_number_of_steps(monkeypatch: pytest.MonkeyPatch) -> None:
    from shad_blocks.core import variable_step

    monkeypatch.setattr(variable_step, "MAX_STEPS_PER_TICK", 2000)
    d = sb.Diagram("chatter", dt=0.1)
    d.add("calm", sb.ODE(lambda t, x: -x, x0=[1.0]))
    d.add("sign", sb.ODE(lambda t, x: -np.sign(x), x0=[0.0123]))  # slides on x = 0 from t = 0.0123 s
    with pytest.raises(
        sb.SimulationError,
        match=r"cannot meet rtol = 1e-10, atol = 1e-10 at t = 0\.01.* s: more than 2000 steps within one base step; "
        r"the largest error contribution is block 'sign' \(ODE\)",
    ):
        d.simulate(1.0, solver="dopri5", rtol=1e-10, atol=1e-10)


def test_solver_options_errors() -> None:
    d = _van_der_pol(0.1)
    with pytest.raises(sb.ParameterError, match=r"rtol, atol set the error control of solver='dopri5'.*'ode4'"):
        d.simulate(1.0, rtol=1e-3, atol=1e-3)
    with pytest.raises(sb.ParameterError, match="rtol must be a finite number >= 1e-14, got -1"):
        d.simulate(1.0, solver="dopri5", rtol=-1)
    with pytest.raises(sb.ParameterError, match="atol must be a finite number >= 0, got nan"):
        d.simulate(1.0, solver="dopri5", atol=float("nan"))
    with pytest.raises(sb.ParameterError, match="max_step must be a time > 0 s, got 0"):
        d.simulate(1.0, solver="dopri5", max_step=0)
    with pytest.raises(sb.ParameterError, match=r"solver must be one of \['ode1', 'ode2', 'ode4', 'dopri5'\]"):
        d.simulate(1.0, solver="rk45")


def test_steppers_and_live_runs_refuse_a_variable_step_solver() -> None:
    d = _van_der_pol(0.001)
    msg = r"solver='dopri5' is variable-step, but a per-tick stepper \(live runs, co-simulation\) is fixed-step only "
    with pytest.raises(sb.ParameterError, match=msg + r"\(block 'vdp' \(ODE\) has continuous states\)"):
        d.compile().stepper(solver="dopri5")
    with pytest.raises(sb.ParameterError, match=msg):
        sb.TickStepper(d, solver="dopri5")
    st = d.compile().stepper(solver="ode2")
    assert st.ctx.solver == "ode2"
    st.ctx.solver = "dopri5"  # forced past the check: the run still refuses it by name
    with pytest.raises(sb.SimulationError, match="solver 'dopri5' is variable-step: this run was not set up for it"):
        st.step([])
