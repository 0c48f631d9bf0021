"""Every bad value on every ``shad-blocks`` command: one line on stderr, exit 2; Ctrl-C: ``interrupted``, exit 130."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from shad_diagrams.cli import main

ROOT = Path(__file__).resolve().parents[2]

# (arguments, the text the error line must hold): each was a traceback or a silent acceptance before
BAD = [
    (["reproduce"], "the following arguments are required: study"),
    (["reproduce", "demo", "--param", "demo.M"], "expected NAME=VALUE"),
    (
        ["live", "admittance", "--backend", "fake", "--out", "{out}", "--duration", "inf"],
        "argument --duration: must be a finite number > 0 and <= 3600, got 'inf'",
    ),
    (
        ["live", "admittance", "--backend", "fake", "--out", "{out}", "--duration", "nan"],
        "argument --duration: must be a finite number > 0",
    ),
    (
        ["live", "admittance", "--backend", "fake", "--out", "{out}", "--duration", "1e12"],
        "argument --duration: must be a finite number > 0 and <= 3600, got '1e12'",
    ),
    (["live", "admittance", "--backend", "fake", "--out", "{out}", "--duration", "-1"], "argument --duration: must be"),
    (
        ["live", "admittance", "--backend", "fake", "--out", "{out}", "--duration", "1", "--ramp", "inf"],
        "argument --ramp: must be a finite number > 0 and <= 10, got 'inf'",
    ),
    (
        ["live", "admittance", "--backend", "fake", "--out", "{out}", "--duration", "1", "--ramp", "0"],
        "argument --ramp: must be",
    ),
    (
        ["live", "admittance", "--backend", "fake", "--out", "{out}", "--duration", "1", "--ee-speed-max", "nan"],
        "argument --ee-speed-max: must be a finite number > 0, got 'nan'",
    ),
    (
        ["live", "admittance", "--backend", "fake", "--out", "{out}", "--duration", "1", "--ee-speed-max", "-0.1"],
        "argument --ee-speed-max: must be a finite number > 0, got '-0.1'",
    ),
    (
        ["live", "admittance", "--backend", "fake", "--out", "{out}", "--duration", "1", "--max-overruns", "-1"],
        "argument --max-overruns: must be an integer >= 0",
    ),
    (
        ["live", "admittance", "--backend", "fake", "--out", "{out}", "--duration", "1", "--watchdog", "0"],
        "argument --watchdog: must be a finite number > 0",
    ),
    (
        ["live", "admittance", "--backend", "fake", "--out", "{out}", "--duration", "1", "--samples-in-buffer", "0"],
        "argument --samples-in-buffer: must be an integer >= 1, got '0'",
    ),
    (
        ["live", "admittance", "--backend", "fake", "--out", "{out}", "--duration", "1", "--force", "nan", "0", "0"],
        "argument --force: must be a finite number, got 'nan'",
    ),
    (
        ["live", "admittance", "--backend", "fake", "--out", "{out}", "--duration", "1", "--priority", "0"],
        "argument --priority: must be an integer >= 1 and <= 99",
    ),
    (
        ["live", "admittance", "--backend", "fake", "--out", "{out}", "--duration", "1", "--cpu", "-1"],
        "argument --cpu: must be an integer >= 0",
    ),
    (
        [
            "live",
            "admittance",
            "--backend",
            "canopen",
            "--out",
            "{out}",
            "--duration",
            "1",
            "--node-ids",
            "1",
            "2",
            "3",
            "200",
        ],
        "argument --node-ids: must be an integer >= 1 and <= 127",
    ),
    (
        ["live", "admittance", "--backend", "canopen", "--out", "{out}", "--duration", "1", "--drive-watchdog", "inf"],
        "argument --drive-watchdog: must be",
    ),
    (
        ["live", "admittance", "--backend", "fake", "--out", "{out}", "--duration", "x"],
        "argument --duration: not a number: 'x'",
    ),
    (
        ["live", "os:getcwd", "--backend", "fake", "--out", "{out}", "--duration", "1"],
        "diagram 'os:getcwd': the factory returned a str, not a shad_blocks Diagram",
    ),
    (
        ["live", "os:mkdir", "--backend", "fake", "--out", "{out}", "--duration", "1"],
        "diagram 'os:mkdir': the factory failed: TypeError",
    ),
    (["live", "admittance", "--backend", "fake", "--out", "{out}"], "the following arguments are required: --duration"),
    (
        ["live", "admittance", "--backend", "emulator", "--out", "{out}", "--duration", "1", "--tare"],
        "--tare applies to the quanser and fake backends",
    ),
    (["display", "--simulated", "--port", "70000"], "argument --port: must be an integer >= 0 and <= 65535"),
    (["display", "--simulated", "--speed", "0"], "argument --speed: must be a finite number > 0"),
    (["display", "--simulated", "--M", "nan"], "argument --M: must be a finite number > 0"),
    (["display", "--simulated", "--trials", "0"], "argument --trials: must be an integer >= 1"),
    (["display", "--simulated", "--rest", "inf"], "argument --rest: must be a finite number >= 0"),
    (["display", "--simulated", "--target-diameter", "-60"], "argument --target-diameter: must be a finite number > 0"),
    (["display", "--simulated", "--linger", "nan"], "argument --linger: must be"),
    (["display"], "one of the arguments --simulated --replay is required"),
    (
        ["study", "run", "--subject", "S1", "--backend", "fake", "--out", "{out}", "--rest", "inf"],
        "argument --rest: must be a finite number > 0, got 'inf'",
    ),
    (
        ["study", "run", "--subject", "S1", "--backend", "fake", "--out", "{out}", "--trial-scale", "nan"],
        "argument --trial-scale: must be",
    ),
    (
        ["study", "run", "--subject", "S1", "--backend", "fake", "--out", "{out}", "--port", "-5"],
        "argument --port: must be an integer >= 0",
    ),
    (["study", "simulate", "--subject", "S1", "--out", "{out}", "--seed", "x"], "argument --seed: not an integer: 'x'"),
    (["study"], "the following arguments are required: action"),
    (
        ["export", "admittance", "--fmi", "2", "-o", "{out}/x.fmu", "--dt", "inf"],
        "--dt inf: the base step must be > 0 and finite",
    ),
]


@pytest.mark.parametrize(("argv", "match"), BAD, ids=[" ".join(a[:1] + a[-2:]) for a, _ in BAD])
def test_bad_values_give_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], match: str
) -> None:
    out = tmp_path / "run"
    code = main([a.replace("{out}", str(out)) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert match in err, err
    assert err.count("\n") == 1 and "Traceback" not in err, err  # one line: no usage, no traceback
    assert err.startswith("shad-blocks"), err
    assert not out.exists() or not any(out.iterdir()), "an error before the first tick left files"


def test_ctrl_c_during_reproduce_is_one_line_and_exit_130(tmp_path: Path) -> None:
    # reproduce all: once the first study has printed "[demo] done", the obstacle study is under way
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(str(ROOT / p) for p in ("", "diagrams", "fmus", "hw_io", "station")),
    }
    proc = subprocess.Popen(
        [sys.executable, "-u", "-m", "shad_diagrams", "reproduce", "all", "--out", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )
    try:
        assert proc.stdout is not None
        lines = []
        for line in proc.stdout:  # ends if the process dies first
            lines.append(line)
            if line.startswith("[demo] done"):
                break
        assert proc.poll() is None, f"the command ended before it could be interrupted: {lines}"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, (out, err)
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert err.strip().splitlines() == ["shad-blocks: interrupted"], err
    assert (tmp_path / "demo.json").exists()  # what was finished stays
    assert not list(tmp_path.glob(".*.tmp")), "a half-written file was left"
    assert "[frequency] done" not in out  # it stopped where it was interrupted
