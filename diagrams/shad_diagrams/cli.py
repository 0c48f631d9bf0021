"""The ``shad-blocks`` command line.

``shad-blocks reproduce STUDY --out DIR`` runs one of the paper's studies
(or ``all``) with embedded defaults and writes JSON, CSV and PNG files.
``shad-blocks export DIAGRAM --fmi 2|3 -o X.fmu`` exports an example diagram
as an FMU (:mod:`shad_fmi.cli`); ``shad-blocks live DIAGRAM --backend ...``
runs one live at 1 kHz (:mod:`shad_hw.cli`).
Errors are reported as one line naming what is wrong, with exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

#: study name -> (module, function) running it into an output folder
STUDIES: dict[str, tuple[str, str]] = {
    "demo": ("shad_diagrams.demo", "run"),
    "obstacle": ("shad_diagrams.obstacle", "run"),
    "admittance": ("shad_diagrams.admittance", "run"),
    "frequency": ("shad_diagrams.frequency", "run"),
}


def _study(name: str) -> Callable[[Path], dict]:
    module, fn = STUDIES[name]
    return getattr(importlib.import_module(module), fn)  # type: ignore[no-any-return]


def _reproduce(args: argparse.Namespace) -> int:
    names = list(STUDIES) if args.study == "all" else [args.study]
    out = Path(args.out)
    for name in names:
        t0 = time.perf_counter()
        summary = _study(name)(out)
        took = time.perf_counter() - t0
        print(f"[{name}] done in {took:.1f} s -> {out}")
        print(json.dumps(summary, indent=2)[:2000])
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for tests and docs)."""
    p = argparse.ArgumentParser(prog="shad-blocks", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("reproduce", help="run a study of the paper with embedded defaults")
    r.add_argument("study", choices=["all", *STUDIES], help="which study")
    r.add_argument("--out", default="out", help="output folder (default: out)")
    r.set_defaults(func=_reproduce)
    # parsed by shad_fmi.cli.main_export (main() hands it the arguments); listed here for --help
    sub.add_parser("export", add_help=False, help="export an example diagram as an FMU (export -h for more)")
    # parsed by shad_hw.cli.main_live
    sub.add_parser("live", add_help=False, help="run a diagram live at 1 kHz on a backend (live -h for more)")
    # parsed by shad_station.cli.main_display
    sub.add_parser("display", add_help=False, help="serve the operator display of a simulated or replayed trial")
    # parsed by shad_station.cli.main_study
    sub.add_parser("study", add_help=False, help="the admittance study on the station: run, simulate, report")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments after the program name (default ``sys.argv[1:]``).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["export"]:
        from shad_fmi.cli import main_export

        return main_export(argv[1:])
    if argv[:1] == ["live"]:
        from shad_hw.cli import main_live

        return main_live(argv[1:])
    if argv[:1] == ["display"]:
        from shad_station.cli import main_display

        return main_display(argv[1:])
    if argv[:1] == ["study"]:
        from shad_station.cli import main_study

        return main_study(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, RuntimeError, OSError) as exc:
        print(f"shad-blocks: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
