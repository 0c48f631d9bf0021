"""Integer and Boolean parameters of exported FMUs: seeds are FMI 2 ``Integer`` / FMI 3 ``UInt64``,
on/off flags ``Boolean``, counts ``Integer`` / ``Int32``; no ``Real`` variables are left for them.

Their typed getters and setters, on both routes and both FMI versions, are tested in
``test_python_route_types.py`` (one test each, parametrised over the route and the version)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest
import shad_fmi
from shad_diagrams import examples


def _types(path: Path, version: int) -> dict[str, str]:
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    return {v.get("name"): (v[0].tag if version == 2 else v.tag) for v in root.find("ModelVariables")}


@pytest.fixture(scope="module")
def tracking_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    d = examples.tracking()
    out = {}
    for v in (2, 3):
        p = tmp_path_factory.mktemp(f"tracking{v}") / "tracking.fmu"
        shad_fmi.export_fmu(d, p, v)
        out[v] = p
    return out


@pytest.mark.parametrize("version", [2, 3])
def test_no_real_variables_left_for_integer_and_boolean_parameters(
    tracking_fmus: dict[int, Path], version: int
) -> None:
    """The old Float64 (FMI 2 Real) variables of seeds and flags are gone."""
    types = _types(tracking_fmus[version], version)
    real = "Real" if version == 2 else "Float64"
    typed = {k: t for k, t in types.items() if k.endswith((".seed", ".avoidance")) or ".seed[" in k}
    assert typed, "the tracking example has a seed or a flag"
    assert all(t != real for t in typed.values()), typed
