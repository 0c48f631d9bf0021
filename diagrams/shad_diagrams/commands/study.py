"""``shad-blocks study``: run a subject's session, simulate a subject, report over sessions.

::

    shad-blocks study run --subject ID --backend fake|emulator|quanser|canopen --out DIR
                          [--simulated-operator] [--rest S] [--seed N] [--trial-scale F] [--yes]
    shad-blocks study simulate --subject ID --out DIR [--seed N] [--trial-scale F]
    shad-blocks study report DIR [DIR ...] --out OUT

During ``run``, type ``a`` + Enter to abort the trial in progress (it is
repeated after the reset) and ``q`` + Enter to stop the session. Exit status:
0 session completed / files written, 3 session not completed, 2 error.
:func:`main_study` takes the arguments after ``study``. The session runs
:class:`shad_station.study.Session` with the registry's ``station``
controller and backends from :func:`shad_hw.make_backend`; ``simulate`` runs
:func:`shad_station.study.simulate_subject` on the registry's closed
``admittance`` loop.
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from shad_hw import make_backend
from shad_hw.backends import safety_defaults
from shad_hw.safety import SafetyConfig
from shad_station.report import report
from shad_station.study import Session, StudyConfig, simulate_subject, simulated_operator_spec

from .. import progress, registry
from .params import OneLineParser, UsageError, integer, number

__all__ = ["build_study_parser", "main_study"]


#: a positive finite number of seconds or a scale factor
_positive = number(above=0)


def build_study_parser(prog: str = "shad-blocks study") -> argparse.ArgumentParser:
    """The argument parser of ``shad-blocks study`` (exposed for docs and tests).

    Parameters
    ----------
    prog : str
        Program name shown in the usage and error messages.

    Returns
    -------
    argparse.ArgumentParser
        The parser, with the sub-commands ``run`` (a live session),
        ``simulate`` (a simulated subject's session) and ``report``.
    """
    p = OneLineParser(prog=prog, description="The Sec. 4.2 admittance study on the station.")
    sub = p.add_subparsers(dest="action", required=True)
    r = sub.add_parser(
        "run",
        help="run one subject's session live (8 terms, counterbalanced)",
        description="run one subject's session live (8 terms, counterbalanced)",
    )
    r.add_argument("--subject", required=True, help="subject ID (the only thing stored about the person)")
    r.add_argument(
        "--backend", choices=["fake", "emulator", "quanser", "canopen"], required=True, help="where the loop's I/O goes"
    )
    r.add_argument("--out", required=True, help="session folder (must not hold a session)")
    r.add_argument(
        "--simulated-operator",
        action="store_true",
        help="emulator only: a simulated operator (population member --seed mod 10) pushes the handle",
    )
    r.add_argument("--rest", type=_positive, default=5.0, help="rest between trials, s (default 5)")
    r.add_argument("--ramp", type=_positive, default=1.0, help="M, B ramp duration at rest, s (default 1)")
    r.add_argument("--seed", type=integer(at_least=0), default=0, help="simulated operator: population member (mod 10)")
    r.add_argument(
        "--trial-scale",
        type=_positive,
        default=1.0,
        help="scale the procedure's times and distances (default 1: the paper's 24 s; tests only)",
    )
    r.add_argument("--yes", action="store_true", help="reset after an abort without asking")
    r.add_argument("--cal", help="quanser: the F/T sensor's ATI calibration file (.cal)")
    r.add_argument("--can-interface", default="socketcan", help="canopen: python-can interface")
    r.add_argument("--can-channel", default="can0", help="canopen: CAN channel")
    r.add_argument("--netft", metavar="HOST", help="canopen: ATI Net F/T address for f_meas")
    r.add_argument(
        "--disable",
        action="append",
        default=[],
        metavar="TRIGGER",
        help="ignore a safety trigger (e.g. OVERRUN on a VM), repeatable",
    )
    r.add_argument("--display", action="store_true", help="serve the operator display on 127.0.0.1")
    r.add_argument(
        "--port", type=integer(at_least=0, at_most=65535), default=8765, help="display port (with --display)"
    )
    s = sub.add_parser(
        "simulate",
        help="write a simulated subject's session (offline, no live loop)",
        description="write a simulated subject's session (offline, no live loop)",
    )
    s.add_argument("--subject", required=True, help="subject ID written into the session (nothing else about them)")
    s.add_argument("--out", required=True, help="session folder to write (must not hold a session)")
    s.add_argument("--seed", type=integer(at_least=0), default=0, help="population member (mod 10)")
    s.add_argument(
        "--trial-scale",
        type=_positive,
        default=1.0,
        help="scale the procedure's times and distances (default 1: the paper's 24 s; tests only)",
    )
    g = sub.add_parser(
        "report",
        help="Fig. 10-style figure and table over session folders",
        description="Fig. 10-style figure and table over session folders",
    )
    g.add_argument("sessions", nargs="+", help="session folders (live and/or simulated)")
    g.add_argument("--out", required=True, help="output folder")
    return p


def _robot(args: argparse.Namespace, spec: dict[str, Any] | None, helpers: list[Any]) -> Any:
    """A fresh robot connection per segment (the live command's backends, with its defaults)."""
    if args.backend == "emulator":
        backend, more = make_backend("emulator", operator=spec, max_runtime_s=3600.0)
    else:
        backend, more = make_backend(
            args.backend, cal=args.cal, can_interface=args.can_interface, can_channel=args.can_channel, netft=args.netft
        )
    helpers += more
    return backend


def _keys(session: Any) -> None:
    """Read the experimenter's keys from stdin (a daemon thread: never blocks the session)."""
    for line in sys.stdin:
        key = line.strip().lower()
        if key == "a":
            session.request_abort("aborted by the experimenter (key a)")
            print("abort requested", flush=True)
        elif key == "q":
            session.request_quit("session stopped by the experimenter (key q)")
            print("stop requested", flush=True)


def _run(args: argparse.Namespace) -> int:
    if args.simulated_operator and args.backend != "emulator":
        raise ValueError("--simulated-operator needs --backend emulator (the operator runs inside the emulator)")
    if args.backend == "quanser" and not args.cal:
        raise ValueError("--backend quanser needs --cal FILE (the F/T sensor's ATI calibration file)")
    cfg = StudyConfig(rest_s=args.rest, ramp_s=args.ramp, trial_scale=args.trial_scale)
    spec = simulated_operator_spec(cfg, args.seed) if args.simulated_operator else None
    # the backend's defaults: a relaxed overrun budget where no robot moves (fake, emulator), strict on real cards
    safety = SafetyConfig(**{**safety_defaults(args.backend), "disabled": {d.upper() for d in args.disable}})
    feed = server = None
    if args.display:
        from shad_station.feed import TelemetryFeed
        from shad_station.remote import DisplayProcess

        # the HTTP server runs in its own process: browsers' requests never share the loop's interpreter
        server = DisplayProcess(port=args.port).start()
        feed = TelemetryFeed(server.hub, th_i=cfg.th_i)
        print(f"operator display: {server.url}")

    def confirm(reason: str) -> bool:
        print(f"stopped: {reason}")
        if args.yes:
            return True
        try:
            answer = input("bring the handle to the start pose, then Enter to repeat the trial (q: stop): ")
        except EOFError:  # no one at the keyboard (stdin closed): never repeat a trial unattended
            print("no answer on standard input: the session stops here (use --yes to repeat unattended)")
            return False
        return answer.strip().lower() != "q"

    extras: list[Any] = []  # helpers of a backend (simulated drives, a fake Net F/T), closed at the end
    session = Session(
        args.subject,
        Path(args.out),
        lambda seg: _robot(args, spec, extras),
        registry.lookup("station", "station"),
        cfg,
        safety=safety,
        backend_name=args.backend,
        simulated_operator=spec,
        confirm_reset=confirm,
        feed=feed,
    )
    if sys.stdin is not None and sys.stdin.isatty() and not args.yes:
        threading.Thread(target=_keys, args=(session,), daemon=True).start()
    print(f"subject {args.subject}: Latin-square row {session.row}, order {session.order}")
    try:
        if feed is not None:
            feed.start()
        info = session.run()
    finally:
        if feed is not None:
            feed.stop()
        if server is not None:
            server.stop()
        for extra in extras:
            extra.close()
    done = sum(t["status"] == "completed" for t in info["trials"])
    aborted = sum(t["status"] == "aborted" for t in info["trials"])
    print(f"session {info['status']}: {done} trials completed, {aborted} aborted -> {args.out}")
    return 0 if info["status"] == "completed" else 3


def _simulate(args: argparse.Namespace) -> int:
    out = simulate_subject(
        args.subject,
        args.out,
        seed=args.seed,
        config=StudyConfig(trial_scale=args.trial_scale),
        loop=registry.lookup("admittance", "station"),
        progress=progress.simulation(),
    )
    print(f"simulated subject {args.subject} -> {out}")
    return 0


def _report(args: argparse.Namespace) -> int:
    summary = report(args.sessions, args.out)
    print(
        f"{len(summary['trials'])} trials of {len(args.sessions)} sessions -> "
        + ", ".join(str(Path(args.out) / f) for f in summary["files"])
    )
    return 0


def main_study(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``shad-blocks study`` (``argv``: the arguments after ``study``).

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments after ``study`` (default: ``sys.argv[1:]``), starting
        with the sub-command ``run``, ``simulate`` or ``report``.

    Returns
    -------
    int
        The exit status: 0 done (for ``run``: the session completed), 3 a
        ``run`` session that did not complete, 2 an error (message on
        stderr, invalid arguments included), 130 interrupted (Ctrl-C).
        ``--help`` exits through argparse (``SystemExit`` with status 0).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_study_parser().parse_args(argv)
        return {"run": _run, "simulate": _simulate, "report": _report}[args.action](args)
    except (UsageError, ValueError, RuntimeError, OSError, ImportError) as exc:
        text = (str(exc).strip() or type(exc).__name__).splitlines()[0]
        print(f"shad-blocks study: error: {text}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("shad-blocks study: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main_study())
