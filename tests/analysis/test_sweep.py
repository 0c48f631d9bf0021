"""sweep(): grid, cases and seeds as one batched run, chunked, on processes and on Dask -- one table."""

from __future__ import annotations

import functools
import threading

import numpy as np
import pandas as pd
import pytest

import shad_blocks as sb
from shad_blocks.analysis import SweepError, sweep

DT, T_END, F0 = 1e-3, 2.0, 10.0
GRID = {"mass.value": [50.0, 100.0, 200.0], "damping.k": [50.0, 100.0, 200.0]}


def admittance_1d(noise_std: float = 0.0) -> sb.Diagram:
    """A 1-D admittance 1/(M s + B) and an integrator, driven by a 10 N step (plus optional noise).

    a = (F - B v) / M, v and x forward-Euler integrators; M is ``mass.value``, B ``damping.k``.
    """
    d = sb.Diagram("admittance_1d", dt=DT)
    d.add("step", sb.Step(amplitude=F0, t_step=0.0))
    d.add("noise", sb.WhiteNoise(std=noise_std, seed=0))
    d.add("force", sb.Sum("++"))
    d.add("net", sb.Sum("+-"))
    d.add("mass", sb.Constant(100.0))
    d.add("acc", sb.Product("*/"))
    d.add("vel", sb.Integrator())
    d.add("damping", sb.Gain(100.0))
    d.add("pos", sb.Integrator())
    d.connect("step", "force.u1")
    d.connect("noise", "force.u2")
    d.connect("force", "net.u1")
    d.connect("damping", "net.u2")
    d.connect("net", "acc.u1")
    d.connect("mass", "acc.u2")
    d.connect("acc", "vel")
    d.connect("vel", "damping")
    d.connect("vel", "pos")
    return d


noisy = functools.partial(admittance_1d, noise_std=5.0)


def final_position(res: sb.Results) -> dict[str, np.ndarray]:
    """The final position, the mean position and the peak velocity of every member."""
    return {
        "x_end": res["pos"][:, -1],
        "x_mean": res["pos"].mean(axis=1),  # a reduction over time: must round alike in every chunk
        "v_max": res["vel"].max(axis=1),
    }


def analytic(M: np.ndarray, B: np.ndarray, t: float = T_END) -> np.ndarray:
    return F0 / B * (t - M / B * (1 - np.exp(-B * t / M)))


def assert_same_table(a: pd.DataFrame, b: pd.DataFrame) -> None:
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    for col in a.columns:  # bitwise, not merely equal
        if a[col].dtype.kind == "f":
            assert a[col].to_numpy().tobytes() == b[col].to_numpy().tobytes(), col


@pytest.fixture(scope="module")
def reference() -> pd.DataFrame:
    """The single batched run of the 3 x 3 grid crossed with 2 seeds (N = 18)."""
    return sweep(noisy, GRID, seeds={"noise.seed": [1, 2]}, t_end=T_END, metrics=final_position, log=["pos", "vel"])


# -- what a sweep computes ---------------------------------------------------------------------------------


def test_grid_is_a_full_factorial_matching_the_closed_form() -> None:
    table = sweep(admittance_1d, GRID, t_end=T_END, metrics=final_position, log=["pos", "vel"])
    assert list(table.columns) == ["mass.value", "damping.k", "x_end", "x_mean", "v_max"]
    assert table.index.name == "member" and list(table.index) == list(range(9))
    # row-major: the last key varies fastest
    assert table["mass.value"].tolist() == [50.0] * 3 + [100.0] * 3 + [200.0] * 3
    assert table["damping.k"].tolist() == [50.0, 100.0, 200.0] * 3
    expected = analytic(table["mass.value"].to_numpy(), table["damping.k"].to_numpy())
    np.testing.assert_allclose(table["x_end"], expected, rtol=2e-3)
    np.testing.assert_allclose(
        table["v_max"],
        F0 / table["damping.k"] * (1 - np.exp(-table["damping.k"] * T_END / table["mass.value"])),
        rtol=2e-3,
    )
    # each row is exactly the single (unbatched) run with those parameters
    d = admittance_1d()
    for _, row in table.iterrows():
        res = d.simulate(T_END, params={"mass.value": row["mass.value"], "damping.k": row["damping.k"]})
        assert res["pos"][-1] == row["x_end"]


def test_cases_are_an_explicit_list_in_the_given_order() -> None:
    cases = [
        {"mass.value": 200.0, "damping.k": 50.0},
        {"mass.value": 50.0, "damping.k": 200.0},
        {"mass.value": 100.0, "damping.k": 100.0},
    ]
    table = sweep(admittance_1d, cases=cases, t_end=T_END, metrics=final_position, log=["pos", "vel"])
    grid = sweep(admittance_1d, GRID, t_end=T_END, metrics=final_position, log=["pos", "vel"])
    assert table[["mass.value", "damping.k"]].to_dict("records") == cases
    for i, case in enumerate(cases):
        row = grid[(grid["mass.value"] == case["mass.value"]) & (grid["damping.k"] == case["damping.k"])]
        assert row["x_end"].item() == table.loc[i, "x_end"]  # membership in a batch changes nothing
    # a DataFrame of cases, one per row
    framed = sweep(admittance_1d, cases=pd.DataFrame(cases), t_end=T_END, metrics=final_position, log=["pos", "vel"])
    assert_same_table(framed, table)


def test_seeds_are_crossed_with_every_grid_point(reference: pd.DataFrame) -> None:
    assert len(reference) == 18
    assert list(reference.columns[:3]) == ["mass.value", "damping.k", "noise.seed"]
    assert reference["noise.seed"].tolist() == [1, 2] * 9  # replicates innermost
    pairs = reference.groupby(["mass.value", "damping.k"])["x_end"]
    assert (pairs.nunique() == 2).all()  # the seed changes the noise
    # member (M=100, B=200, seed=2) is the single run with that seed
    row = reference[
        (reference["mass.value"] == 100.0) & (reference["damping.k"] == 200.0) & (reference["noise.seed"] == 2)
    ]
    res = noisy().simulate(T_END, params={"mass.value": 100.0, "damping.k": 200.0, "noise.seed": 2})
    assert res["pos"][-1] == row["x_end"].item()


def test_several_seed_lists_are_zipped_into_replicates() -> None:
    def ends(res: sb.Results) -> dict[str, np.ndarray]:
        return {"x_end": res["pos"][:, -1]}

    table = sweep(noisy, seeds={"noise.seed": [3, 4, 5], "step.t_step": [0.0, 0.5, 1.0]}, t_end=T_END, metrics=ends)
    assert table[["noise.seed", "step.t_step"]].values.tolist() == [[3, 0.0], [4, 0.5], [5, 1.0]]


def test_array_values_and_a_dataframe_of_metrics() -> None:
    def build() -> sb.Diagram:
        d = sb.Diagram("vec", dt=0.1)
        d.add("k", sb.Constant(np.zeros(2)))
        d.add("i", sb.Integrator(x0=np.zeros(2)))
        d.connect("k", "i")
        return d

    def metrics(res: sb.Results) -> pd.DataFrame:
        return pd.DataFrame({"y0": res["i"][:, -1, 0], "y1": res["i"][:, -1, 1]})

    table = sweep(build, cases=[{"k.value": np.array([1.0, 2.0])}, {"k.value": [3.0, 4.0]}], t_end=1.0, metrics=metrics)
    assert table["k.value"].tolist() == [(1.0, 2.0), (3.0, 4.0)]
    np.testing.assert_allclose(table[["y0", "y1"]].to_numpy(), [[1.0, 2.0], [3.0, 4.0]])


# -- the same table however the members are split and wherever they run ------------------------------------------


@pytest.mark.parametrize("chunk_size", [1, 4, 5, 17, 100])
def test_chunked_runs_give_the_same_table(reference: pd.DataFrame, chunk_size: int) -> None:
    table = sweep(
        noisy,
        GRID,
        seeds={"noise.seed": [1, 2]},
        t_end=T_END,
        metrics=final_position,
        log=["pos", "vel"],
        chunk_size=chunk_size,
        progress=False,
    )
    assert_same_table(table, reference)


def test_a_diagram_object_works_as_build(reference: pd.DataFrame) -> None:
    d = noisy()
    d.simulate(0.01)  # compiled: its generated code is not pickled, workers recompile
    table = sweep(
        d, GRID, seeds={"noise.seed": [1, 2]}, t_end=T_END, metrics=final_position, log=["pos", "vel"], chunk_size=7
    )
    assert_same_table(table, reference)


@pytest.mark.slow
def test_two_worker_processes_give_the_same_table(reference: pd.DataFrame) -> None:
    table = sweep(
        noisy, GRID, seeds={"noise.seed": [1, 2]}, t_end=T_END, metrics=final_position, log=["pos", "vel"], processes=2
    )
    assert_same_table(table, reference)
    # a Diagram object (pickled without its compiled code), more chunks than workers
    table = sweep(
        noisy(),
        GRID,
        seeds={"noise.seed": [1, 2]},
        t_end=T_END,
        metrics=final_position,
        log=["pos", "vel"],
        processes=2,
        chunk_size=5,
    )
    assert_same_table(table, reference)


@pytest.mark.slow
def test_errors_in_worker_processes_come_back_with_their_context() -> None:
    with pytest.raises(SweepError, match=r"sweep \(members \d\.\.\d, chunk [12] of 2\): metric 'bad' has shape \(1,\)"):
        sweep(admittance_1d, GRID, t_end=0.1, metrics=wrong_length, processes=2)


def wrong_length(res: sb.Results) -> dict[str, np.ndarray]:
    return {"bad": res["pos"][:1, -1]}


def test_a_dask_cluster_gives_the_same_table(reference: pd.DataFrame) -> None:
    distributed = pytest.importorskip("distributed")
    cluster_kw = dict(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None)
    with distributed.LocalCluster(**cluster_kw) as cluster:
        with distributed.Client(cluster) as client:
            table = sweep(
                noisy,
                GRID,
                seeds={"noise.seed": [1, 2]},
                t_end=T_END,
                metrics=final_position,
                log=["pos", "vel"],
                scheduler=client,
            )
            assert_same_table(table, reference)
            with pytest.raises(SweepError, match=r"chunk [12] of 2\): metric 'bad' has shape \(1,\)"):
                sweep(admittance_1d, GRID, t_end=0.1, metrics=wrong_length, scheduler=client)
        # a scheduler address: sweep opens and closes its own client
        table = sweep(
            noisy,
            GRID,
            seeds={"noise.seed": [1, 2]},
            t_end=T_END,
            metrics=final_position,
            log=["pos", "vel"],
            scheduler=cluster.scheduler_address,
            chunk_size=3,
        )
        assert_same_table(table, reference)


# -- progress ---------------------------------------------------------------------------------------------------


def test_progress_bar_over_chunks(capsys: pytest.CaptureFixture[str]) -> None:
    kw = dict(grid=GRID, t_end=0.1, metrics=final_position, log=["pos", "vel"])
    sweep(admittance_1d, chunk_size=3, progress=True, **kw)
    assert "chunk" in capsys.readouterr().err
    sweep(admittance_1d, chunk_size=3, progress=False, **kw)
    sweep(admittance_1d, chunk_size=1, progress=None, **kw)  # auto: off when stderr is not a terminal
    assert capsys.readouterr().err == ""


# -- errors that name the thing at fault ---------------------------------------------------------------------------


def ends(res: sb.Results) -> dict[str, np.ndarray]:
    return {"x_end": res["pos"][:, -1]}


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        (
            {"grid": {"dampng.k": [1.0]}},
            sb.ParameterError,
            r"sweep: grid\['dampng.k'\]: params: no block 'dampng' for 'dampng.k'\. Did you mean 'damping'\?",
        ),
        (
            {"grid": {"damping.gain": [1.0]}},
            sb.ParameterError,
            r"sweep: grid\['damping.gain'\]: params: block 'damping' \(Gain\) has no parameter 'gain'",
        ),
        ({"cases": [{"pos.x00": 1.0}]}, sb.ParameterError, r"sweep: cases\['pos.x00'\]: .*no parameter 'x00'"),
        ({"seeds": {"nois.seed": [1]}}, sb.ParameterError, r"sweep: seeds\['nois.seed'\]: .*Did you mean 'noise'"),
        (
            {"grid": {"noise.std": [1.0, -2.0]}},
            sb.ParameterError,
            r"sweep: grid\['noise.std'\] = -2.0: block 'noise': parameter 'std' must be >= 0",
        ),
        (
            {"seeds": {"noise.seed": [0, 1.5]}},
            sb.ParameterError,
            r"sweep: seeds\['noise.seed'\] = 1.5: block 'noise': parameter 'seed' must be a whole number",
        ),
        ({"grid": {}}, SweepError, "sweep: grid is empty"),
        ({"grid": {"damping.k": []}}, SweepError, r"sweep: grid\['damping.k'\] has no values"),
        ({"grid": {"damping.k": 3.0}}, TypeError, r"sweep: grid\['damping.k'\] must be a list of values, got float"),
        ({"grid": {"damping": [1.0]}}, SweepError, r"grid key 'damping' must name a parameter as 'block path.param"),
        ({"grid": GRID, "cases": [{"damping.k": 1.0}]}, SweepError, "give grid= .* or cases= .*, not both"),
        ({}, SweepError, "nothing to sweep"),
        ({"cases": []}, SweepError, "cases is empty"),
        ({"cases": {"damping.k": 1.0}}, TypeError, "cases must be a list of dicts, got dict"),
        ({"cases": [{"damping.k": 1.0}, 2.0]}, TypeError, r"cases\[1\] must be a dict"),
        (
            {"cases": [{"damping.k": 1.0}, {"mass.value": 2.0}]},
            SweepError,
            r"cases\[1\] sets other parameters than cases\[0\].*missing: \['damping.k'\], extra: \['mass.value'\]",
        ),
        (
            {"seeds": {"noise.seed": [1, 2], "step.t_step": [0.0]}},
            SweepError,
            r"need the same length; got \{'noise.seed': 2, 'step.t_step': 1\}",
        ),
        (
            {"grid": {"noise.seed": [1]}, "seeds": {"noise.seed": [1]}},
            SweepError,
            r"\['noise.seed'\] given both in seeds and in grid",
        ),
        ({"grid": GRID, "chunk_size": 0}, SweepError, "chunk_size must be a positive number of members, got 0"),
        (
            {"grid": GRID, "processes": 2, "scheduler": "tcp://127.0.0.1:1"},
            SweepError,
            "give processes= .* or scheduler= .*, not both",
        ),
        ({"grid": GRID, "t_end": 0.0005}, sb.ParameterError, r"sweep: t_end = 0.0005 s is not a multiple of dt"),
        ({"grid": GRID, "log": ["position"]}, sb.WiringError, r"sweep: log: no signal 'position'"),
    ],
)
def test_clear_errors(kwargs: dict, error: type, message: str) -> None:
    kwargs = {"t_end": 0.1, "metrics": ends, **kwargs}
    with pytest.raises(error, match=message):
        sweep(noisy, **kwargs)


@pytest.mark.parametrize(
    ("metrics", "error", "message"),
    [
        (wrong_length, SweepError, r"sweep \(members 0\.\.8\): metric 'bad' has shape \(1,\), expected \(9,\)"),
        (lambda res: {"x": res["pos"][:, -1].sum()}, SweepError, r"metric 'x' has shape \(\), expected \(9,\)"),
        (lambda res: {"x": res["pos"][:, -2:]}, SweepError, r"metric 'x' has shape \(9, 2\), expected \(9,\)"),
        (lambda res: res["pos"][:, -1], TypeError, "metrics.results. must return a dict .* got ndarray"),
        (lambda res: pd.DataFrame({"x": [1.0]}), SweepError, "metrics returned a DataFrame of 1 rows, expected 9"),
        (lambda res: {}, SweepError, "metrics returned no metric"),
        (
            lambda res: {"damping.k": res["pos"][:, -1]},
            SweepError,
            r"metric name\(s\) \['damping.k'\] are also swept parameters",
        ),
        ("x_end", TypeError, "sweep: metrics must be a function of the results, got str"),
    ],
)
def test_metrics_errors(metrics: object, error: type, message: str) -> None:
    with pytest.raises(error, match=message):
        sweep(admittance_1d, GRID, t_end=0.1, metrics=metrics)


def test_a_failing_chunk_is_named() -> None:
    def guard(t: float, u: np.ndarray, limit: np.ndarray) -> np.ndarray:
        if np.any(np.abs(u) > limit):
            raise ValueError("position beyond the limit")
        return u

    def build() -> sb.Diagram:
        d = admittance_1d()
        d.add("guard", sb.Function(guard, inputs={"u": ()}, outputs={"y": ()}, params={"limit": 1.0}))
        d.connect("pos", "guard")
        return d

    with pytest.raises(sb.SimulationError, match=r"sweep \(members 2\.\.3, chunk 2 of 2\): block 'guard' .*limit"):
        sweep(build, grid={"guard.limit": [1.0, 2.0, 3.0, 1e-6]}, t_end=0.5, metrics=ends, chunk_size=2)


def test_a_parameter_batched_in_the_diagram_itself_is_refused() -> None:
    def build() -> sb.Diagram:
        d = admittance_1d()
        d["mass"].set_param("value", sb.Batch([100.0, 200.0]))
        return d

    with pytest.raises(sb.BatchSizeError, match=r"mass.value \(N=2\) are batched in the diagram itself"):
        sweep(build, grid={"damping.k": [1.0, 2.0]}, t_end=0.1, metrics=ends)
    # sweeping it too is fine
    table = sweep(build, grid={"damping.k": [1.0], "mass.value": [100.0, 200.0]}, t_end=0.1, metrics=ends)
    assert len(table) == 2


def test_build_must_give_a_picklable_diagram() -> None:
    with pytest.raises(TypeError, match="build must be a Diagram or a function returning one, got int"):
        sweep(3, grid=GRID, t_end=0.1, metrics=ends)
    with pytest.raises(TypeError, match=r"build\(\) returned dict, expected a shad_blocks Diagram"):
        sweep(dict, grid=GRID, t_end=0.1, metrics=ends)
    with pytest.raises(TypeError, match="build cannot be pickled for the worker processes"):
        sweep(Unpicklable(), grid=GRID, t_end=0.1, metrics=ends, processes=2)


class Unpicklable:
    """A build callable holding a lock: no pickler can send it to a worker."""

    def __init__(self) -> None:
        self.lock = threading.Lock()

    def __call__(self) -> sb.Diagram:
        return admittance_1d()


def test_sweep_is_exported_at_the_top_level() -> None:
    assert sb.sweep is sweep and "sweep" in sb.__all__
