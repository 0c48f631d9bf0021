"""Typed variables on both routes: the python route declares what the native route declares, and both behave alike.

Seeds are FMI 2 ``Integer`` / FMI 3 ``UInt64``, on/off flags ``Boolean``,
counts ``Integer`` / ``Int32`` on both routes (``shad_fmi.python_slave_vars.interface``
takes each parameter's declared ``kind`` and ``unit``). The typed getters and
setters are tested once for both routes and both FMI versions (the
parametrisation): set through fmpy's typed setters a parameter changes the
outputs exactly as ``simulate()`` with it, the getters read it back, and the
setters of the other types refuse it, naming it (a python-route FMU's
messages start with its model identifier).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
import shad_fmi
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from fmu_harness import Fmu, run_fmu
from shad_diagrams import examples

import shad_blocks as sb

DT = 1e-3
EXAMPLES = ["admittance", "tracking", "controller_admittance", "plant"]
ROUTES = ["native", "python"]
#: how close each route comes to ``simulate()``: the python route runs the same numpy code, the native route C
ATOL = {"native": 1e-9, "python": 1e-12}


def declared(path: Path) -> tuple[dict[str, tuple[str | None, ...]], dict[str, dict[str, str]]]:
    """``{name: (type, causality, variability, initial, unit, dimensions, start)}`` and the unit definitions."""
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    fmi2 = root.get("fmiVersion") == "2.0"
    out = {}
    for v in root.find("ModelVariables") or []:
        typed = v[0] if fmi2 else v
        dims = " ".join(d.get("start", "") for d in typed.iter("Dimension"))
        out[v.get("name")] = (
            typed.tag,
            v.get("causality"),
            v.get("variability"),
            v.get("initial"),
            typed.get("unit"),
            dims,
            typed.get("start"),
        )
    units = {u.get("name"): dict(u[0].attrib) for u in root.iter("Unit")}
    return out, units


def fmi_type(path: Path, name: str) -> str:
    """The FMI type of variable ``name`` as the modelDescription declares it."""
    return declared(path)[0][name][0]  # type: ignore[return-value]


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, int, str], Path]:
    """Every example exported by both routes in FMI 2 and 3."""
    out = {}
    for name in EXAMPLES:
        for version in (2, 3):
            for route in ROUTES:
                folder = tmp_path_factory.mktemp(f"{name}{version}{route}")
                out[(name, version, route)] = shad_fmi.export_fmu(
                    getattr(examples, name)(), folder / f"{name}.fmu", version, route=route
                )
    return out


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("name", EXAMPLES)
def test_both_routes_declare_the_same_variables(
    exported: dict[tuple[str, int, str], Path], name: str, version: int
) -> None:
    native, native_units = declared(exported[(name, version, "native")])
    python, python_units = declared(exported[(name, version, "python")])
    assert validate_fmu(str(exported[(name, version, "python")])) == []
    assert python == native  # names, types, causality, variability, initial, units, dimensions, starts
    assert python_units == native_units and native_units  # the same <UnitDefinitions>, not empty
    kinds = {n: v[2] for n, v in native.items() if v[1] == "parameter"}
    fixed = {n for n, var in kinds.items() if var == "fixed"}
    assert fixed and all(var == "tunable" for n, var in kinds.items() if n not in fixed)
    types = {v[0] for v in native.values()}
    real = "Real" if version == 2 else "Float64"
    assert sum(v[4] is not None for v in native.values()) > 5  # units are there to compare
    if name == "admittance":  # initial states are fixed on both routes (issue 16, item 5)
        x_d0, th_i = ("adm.x_d0[0]", "pcomp.th_i[0]") if version == 2 else ("adm.x_d0", "pcomp.th_i")
        assert {x_d0, th_i} <= fixed and "adm.M" not in fixed
        assert native["adm.M"][4] == "kg"
    if name == "tracking":  # a seed and a flag: not Real on either route
        assert native["vc.avoidance"][0] == "Boolean"
        assert native["robot/ft.seed"][0] == ("Integer" if version == 2 else "UInt64")
    if name == "plant":
        assert native["robot/encoder.counts_per_rev"][0] == ("Integer" if version == 2 else "Int32")
    assert real in types


def noise_diagram() -> sb.Diagram:
    d = sb.Diagram("noise_seed", dt=DT)
    d.add("wn", sb.WhiteNoise(std=[0.5, 2.0], mean=[0.0, 1.0], seed=3, shape=2))
    d.add("g", sb.Gain(3.0, shape=2))
    d.connect("wn", "g")
    d.export_output("y", "g")
    return d


def logged_fmu(path: Path, unzip: Path, messages: list[str]) -> Fmu:
    fmu = Fmu(path, unzip, logger=lambda status, msg: messages.append(msg))
    if fmu.version == 2:
        fmu.slave.setDebugLogging(True, [])  # pythonfmu passes messages on only with debug logging on
    return fmu


def refusal(route: str, identifier: str, message: str) -> str:
    """``message`` as the route's FMU logs it (the python route's start with the model identifier)."""
    return f"{identifier}: {message}" if route == "python" else message


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("route", ROUTES)
def test_seed_set_through_its_integer_setter_equals_simulate(route: str, version: int, tmp_path: Path) -> None:
    d = noise_diagram()
    path = shad_fmi.export_fmu(d, tmp_path / "n.fmu", version, route=route)
    assert fmi_type(path, "wn.seed") == ("Integer" if version == 2 else "UInt64")
    assert fmi_type(path, "wn.std[0]" if version == 2 else "wn.std") == ("Real" if version == 2 else "Float64")
    n = 200
    messages: list[str] = []
    fmu = logged_fmu(path, tmp_path / "x", messages)
    seed = fmu.vars["wn.seed"].valueReference
    get_int = fmu.slave.getInteger if version == 2 else fmu.slave.getUInt64
    assert list(get_int([seed])) == [3]
    fmu.init({"wn.seed": 11})  # through setInteger / setUInt64 (the harness uses the variable's type)
    assert list(get_int([seed])) == [11]
    got = run_fmu(fmu, {}, {"y": (2,)}, n, DT)["y"]
    with pytest.raises(FMICallException):
        if version == 2:
            fmu.slave.setReal([seed], [5.0])
        else:
            fmu.slave.setFloat64([seed], [5.0])
    want_msg = (
        "fmi2SetReal: wn.seed is an Integer variable, not Real"
        if version == 2
        else "fmi3SetFloat64: wn.seed is a UInt64 variable, not Float64"
    )
    assert refusal(route, "noise_seed", want_msg) in messages, messages
    fmu.slave.freeInstance()
    want = d.simulate(t_end=n * DT, params={"wn.seed": 11})["y"]
    other = d.simulate(t_end=n * DT)["y"]  # seed 3: a different stream, so the test can fail
    np.testing.assert_array_equal(got, want)
    assert np.abs(got - other).max() > 0.1


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("route", ROUTES)
def test_avoidance_flag_through_set_boolean_equals_simulate(
    exported: dict[tuple[str, int, str], Path], route: str, version: int, tmp_path: Path
) -> None:
    d = examples.tracking()
    path = exported[("tracking", version, route)]
    assert fmi_type(path, "vc.avoidance") == "Boolean"
    n = 600
    fmu = Fmu(path, tmp_path / "x")
    flag = fmu.vars["vc.avoidance"].valueReference
    assert list(fmu.slave.getBoolean([flag])) == [True]
    fmu.init({"vc.avoidance": False})  # through setBoolean
    assert list(fmu.slave.getBoolean([flag])) == [False]
    got = run_fmu(fmu, {}, {"w_cmd": (4,)}, n, DT)["w_cmd"]
    fmu.close()
    want = d.simulate(t_end=n * DT, params={"vc.avoidance": False})["w_cmd"]
    with_avoidance = d.simulate(t_end=n * DT)["w_cmd"]
    np.testing.assert_allclose(got, want, rtol=0, atol=ATOL[route])
    assert np.abs(want - with_avoidance).max() > 1e-6  # the flag matters: the test can fail


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("route", ROUTES)
@pytest.mark.parametrize("setter", ["Boolean", "Integer"])
def test_typed_setters_refuse_another_type_naming_the_variable(
    exported: dict[tuple[str, int, str], Path], setter: str, route: str, version: int, tmp_path: Path
) -> None:
    # each on a fresh instance: a refused call is fatal to a python-route instance (pythonfmu raises)
    real, integer = ("Real", "Integer") if version == 2 else ("Float64", "Int32")
    messages: list[str] = []
    fmu = logged_fmu(exported[("tracking", version, route)], tmp_path / "x", messages)
    if setter == "Boolean":  # a flag's setter on a gain
        vr, call, want = fmu.vars["vc.Kp"].valueReference, "setBoolean", [True]
        message = f"fmi{version}SetBoolean: vc.Kp is a {real} variable, not Boolean"
    else:  # a count's setter on the flag
        vr, call, want = fmu.vars["vc.avoidance"].valueReference, f"set{integer}", [1]
        message = f"fmi{version}Set{integer}: vc.avoidance is a Boolean variable, not {integer}"
    with pytest.raises(FMICallException):
        getattr(fmu.slave, call)([vr], want)
    assert refusal(route, "tracking", message) in messages, messages
    fmu.slave.freeInstance()


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("route", ROUTES)
def test_encoder_counts_through_the_integer_setter_equal_simulate(
    exported: dict[tuple[str, int, str], Path], route: str, version: int, tmp_path: Path
) -> None:
    """``robot/encoder.counts_per_rev`` (a count) is FMI 2 Integer / FMI 3 Int32: a coarse encoder through fmpy."""
    d = examples.plant()
    path = exported[("plant", version, route)]
    name = "robot/encoder.counts_per_rev"
    assert fmi_type(path, name) == ("Integer" if version == 2 else "Int32")
    n = 400
    t = np.arange(n + 1) * DT
    inputs = {
        "w_cmd": np.stack([0.02 * np.sin(3 * t), 0.1 * np.sin(2 * t), -0.1 * np.sin(4 * t), 0.15 * np.cos(t)], 1),
        "f_human": np.zeros((n + 1, 3)),
    }
    fmu = Fmu(path, tmp_path / "x")
    fmu.init({name: 100})  # setInteger / setInt32
    got = run_fmu(fmu, inputs, {"q_enc": (4,)}, n, DT)["q_enc"]
    fmu.close()
    want = d.simulate(t_end=n * DT, inputs=inputs, params={name: 100})["q_enc"]
    fine = d.simulate(t_end=n * DT, inputs=inputs)["q_enc"]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert np.abs(want - fine).max() > 1e-4  # 100 counts per revolution quantise visibly
