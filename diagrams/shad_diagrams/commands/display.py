"""``shad-blocks display --simulated | --replay RUN_DIR``: the station's operator display.

Serves the operator display (Fig. 9a, :class:`shad_station.display.DisplayServer`)
of a simulated operator's trials (the registry's closed ``admittance`` loop
for the station) or of a recorded run, on 127.0.0.1, until Ctrl-C
(:func:`main_display`).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from shad_station.display import DisplayServer
from shad_station.feed import FrameHub, ReplayFeed, SimulatedTrialFeed

from shad_blocks.shad.human import TrialProcedure

from .. import registry
from .params import OneLineParser, UsageError, integer, number

__all__ = ["build_display_parser", "main_display"]


def build_display_parser() -> argparse.ArgumentParser:
    """The parser of ``shad-blocks display``.

    Returns
    -------
    argparse.ArgumentParser
        The parser (the source, the server's address and the simulated trials' options).
    """
    p = OneLineParser(
        prog="shad-blocks display", description="Serve the operator display of a simulated trial or a recorded run."
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--simulated", action="store_true", help="a simulated operator's trials, at real time")
    src.add_argument("--replay", metavar="RUN_DIR", help="a recorded run folder (telemetry.shlog)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1; others warn)")
    p.add_argument(
        "--port",
        type=integer(at_least=0, at_most=65535),
        default=8765,
        help="TCP port (default 8765; 0 picks a free one)",
    )
    p.add_argument(
        "--speed", type=number(above=0, at_most=1000), default=1.0, help="replay speed factor (default 1 = real time)"
    )
    g = p.add_argument_group("--simulated")
    g.add_argument("--trials", type=integer(at_least=1, at_most=100), default=2, help="trials in a row (default 2)")
    g.add_argument("--M", type=number(above=0), default=100.0, help="admittance mass, kg (default 100)")
    g.add_argument("--B", type=number(above=0), default=100.0, help="admittance damping, N s/m (default 100)")
    g.add_argument("--subject", type=integer(at_least=1), default=1, help="first simulated subject (default 1)")
    g.add_argument(
        "--rest", type=number(at_least=0, at_most=3600), default=3.0, help="rest between trials, s (default 3)"
    )
    g.add_argument(
        "--target-diameter",
        type=number(above=0),
        default=60.0,
        help="target diameter in mm (default 60: the paper's '6 mm' read as 60 mm)",
    )
    p.add_argument(
        "--duration",
        type=number(above=0),
        default=None,
        help="stop serving after this many seconds (default: when the replay ends, after --linger)",
    )
    p.add_argument(
        "--linger",
        type=number(at_least=0, at_most=3600),
        default=5.0,
        help="seconds to keep serving after the replay ends",
    )
    return p


def _replay_source(arg: str) -> str:
    """``--replay``'s folder, refused in one line when it holds no run log (not an errno traceback)."""
    path = Path(arg)
    if not path.is_dir() or (path / "telemetry.shlog").is_file():
        return arg  # a file, a run folder, or nothing there (ReplayFeed names a missing source)
    if (path / "session.json").is_file():
        segments = sorted(p.name for p in path.glob("segment_*") if p.is_dir())
        example = f"--replay {path / segments[0]}" if segments else "--replay SESSION/segment_NN"
        raise UsageError(
            f"--replay {arg}: a study session folder (session.json), not a run folder; replay one of its "
            f"segments ({', '.join(segments) or 'none yet'}), e.g. {example}, or summarise the session "
            f"with `shad-blocks study report {arg} --out DIR`"
        )
    raise UsageError(f"--replay {arg}: no telemetry.shlog in this folder; give a live run folder or a .shlog file")


def main_display(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``shad-blocks display`` (``argv``: the arguments after ``display``).

    Serves the display until the replay (or the simulated trials) ends and
    ``--linger`` s have passed, until ``--duration`` s, or until Ctrl-C.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments after ``display`` (default: ``sys.argv[1:]``); a
        leading ``display`` is dropped.

    Returns
    -------
    int
        The exit status: 0 when the display was served, 2 on an error
        (one line on stderr, invalid arguments included), 130 when Ctrl-C
        came before the display was served (afterwards Ctrl-C is how it
        stops: 0). ``--help`` exits through argparse (``SystemExit`` with status 0).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["display"]:
        argv = argv[1:]
    try:
        args = build_display_parser().parse_args(argv)
        hub = FrameHub()
        if args.simulated:
            if not args.target_diameter > 0:
                raise ValueError(f"--target-diameter must be positive, got {args.target_diameter!r}")
            print(f"simulating {args.trials} trial(s), M = {args.M:g} kg, B = {args.B:g} N s/m ...", flush=True)
            feed: ReplayFeed = SimulatedTrialFeed(
                hub,
                n_trials=args.trials,
                M=args.M,
                B=args.B,
                subject=args.subject,
                rest=args.rest,
                speed=args.speed,
                procedure=TrialProcedure(target_diameter=args.target_diameter / 1e3),
                loop=registry.lookup("admittance", "station"),
            )
        else:
            feed = ReplayFeed(hub, _replay_source(args.replay), speed=args.speed)
        server = DisplayServer(hub, host=args.host, port=args.port).start()
    except (UsageError, ValueError, OSError, RuntimeError) as exc:
        text = (str(exc).strip() or type(exc).__name__).splitlines()[0]
        print(f"shad-blocks display: error: {text}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("shad-blocks display: interrupted", file=sys.stderr)
        return 130
    print(f"operator display at {server.url} ({feed.duration:.1f} s of run time; Ctrl-C to stop)", flush=True)
    t0 = time.monotonic()
    try:
        feed.start()
        while True:
            time.sleep(0.1)
            if args.duration is not None and time.monotonic() - t0 >= args.duration:
                break
            if args.duration is None and feed.finished.is_set():
                time.sleep(args.linger)
                break
    except KeyboardInterrupt:
        pass
    finally:
        feed.stop()
        server.stop()
    return 0
