"""The shad-blocks command line: the demo study and its error path."""

from __future__ import annotations

import json

import pytest
from shad_diagrams.cli import main


def test_reproduce_demo_writes_checked_results(tmp_path, capsys) -> None:
    assert main(["reproduce", "demo", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "demo.json").read_text())
    assert summary["relative_position_error"] < 1e-3  # against the closed form
    assert (tmp_path / "demo.png").stat().st_size > 10_000
    assert (tmp_path / "demo.csv").read_text().startswith("t,force.y,adm.y,pos.y")
    assert "[demo] done" in capsys.readouterr().out


def test_output_folder_that_is_a_file_is_a_clean_error(tmp_path, capsys) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main(["reproduce", "demo", "--out", str(blocker)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("shad-blocks: error:") and "file" in err
    assert blocker.read_text() == "not a folder"  # nothing lost


def test_unknown_study_is_refused_by_the_parser(capsys) -> None:
    assert main(["reproduce", "obstacel"]) == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'obstacel'" in err
    assert err.count("\n") == 1 and err.startswith("shad-blocks: error: argument study:")  # one line, no usage


def test_help_still_exits_through_argparse(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "--help"])
    assert exc.value.code == 0 and "--param" in capsys.readouterr().out
