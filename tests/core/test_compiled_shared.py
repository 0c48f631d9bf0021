"""A batched compiled run computes what every member computes alike once per tick (issue 20).

Sources and memoryless blocks fed only by them, with no batched parameter,
are computed once per tick on the first member and copied to the others
(``m->sh``, ``GeneratedModel.shared_flags``); a batched parameter makes its
block (and what it feeds) a member's own again. Either way the run equals
the interpreted one, and a per-tick stepper computes everything.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import control
import numpy as np
import pytest

import shad_blocks as sb
from shad_blocks.cgen import run as crun


@pytest.fixture(autouse=True, scope="module")
def _cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    mp = pytest.MonkeyPatch()
    mp.setenv("SHAD_BLOCKS_CACHE_DIR", str(tmp_path_factory.mktemp("compiled_cache")))
    yield
    mp.undo()


def diagram(amp: object = 2.0, kp: object = 5.0, seed: object = 3) -> sb.Diagram:
    """Sine + noise -> sum (memoryless, fed by sources) -> a lag -> gain; a slow noise source (period 3)."""
    d = sb.Diagram("shared", dt=1e-3)
    d.add("sine", sb.Sine(amplitude=amp, frequency=1.0))
    d.add("noise", sb.WhiteNoise(std=0.5, seed=seed))
    d.add("slow", sb.WhiteNoise(std=1.0, seed=11, sample_period=3e-3))
    d.add("sum", sb.Sum("+++"))
    d.add("lag", sb.TransferFunction(control.tf([1.0], [0.05, 1.0])))
    d.add("kp", sb.Gain(kp))
    d.connect("sine", "sum.u1")
    d.connect("noise", "sum.u2")
    d.connect("slow", "sum.u3")
    d.connect("sum", "lag")
    d.connect("lag", "kp")
    return d


def shared_paths(d: sb.Diagram, params: dict | None = None) -> set[str]:
    prep, _ = crun.prepared(d.compile().plan, params, None)
    flags, _ = prep.gm.shared_flags(prep.ctx)
    return {c.path for c, f in zip(prep.gm.shared_candidates, flags) if f}


@pytest.mark.parametrize(
    ("kw", "shared"),
    [
        ({"kp": sb.Batch([1.0, 2.0, 3.0])}, {"sine", "noise", "slow", "sum"}),
        ({"amp": sb.Batch([1.0, 2.0, 3.0])}, {"noise", "slow"}),
        ({"seed": sb.Batch([1, 2, 3])}, {"sine", "slow"}),
    ],
)
def test_shared_blocks_and_the_run_equal_the_interpreted_run(kw: dict, shared: set[str]) -> None:
    d = diagram(**kw)
    assert shared_paths(d) == shared
    names = ["sine", "noise", "slow", "sum", "lag", "kp"]
    ref = d.simulate(0.5, mode="interpreted", log=names)
    ((pname, values),) = kw.items()
    singles = [diagram(**{pname: v}).simulate(0.5, mode="compiled", log=names) for v in values.values]
    for _ in range(2):  # the first run sets the structs up, the second copies them (template)
        got = d.simulate(0.5, mode="compiled", log=names)
        for name in names:  # numpy's SIMD sin may differ from libm's by an ulp
            np.testing.assert_allclose(got[name], ref[name], rtol=0, atol=1e-12, err_msg=name)
            for i, single in enumerate(singles):  # C against C: a shared block gives the member's own bits
                np.testing.assert_array_equal(got[name][i], single[name], err_msg=f"{name} [{i}]")
    # the members differ where they should (an independent check that nothing was shared too far)
    assert not np.array_equal(got["kp"][0], got["kp"][1])


def test_unbatched_run_shares_nothing_and_the_source_is_the_same() -> None:
    d = diagram()
    assert shared_paths(d) == set()
    a = crun.prepared(d.compile().plan, None, None)[0].source
    b = crun.prepared(d.compile().plan, {"kp.k": sb.Batch([1.0, 2.0])}, None)[0].source
    assert a == b  # which blocks are shared is run data (m->sh), never a recompilation


def test_stepper_after_a_batched_run_computes_every_block() -> None:
    d = diagram()
    d.simulate(0.05, mode="compiled", params={"kp.k": sb.Batch([1.0, 2.0])}, log=[])  # flags its own structs
    st = d.compile().stepper(executor="c", watch=["kp"])
    ref = d.simulate(0.05, mode="interpreted", log=["kp"])
    j = st.signal_index("kp")
    for k in range(50):
        st.step([])  # outputs of tick k, then the updates
        assert abs(float(st.signal(j)) - float(ref["kp"][k])) <= 1e-12, k
