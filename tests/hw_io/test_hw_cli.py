"""``shad-blocks live`` as a function: normal end, safety stop, errors; and the package layering."""

from __future__ import annotations

from pathlib import Path

import pytest
from hw_rig import CAL, HAVE_QUANSER
from shad_diagrams.commands.live import main_live

FAKE = ["--backend", "fake", "--fake-clock", "virtual", "--duration", "0.2", "--force", "10", "0", "0"]


def test_normal_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main_live(["live", "admittance-noavoid", *FAKE, "--out", str(tmp_path), "--ramp", "0.02"]) == 0
    out = capsys.readouterr().out
    assert "stopped: normal end after 200 ticks" in out and "outputs in the safe state" in out
    assert (tmp_path / "telemetry.shlog").exists()


def test_safety_stop_exit_status(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main_live(
        [
            "shad_diagrams.controllers:admittance_controller",
            *FAKE,
            "--out",
            str(tmp_path),
            "--ee-speed-max",
            "0.001",
            "--ramp",
            "0.02",
        ]
    )
    assert code == 3
    assert "safety trigger EE_SPEED" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["nosuch", *FAKE], "unknown diagram 'nosuch'"),
        (["no.such.module:f", *FAKE], "cannot load 'f' from module 'no.such.module'"),
        (["admittance", "--backend", "quanser", "--duration", "1"], "needs --cal FILE"),
        (["admittance", *FAKE, "--disable", "SIGINT"], "cannot be disabled"),
    ],
)
def test_errors_are_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], match: str
) -> None:
    assert main_live([*args, "--out", str(tmp_path)]) == 2
    assert match in capsys.readouterr().err


@pytest.mark.skipif(HAVE_QUANSER, reason="the Quanser SDK is installed here")
def test_quanser_without_the_sdk(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["admittance", "--backend", "quanser", "--cal", str(CAL), "--duration", "1", "--out", str(tmp_path)]
    assert main_live(args) == 2
    assert "quanser.hardware" in capsys.readouterr().err


def test_core_never_imports_the_hardware_package() -> None:
    # the only way the core can import shad_hw is by naming it
    root = Path(__import__("shad_blocks").__file__).parent
    offenders = [p for p in root.rglob("*.py") if "shad_hw" in p.read_text(encoding="utf-8")]
    assert not offenders, offenders


def test_tare_before_the_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # the fake sensor reads a constant 10 N: after the tare the run sees about zero force
    assert main_live(["admittance-noavoid", *FAKE, "--out", str(tmp_path), "--tare", "--ramp", "0.02"]) == 0
    assert "F/T tare: bias" in capsys.readouterr().out
    from shad_hw.telemetry import read_log

    assert abs(read_log(tmp_path)["f_meas"][:, 0]).max() < 0.5
