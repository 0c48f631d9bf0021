"""``shad-blocks live``: run a controller diagram live on a backend.

::

    shad-blocks live DIAGRAM --backend quanser|fake|emulator|canopen --duration S --out DIR [options]

DIAGRAM is a name of :mod:`shad_diagrams.registry` that ``live`` may use
(``admittance``, ``admittance-noavoid``) or ``module:function`` naming a
factory that returns the controller diagram (exported inputs ``q_enc``,
``f_meas``; output ``w_cmd``). The backend comes from
:func:`shad_hw.make_backend`, the run from :func:`shad_hw.runner.run_live`.
``--param`` is read as ``export`` reads it
(:func:`shad_diagrams.commands.params.parse_value`: ``vc.Kp=5,5,5``), and
``--config FILE.toml`` holds ``[params]`` and the options (``backend =
"fake"``, ``duration = 2``); the command line wins. The command prints
how the run stopped (a normal end, or which safety trigger) and whether the
outputs reached the safe state. Exit status: 0 normal end, 3 safety stop,
2 error (bad arguments, missing package, device not found).

:func:`main_live` takes the arguments after ``live``; the ``shad-blocks``
command forwards to it. ``python -m shad_diagrams live ...`` works too.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from shad_hw import BACKENDS, make_backend
from shad_hw.realtime import RealtimeOptions
from shad_hw.runner import run_live
from shad_hw.safety import SafetyConfig

from .. import registry
from .params import UsageError, add_config_option, add_param_option, check_names, config_argv, merge_params

__all__ = ["backend_options", "build_live_parser", "main_live", "resolve_diagram"]


def resolve_diagram(spec: str) -> Callable[..., Any]:
    """A diagram factory from a name of the registry (command ``live``) or ``module:function``.

    Parameters
    ----------
    spec : str
        A name :func:`shad_diagrams.registry.names` lists for ``live``
        (``admittance``, ``admittance-noavoid``), or ``module:function``
        naming an importable callable that returns the controller diagram.

    Returns
    -------
    callable
        The factory (not called).

    Raises
    ------
    ValueError
        An unknown name, a module or function that cannot be loaded, or a
        ``function`` that is not callable.
    """
    live = registry.names("live")
    if spec in live:
        return registry.lookup(spec, "live")
    if ":" in spec:
        mod, _, fn = spec.partition(":")
        try:
            factory = getattr(importlib.import_module(mod), fn)
        except (ImportError, AttributeError) as exc:
            raise ValueError(f"diagram {spec!r}: cannot load {fn!r} from module {mod!r} ({exc})") from None
        if not callable(factory):
            raise ValueError(f"diagram {spec!r}: {fn!r} is not callable")
        return factory  # type: ignore[no-any-return]
    raise ValueError(f"unknown diagram {spec!r}: use one of {sorted(live)} or module:function")


def build_live_parser(prog: str = "shad-blocks live") -> argparse.ArgumentParser:
    """The argument parser of ``shad-blocks live`` (exposed for the main CLI and docs).

    Parameters
    ----------
    prog : str
        Program name shown in the usage and error messages.

    Returns
    -------
    argparse.ArgumentParser
        The parser (diagram, backend, duration, output folder and the
        options of each backend, of real time and of safety).
    """
    p = argparse.ArgumentParser(prog=prog, description="Run a controller diagram live at 1 kHz on a backend.")
    p.add_argument("diagram", help="admittance, admittance-noavoid, or module:function returning a Diagram")
    p.add_argument("--backend", choices=list(BACKENDS), required=True)
    p.add_argument("--duration", type=float, required=True, help="seconds of operation before the normal stop")
    p.add_argument("--out", required=True, help="output folder (telemetry.shlog, events.jsonl, timing.json, run.json)")
    add_param_option(p, "set a block parameter, e.g. adm.M=200 or vc.Kp=5,5,5 (repeatable)")
    add_config_option(p)
    p.add_argument("--log", action="append", default=None, metavar="SIGNAL", help="diagram signal to log, repeatable")
    g = p.add_argument_group("quanser")
    g.add_argument("--card", default="q8_usb", help="card type (q8_usb, q8)")
    g.add_argument("--card-id", default="0")
    g.add_argument("--cal", help="ATI calibration file (.cal) of the F/T sensor (required for quanser)")
    g.add_argument("--tare", action="store_true", help="zero the F/T bias before starting (robot at rest)")
    g.add_argument("--watchdog", type=float, default=0.05, help="card watchdog timeout, s")
    g.add_argument(
        "--samples-in-buffer",
        type=int,
        default=100,
        help="reader task buffer: a loop this many samples behind stops with a buffer overflow",
    )
    g = p.add_argument_group("fake and emulator")
    g.add_argument(
        "--force",
        type=float,
        nargs=3,
        default=[0.0, 0.0, 0.0],
        metavar=("FX", "FY", "FZ"),
        help="operator force on the handle in N (sensor reading F_S for the fake card)",
    )
    g.add_argument("--fake-card", help="fake: keep the card registers in this file (inspectable after a crash)")
    g.add_argument(
        "--fake-clock",
        choices=["real", "virtual"],
        default="real",
        help="fake: real-time 1 kHz clock, or a virtual one (as fast as the code)",
    )
    g = p.add_argument_group("canopen (CiA 402 velocity drives; force from an ATI Net F/T)")
    g.add_argument("--can-interface", default="socketcan", help="python-can interface (socketcan, virtual, ...)")
    g.add_argument("--can-channel", default="can0", help="CAN channel (can0; any name for virtual)")
    g.add_argument("--can-bitrate", type=int, default=1_000_000, help="bit/s")
    g.add_argument(
        "--node-ids",
        type=int,
        nargs=4,
        default=[1, 2, 3, 4],
        metavar=("P1", "R2", "R3", "R4"),
        help="CANopen node id of each joint's drive",
    )
    g.add_argument("--eds", help="the drives' EDS file (default: the package's minimal CiA 402 velocity drive)")
    g.add_argument(
        "--drive-watchdog", type=float, default=0.05, help="drives' RPDO deadline and master-heartbeat timeout, s"
    )
    g.add_argument(
        "--simulate-drives",
        action="store_true",
        help="run simulated CiA 402 drives on the bus in this process (use with --can-interface virtual)",
    )
    g.add_argument(
        "--netft",
        metavar="HOST",
        help="ATI Net F/T address for f_meas ('fake': a simulated box streaming --force); default: a constant --force",
    )
    g.add_argument("--netft-cpf", type=float, default=1_000_000.0, help="Net F/T counts per force unit (N)")
    g.add_argument("--netft-cpt", type=float, default=1_000_000.0, help="Net F/T counts per torque unit (N m)")
    g = p.add_argument_group("real time (optional, failing soft without privileges)")
    g.add_argument("--fifo", action="store_true", help="SCHED_FIFO for the loop thread")
    g.add_argument("--priority", type=int, default=80)
    g.add_argument("--mlock", action="store_true", help="mlockall")
    g.add_argument("--cpu", type=int, default=None, help="pin the loop thread to this CPU")
    g.add_argument("--gc", choices=["freeze", "disable", "none"], default="freeze")
    g = p.add_argument_group("safety")
    g.add_argument(
        "--disable",
        action="append",
        default=[],
        metavar="TRIGGER",
        help="ignore a trigger (e.g. OVERRUN on a VM), repeatable",
    )
    g.add_argument("--max-overruns", type=int, default=None)
    g.add_argument("--ee-speed-max", type=float, default=None, help="m/s (default 0.25)")
    g.add_argument("--ramp", type=float, default=None, help="stop ramp duration, s (default 0.2)")
    return p


def backend_options(args: argparse.Namespace) -> dict[str, Any]:
    """The options of :func:`shad_hw.make_backend` that the ``live`` command line sets.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed ``live`` arguments.

    Returns
    -------
    dict
        ``{option: value}`` for every key of :data:`shad_hw.BACKEND_OPTIONS` the command has.
    """
    return {
        "card": args.card,
        "card_id": args.card_id,
        "cal": args.cal,
        "watchdog": args.watchdog,
        "samples_in_buffer": args.samples_in_buffer,
        "force": args.force,
        "fake_card": args.fake_card,
        "fake_clock": args.fake_clock,
        # with --fifo the emulator runs real-time too, just below the loop
        "fifo_priority": max(1, args.priority - 10) if args.fifo else 0,
        "can_interface": args.can_interface,
        "can_channel": args.can_channel,
        "can_bitrate": args.can_bitrate,
        "node_ids": args.node_ids,
        "eds": args.eds,
        "drive_watchdog": args.drive_watchdog,
        "simulate_drives": args.simulate_drives,
        "netft": args.netft,
        "netft_cpf": args.netft_cpf,
        "netft_cpt": args.netft_cpt,
    }


def main_live(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``shad-blocks live`` (``argv``: the arguments after ``live``).

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments after ``live`` (default: ``sys.argv[1:]``); a leading
        ``live`` is dropped.

    Returns
    -------
    int
        The exit status: 0 normal end, 3 safety stop, 2 error (message on
        stderr). Invalid arguments and ``--help`` exit through argparse
        (``SystemExit`` with status 2 and 0).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["live"]:
        argv = argv[1:]
    parser = build_live_parser()
    try:
        full, from_file = config_argv(parser, argv)
    except UsageError as exc:
        print(f"shad-blocks live: error: {exc}", file=sys.stderr)
        return 2
    args = parser.parse_args(full)
    try:
        params = merge_params(from_file, args.param)
        diagram = resolve_diagram(args.diagram)()
        check_names(diagram, params)
        safety_kw: dict[str, Any] = {"disabled": {d.upper() for d in args.disable}}
        if args.max_overruns is not None:
            safety_kw["max_overruns"] = args.max_overruns
        if args.ee_speed_max is not None:
            safety_kw["ee_speed_max"] = args.ee_speed_max
        if args.ramp is not None:
            safety_kw["ramp_s"] = args.ramp
        safety = SafetyConfig(**safety_kw)
        rt = RealtimeOptions(fifo=args.fifo, priority=args.priority, mlock=args.mlock, gc=args.gc, cpu=args.cpu)
        backend, extras = make_backend(args.backend, **backend_options(args))
        if args.tare:
            if args.backend in ("emulator", "canopen"):
                raise ValueError("--tare applies to the quanser and fake backends")
            backend.open()  # tare with the drives disabled, before the loop; the bias stays in backend.ft
            bias = backend.tare()
            print(f"F/T tare: bias {[round(float(b), 4) for b in bias]} V")
            backend.close()
        try:
            result = run_live(
                diagram,
                backend,
                args.duration,
                Path(args.out),
                params=params,
                safety=safety,
                realtime=rt,
                log=args.log,
                meta={"argv": argv},
            )
        finally:
            for extra in extras:
                extra.close()
    except (UsageError, ValueError, RuntimeError, OSError, ImportError) as exc:
        print(f"shad-blocks live: error: {exc}", file=sys.stderr)
        return 2
    print(result.message())
    print(f"log: {result.out_dir / 'telemetry.shlog'}  timing: {result.out_dir / 'timing.json'}")
    return 0 if result.normal else 3


if __name__ == "__main__":
    sys.exit(main_live())
