"""``shad-blocks reproduce STUDY|all --out DIR [--param STUDY.FIELD=VALUE ...] [--config FILE.toml]``.

Runs the paper's studies of :mod:`shad_diagrams.registry` (their embedded
defaults, changed by ``--param``: see :mod:`shad_diagrams.commands.study_params`)
and writes JSON, CSV and PNG files into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from .. import registry
from .params import add_config_option, add_param_option, merge_params
from .study_params import check_studies, study_config

__all__ = ["add_reproduce_parser", "reproduce"]


def add_reproduce_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``reproduce`` to the sub-commands ``sub`` of the ``shad-blocks`` parser.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers`` returned.

    Returns
    -------
    argparse.ArgumentParser
        The parser of ``reproduce``.
    """
    studies = registry.names("reproduce")
    r = sub.add_parser("reproduce", help="run a study of the paper with embedded defaults")
    r.add_argument("study", choices=["all", *studies], help="which study")
    r.add_argument("--out", default="out", help="output folder (default: out)")
    add_param_option(
        r, "set a field of the study's configuration, e.g. obstacle.kg=2 or demo.M=200 (repeatable; see the docs)"
    )
    add_config_option(r)
    r.set_defaults(func=reproduce)
    return r


def reproduce(args: argparse.Namespace) -> int:
    """Run the studies ``args.study`` names into ``args.out``; print each one's summary.

    Parameters
    ----------
    args : argparse.Namespace
        ``study`` (a name or ``all``), ``out``, ``param`` (the ``--param``
        items) and ``config_params`` (the ``[params]`` of ``--config``).

    Returns
    -------
    int
        0 (errors raise).
    """
    known = registry.names("reproduce")
    names = known if args.study == "all" else [args.study]
    params = merge_params(getattr(args, "config_params", {}), args.param)
    check_studies(names, known, params)
    configs = {name: study_config(name, registry.REGISTRY[name].config, params) for name in names}
    out = Path(args.out)
    for name in names:
        run = registry.lookup(name, "reproduce")
        t0 = time.perf_counter()
        summary = run(out) if configs[name] is None else run(out, configs[name])
        took = time.perf_counter() - t0
        print(f"[{name}] done in {took:.1f} s -> {out}")
        print(json.dumps(summary, indent=2)[:2000])
    return 0
