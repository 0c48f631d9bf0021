"""The python route: pythonfmu FMI 2.0 FMUs that run the Python diagram (shad_fmi.python_route).

fmpy loads a pythonfmu FMU in this process: its binary runs the FMU's slave
module in this interpreter, which finds ``shad_blocks`` (and numpy,
pythonfmu) installed here, exactly as an importer's Python would.
"""

from __future__ import annotations

import importlib
import sys
import textwrap
import uuid
import zipfile
from collections.abc import Iterator
from pathlib import Path

import control
import numpy as np
import pytest
import shad_fmi
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from fmu_harness import Fmu, run_fmu
from shad_diagrams.commands.export import main_export
from shad_diagrams.examples import admittance

import shad_blocks as sb

#: same Python, same arithmetic: the FMU must equal simulate() to far better than this
TOL = 1e-9

USER_MODULE = '''
import numpy as np


def soft_saturation(t, u, k):
    """tanh(k u) plus a time-dependent bias: a user function with a parameter, 2 inputs and 2 outputs."""
    return np.tanh(k * u) + 0.1 * np.sin(3.0 * t)
'''


@pytest.fixture
def user_module(tmp_path: Path) -> Iterator[object]:
    """A user's own module (not installed anywhere), importable while the diagram is built."""
    name = f"user_models_{uuid.uuid4().hex[:8]}"
    folder = tmp_path / "user_src"
    folder.mkdir()
    (folder / f"{name}.py").write_text(textwrap.dedent(USER_MODULE))
    sys.path.insert(0, str(folder))
    try:
        yield importlib.import_module(name)
    finally:
        sys.modules.pop(name, None)
        if str(folder) in sys.path:
            sys.path.remove(str(folder))


def user_diagram(fn: object) -> sb.Diagram:
    """A core diagram with a user Function block (vector ports, a parameter), an LTI block and a gain."""
    d = sb.Diagram("user_function", dt=1e-3)
    d.add("sat", sb.Function(fn, inputs={"u": (2,)}, outputs={"y": (2,)}, params={"k": [1.5, 0.5]}))
    d.add("g", sb.Gain(2.0, shape=2))
    d.add("split", sb.Demux([1, 1]))
    d.add("lp", sb.TransferFunction(control.tf([1.0], [0.05, 1.0])))
    d.export_input("u", "sat.u")
    d.connect("sat", "g")
    d.connect("g", "split")
    d.connect("split.y1", "lp")
    d.export_output("y", "sat")
    d.export_output("z", "lp")
    return d


def forget_module(module: object) -> None:
    """Make ``module`` unimportable here, as at an importer that never had it: the FMU's copy must serve."""
    name = module.__name__  # type: ignore[attr-defined]
    sys.modules.pop(name, None)
    folder = str(Path(module.__file__).parent)  # type: ignore[attr-defined]
    if folder in sys.path:
        sys.path.remove(folder)
    Path(module.__file__).unlink()  # type: ignore[attr-defined]
    importlib.invalidate_caches()


def test_user_function_diagram(tmp_path: Path, user_module: object) -> None:
    d = user_diagram(user_module.soft_saturation)  # type: ignore[attr-defined]
    params = {"g.k": 3.0}
    path = shad_fmi.export_fmu(d, tmp_path / "user.fmu", 2, params=params, route="python")
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.fmiVersion == "2.0" and "NEEDS PYTHON" in md.description and "shad-blocks==" in md.description
    names = [v.name for v in md.modelVariables]
    # the native route's naming: time, inputs and outputs element by element, then the parameters
    assert names[:6] == ["time", "u[0]", "u[1]", "y[0]", "y[1]", "z"]
    assert {"sat.k[0]", "sat.k[1]", "g.k", "lp.x0[0]"} <= set(names)
    starts = {v.name: v.start for v in md.modelVariables}
    assert float(starts["g.k"]) == 3.0 and float(starts["sat.k[1]"]) == 0.5
    # ModelStructure: y feeds through from u, z does not (the transfer function is strictly proper)
    deps = {md.modelVariables[u.variable.valueReference].name: [d.name for d in u.dependencies] for u in md.outputs}
    assert deps == {"y[0]": ["u[0]", "u[1]"], "y[1]": ["u[0]", "u[1]"], "z": []}
    with zipfile.ZipFile(path) as zf:
        listing = zf.namelist()
        readme = zf.read("documentation/README.md").decode()
    module_file = f"resources/modules/{user_module.__name__}.py"  # type: ignore[attr-defined]
    assert module_file in listing and "binaries/linux64/user_function.so" in listing
    assert "NEEDS PYTHON AND THE shad-blocks PROJECT" in readme and user_module.__name__ in readme  # type: ignore

    n = 400
    u = np.random.default_rng(1).normal(size=(n + 1, 2))
    ref = d.simulate(n * d.dt, inputs={"u": u}, params=params)
    forget_module(user_module)
    fmu = Fmu(path, tmp_path / "unzipped")
    fmu.init()
    got = run_fmu(fmu, {"u": u}, {"y": (2,), "z": ()}, n, d.dt)
    fmu.close()
    assert sys.modules[user_module.__name__].__file__.startswith(str(tmp_path / "unzipped"))  # type: ignore
    for key in ("y", "z"):
        assert np.max(np.abs(got[key] - ref[key])) <= TOL
    assert np.max(np.abs(ref["z"])) > 0.1  # the comparison is not between zeros


def test_parameter_start_values_steps_and_state(tmp_path: Path, user_module: object) -> None:
    d = user_diagram(user_module.soft_saturation)  # type: ignore[attr-defined]
    path = shad_fmi.export_fmu(d, tmp_path / "user.fmu", 2, route="python")
    n = 200
    u = np.random.default_rng(2).normal(size=(n + 1, 2))
    override = {"sat.k": [0.25, 4.0], "g.k": -1.5, "lp.x0": [0.3]}
    ref = d.simulate(n * d.dt, inputs={"u": u}, params=override)
    messages: list[tuple[int, str]] = []
    fmu = Fmu(path, tmp_path / "unzipped", logger=lambda status, msg: messages.append((status, msg)))
    fmu.slave.setDebugLogging(True, [])  # pythonfmu passes messages on only with debug logging on
    fmu.init(params=override)  # start values set in initialisation mode, as a master does
    got = run_fmu(fmu, {"u": u}, {"y": (2,), "z": ()}, n, d.dt)
    for key in ("y", "z"):
        assert np.max(np.abs(got[key] - ref[key])) <= TOL
    default = d.simulate(n * d.dt, inputs={"u": u})
    assert np.max(np.abs(ref["z"] - default["z"])) > 0.1  # the override made a difference

    # a step that is not a multiple of dt: an error status, a message naming dt, the state unchanged
    t = n * d.dt
    z_before = fmu.get("z")
    with pytest.raises(FMICallException, match="discard"):
        fmu.step(t, 1.5e-3)
    assert "not a non-negative integer multiple of the diagram step dt = 0.001" in messages[-1][1]
    assert fmu.get("z") == z_before

    # several ticks in one doStep equal the ticks one by one; FMU state get/set and serialisation replay them
    state = fmu.slave.getFMUstate()
    fmu.step(t, 25 * d.dt)
    z_25 = fmu.get("z")
    fmu.slave.setFMUstate(state)
    assert fmu.get("z") == z_before
    for k in range(25):
        fmu.step(t + k * d.dt, d.dt)
    assert fmu.get("z") == z_25
    blob = fmu.slave.serializeFMUstate(state)
    fmu.slave.setFMUstate(fmu.slave.deSerializeFMUstate(blob))
    fmu.step(t, 25 * d.dt)
    assert fmu.get("z") == z_25
    fmu.close()


def test_admittance_example(tmp_path: Path) -> None:
    d = admittance()
    params = {"adm.M": 200.0, "adm.B": 150.0}
    path = shad_fmi.export_fmu(d, tmp_path / "adm.fmu", 2, params=params, route="python")
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert {"f_human[2]", "x_handle[0]", "w_cmd[3]", "adm.M", "vc.Kp[1]", "pcomp.Kq[3]"} <= {
        v.name for v in md.modelVariables
    }
    n = 300
    tt = np.arange(n + 1) * d.dt
    f = np.stack([20.0 * np.sin(4.0 * tt), 10.0 * np.cos(3.0 * tt), 5.0 * tt], axis=1)
    ref = d.simulate(n * d.dt, inputs={"f_human": f}, params=params)
    fmu = Fmu(path, tmp_path / "unzipped")
    fmu.init()
    read = {"x_handle": (3,), "v_d": (3,), "q": (4,), "D": (3,), "w_cmd": (4,)}
    got = run_fmu(fmu, {"f_human": f}, read, n, d.dt)
    fmu.close()
    for key in read:
        assert np.max(np.abs(got[key] - ref[key])) <= TOL, key
    assert np.max(np.abs(ref["v_d"])) > 1e-3


def test_cli_python_route(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "adm.fmu"
    assert main_export(["admittance", "--fmi", "2", "--route", "python", "-o", str(out), "--param", "adm.M=150"]) == 0
    assert "the importer needs Python and shad-blocks" in capsys.readouterr().out
    assert validate_fmu(str(out)) == []
    md = read_model_description(str(out))
    assert float(next(v.start for v in md.modelVariables if v.name == "adm.M")) == 150.0

    refused = tmp_path / "adm3.fmu"
    assert main_export(["admittance", "--fmi", "3", "--route", "python", "-o", str(refused)]) == 2
    err = capsys.readouterr().err
    assert "--route python makes FMI 2.0 FMUs only (pythonfmu supports FMI 2.0" in err and err.count("\n") == 1
    assert not refused.exists()
    with pytest.raises(shad_fmi.ExportError, match="pythonfmu supports FMI 2.0 co-simulation, not FMI 3.0"):
        shad_fmi.export_fmu(admittance(), refused, 3, route="python")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adm.fmu"]


def test_unpicklable_callables_are_refused(tmp_path: Path) -> None:
    def nested(t: float, u: np.ndarray) -> np.ndarray:
        return 2.0 * u

    for fn, what in ((lambda t, u: u * u, "cannot be pickled"), (nested, "cannot be pickled")):
        inner = sb.Diagram("inner")  # a subsystem: the error names the flattened path
        inner.add("fn", sb.Function(fn, inputs={"u": ()}, outputs={"y": ()}))
        inner.export_input("u", "fn.u")
        inner.export_output("y", "fn")
        d = sb.Diagram("bad", dt=1e-3)
        d.add("src", sb.Sine())
        d.add("inner", inner)
        d.connect("src", "inner.u")
        d.export_output("y", "inner.y")
        with pytest.raises(shad_fmi.ExportError) as info:
            shad_fmi.export_fmu(d, tmp_path / "bad.fmu", 2, route="python")
        msg = str(info.value)
        assert f"block 'inner/fn' (Function) {what}" in msg and "module-level function" in msg, msg
    assert list(tmp_path.iterdir()) == []


def test_main_module_function_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def square(t: float, u: np.ndarray) -> np.ndarray:
        return u * u

    # as if defined at the top level of a notebook or script: picklable here, not importable elsewhere
    square.__module__ = "__main__"
    square.__qualname__ = "square"
    monkeypatch.setattr(sys.modules["__main__"], "square", square, raising=False)
    d = sb.Diagram("main_fn", dt=1e-3)
    d.add("src", sb.Sine())
    d.add("sq", sb.Function(square, inputs={"u": ()}, outputs={"y": ()}))
    d.connect("src", "sq")
    d.export_output("y", "sq")
    with pytest.raises(
        shad_fmi.ExportError,
        match=r"block 'sq' \(Function\) refers to a function or class "
        r"defined in __main__",
    ):
        shad_fmi.export_fmu(d, tmp_path / "m.fmu", 2, route="python")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", ["admittance", "tracking", "controller_admittance", "plant"])
def test_both_routes_give_every_parameter_the_same_causality_and_variability(name: str, tmp_path: Path) -> None:
    # initial states (robot/plant.q0, pcomp.th_i, adm.x_d0) and seeds are fixed on both routes
    from shad_diagrams import examples

    kinds = {}
    for route in ("native", "python"):
        path = shad_fmi.export_fmu(getattr(examples, name)(), tmp_path / f"{route}.fmu", 2, route=route)
        md = read_model_description(str(path))
        kinds[route] = {v.name: (v.causality, v.variability) for v in md.modelVariables if v.causality == "parameter"}
    assert kinds["python"] == kinds["native"]
    fixed = {n for n, (_, var) in kinds["native"].items() if var == "fixed"}
    assert fixed and all(var == "tunable" for n, (_, var) in kinds["native"].items() if n not in fixed)
    if name == "admittance":
        assert {"adm.x_d0[0]", "pcomp.th_i[0]"} <= fixed and "adm.M" not in fixed
