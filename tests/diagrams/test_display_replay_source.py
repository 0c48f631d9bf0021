"""``shad-blocks display --replay`` on a folder that holds no run log: one line naming the path and what to give."""

from __future__ import annotations

from pathlib import Path

import pytest
from shad_diagrams.cli import main
from shad_station.study import SESSION_FILE


def _one_error_line(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err and "Errno" not in err, err
    return err.strip()


def test_a_study_session_folder_names_its_segments(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    session = tmp_path / "sess"
    assert main(["study", "simulate", "--subject", "S1", "--out", str(session), "--trial-scale", "0.05"]) == 0
    capsys.readouterr()
    assert (session / SESSION_FILE).is_file() and (session / "segment_01" / "telemetry.shlog").is_file()
    err = _one_error_line(["display", "--replay", str(session), "--port", "0"], capsys)
    assert err.startswith(f"shad-blocks display: error: --replay {session}: a study session folder (session.json)")
    assert f"e.g. --replay {session / 'segment_01'}" in err
    assert f"shad-blocks study report {session} --out DIR" in err


def test_a_folder_without_a_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = _one_error_line(["display", "--replay", str(tmp_path), "--port", "0"], capsys)
    assert err == (
        f"shad-blocks display: error: --replay {tmp_path}: no telemetry.shlog in this folder; "
        "give a live run folder or a .shlog file"
    )
    missing = tmp_path / "nothing"
    err = _one_error_line(["display", "--replay", str(missing), "--port", "0"], capsys)
    assert f"replay source {str(missing)!r} does not exist" in err  # unchanged
