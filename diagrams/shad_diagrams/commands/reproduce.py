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

from .. import progress, registry
from .._io import cannot_create, is_about
from .params import add_config_option, add_param_option, merge_params
from .study_params import check_studies, study_config

__all__ = ["add_reproduce_parser", "reproduce", "shorten"]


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
    about = "run a study of the paper with embedded defaults"
    r = sub.add_parser("reproduce", help=about, description=about[0].upper() + about[1:] + ".")
    r.add_argument("study", choices=["all", *studies], help="which study")
    r.add_argument("--out", default="out", help="output folder (default: out)")
    add_param_option(
        r, "set a field of the study's configuration, e.g. obstacle.kg=2 or demo.M=200 (repeatable; see the docs)"
    )
    add_config_option(r)
    r.add_argument("--quiet", action="store_true", help="no progress bars (they are drawn only on a terminal anyway)")
    r.set_defaults(func=reproduce)
    return r


def reproduce(args: argparse.Namespace) -> int:
    """Run the studies ``args.study`` names into ``args.out``; print each one's summary.

    Parameters
    ----------
    args : argparse.Namespace
        ``study`` (a name or ``all``), ``out``, ``param`` (the ``--param``
        items), ``quiet`` (no progress bars) and ``config_params`` (the
        ``[params]`` of ``--config``).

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
    before = progress.snapshot(out)
    with progress.quiet(getattr(args, "quiet", False)):
        for name in names:
            run = registry.lookup(name, "reproduce")
            t0 = time.perf_counter()
            try:
                summary = run(out) if configs[name] is None else run(out, configs[name])
            except OSError as exc:  # name the user's --out, not a temporary file inside it
                raise (cannot_create(out, exc) if is_about(exc, out) else exc) from exc
            took = time.perf_counter() - t0
            print(f"[{name}] done in {took:.1f} s -> {out}")
            short, cut = shorten(summary)
            print(json.dumps(short, indent=2, default=float))
            if cut:
                print(f"[{name}] (long lists shortened to their first {MAX_ITEMS} items: the files hold all of them)")
    print(progress.describe_written(out, progress.written_since(out, before)))
    return 0


#: items of a list printed in the console summary (the JSON files hold all of them)
MAX_ITEMS = 4


def shorten(obj: Any, max_items: int = MAX_ITEMS) -> tuple[Any, bool]:
    """``obj`` with every list longer than ``max_items`` cut to its first items and a note of how many are left.

    Records are never cut in the middle: a list keeps whole items and ends with
    ``"... N more"``.

    Parameters
    ----------
    obj : object
        A JSON-like summary (dicts, lists, numbers, strings).
    max_items : int
        The longest list kept whole.

    Returns
    -------
    (object, bool)
        The shortened copy and whether anything was left out.
    """
    if isinstance(obj, dict):
        items = {k: shorten(v, max_items) for k, v in obj.items()}
        return {k: v for k, (v, _) in items.items()}, any(c for _, c in items.values())
    if isinstance(obj, (list, tuple)):
        kept = [shorten(v, max_items) for v in obj[:max_items]]
        out = [v for v, _ in kept]
        if len(obj) > max_items:
            out.append(f"... {len(obj) - max_items} more")
        return out, len(obj) > max_items or any(c for _, c in kept)
    return obj, False
