"""``shad-blocks export``: an example diagram as an FMU.

::

    shad-blocks export DIAGRAM --fmi 2|3 [--route native|python] -o X.fmu [--param NAME=VALUE ...]

``DIAGRAM`` is one of :data:`shad_fmi.examples.EXAMPLES` (``admittance``,
``tracking``, ``controller-admittance``, ``plant``; see
:mod:`shad_fmi.examples` for their ports). ``--param`` sets a block
parameter before the export, as ``simulate(params=...)`` does (its value
becomes the FMU parameter's start value): ``NAME`` is ``"<block path>.<param>"``
(``adm.M``, ``vc.Kp``, ``robot/plant.tau``) and ``VALUE`` a number, a
comma-separated or ``[...]`` list (``1,2,3``; ``[[1,0],[0,1]]``),
``true``/``false``, or a word for an option (``vc.mode=paper``).

Errors are one line ``shad-blocks export: error: ...`` naming what is at
fault, with exit code 2; nothing is written then (the FMU appears only when
complete).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

PROG = "shad-blocks export"

ROUTE_PYTHON_FMI3_MESSAGE = (
    "--route python makes FMI 2.0 FMUs only (pythonfmu supports FMI 2.0 co-simulation, not FMI 3.0): "
    "use --fmi 2 --route python, or --fmi 3 --route native"
)


class UsageError(Exception):
    """A command-line mistake, reported as one line with exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line instead of usage + message
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``shad-blocks export``."""
    from .examples import EXAMPLES

    p = _Parser(prog=PROG, description="Export a SHAD example diagram as an FMI co-simulation FMU.")
    p.add_argument("diagram", metavar="DIAGRAM", choices=list(EXAMPLES), help="which diagram: " + ", ".join(EXAMPLES))
    p.add_argument("--fmi", required=True, choices=["2", "3"], help="FMI version of the FMU (2.0 or 3.0)")
    p.add_argument(
        "--route",
        default="native",
        choices=["native", "python"],
        help="native: generated C, compiled with gcc (default); python: a pythonfmu FMI 2.0 FMU that runs "
        "the Python diagram (needs Python and shad-blocks at the importer)",
    )
    p.add_argument("-o", "--output", required=True, metavar="X.fmu", help="the FMU file to write")
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="set a block parameter, e.g. adm.M=200 or vc.Kp=5,5,5 (repeatable)",
    )
    p.add_argument("--dt", type=float, default=1e-3, help="base step of the diagram in s (default 0.001)")
    return p


def parse_value(text: str) -> Any:
    """A ``--param`` value: a number, a list of numbers (``1,2`` or JSON), a boolean or a word.

    Parameters
    ----------
    text : str
        The text after ``=`` (surrounding blanks are ignored).

    Returns
    -------
    float, list or str
        ``true``/``false`` (any case) as 1.0/0.0; a number as a float; a
        ``[...]`` JSON list as parsed (possibly nested); a comma-separated
        list as a list of floats; anything else as the word itself (an option
        such as ``paper``, which the block checks).

    Raises
    ------
    UsageError
        The value is empty, an invalid ``[...]`` list, or a comma-separated
        list with an entry that is not a number.
    """
    s = text.strip()
    low = s.lower()
    if low in ("true", "false"):
        return 1.0 if low == "true" else 0.0
    try:
        return float(s)
    except ValueError:
        pass
    if s.startswith("["):
        try:
            value = json.loads(s)
        except json.JSONDecodeError as exc:
            raise UsageError(f"--param value {text!r} is not a valid [...] list ({exc.msg})") from None
        return value
    if "," in s:
        try:
            return [float(x) for x in s.split(",")]
        except ValueError:
            raise UsageError(f"--param value {text!r} is not a comma-separated list of numbers") from None
    if not s:
        raise UsageError("--param value is empty")
    return s  # an option such as vc.mode=paper; the block checks it


def parse_params(items: Sequence[str]) -> dict[str, Any]:
    """``["adm.M=200", ...]`` -> ``{"adm.M": 200.0}`` (a name given twice is an error).

    Parameters
    ----------
    items : sequence of str
        The ``--param`` arguments, each ``NAME=VALUE`` with ``NAME`` of the
        form ``"<block path>.<parameter>"``; ``VALUE`` is read by
        :func:`parse_value`.

    Returns
    -------
    dict of str to object
        ``{name: value}``, in the order given.

    Raises
    ------
    UsageError
        An item without ``=`` or a name, a name without a ``.``, a name
        given twice, or a bad value.
    """
    out: dict[str, Any] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise UsageError(f"--param {item!r}: expected NAME=VALUE, e.g. adm.M=200")
        if "." not in name:
            raise UsageError(f"--param {item!r}: NAME must be '<block path>.<parameter>', e.g. adm.M or vc.Kp")
        if name in out:
            raise UsageError(f"--param {name!r} is given twice")
        out[name] = parse_value(value)
    return out


def check_names(diagram: Any, params: dict[str, Any]) -> None:
    """Refuse a ``--param`` name that is not a parameter of the diagram, listing what there is.

    Parameters
    ----------
    diagram : shad_blocks.Diagram
        The diagram to be exported (it is compiled to find its blocks).
    params : dict of str to object
        The parameter overrides, ``{"<block path>.<parameter>": value}``
        (only the names are checked).

    Raises
    ------
    UsageError
        A name whose block path is not a block of the diagram, or whose
        parameter is not one of that block's; the message suggests the
        closest name and lists the valid ones.
    """
    import difflib

    leaves = diagram.compile().leaves
    for key in params:
        path, _, pname = key.rpartition(".")
        if path not in leaves:
            close = difflib.get_close_matches(path, list(leaves), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise UsageError(
                f"--param {key}: diagram {diagram.name!r} has no block {path!r}{hint} (its blocks: {', '.join(leaves)})"
            )
        block = leaves[path]
        if pname not in block.params:
            close = difflib.get_close_matches(pname, list(block.params), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise UsageError(
                f"--param {key}: block {path!r} ({type(block).__name__}) has no parameter "
                f"{pname!r}{hint} (its parameters: {', '.join(block.params)})"
            )


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


def main_export(argv: Sequence[str] | None = None) -> int:
    """Run ``shad-blocks export`` with ``argv`` (without the ``export`` word); return the exit code.

    Parameters
    ----------
    argv : sequence of str, optional
        The command-line arguments after ``export`` (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        0 when the FMU is written (or for ``--help``), 2 on an error (a
        one-line message ``shad-blocks export: error: ...`` on stderr).
    """
    try:
        args = build_parser().parse_args(argv)
        return _export(args)
    except UsageError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help
        return exc.code if isinstance(exc.code, int) else 0
    except (ValueError, RuntimeError, OSError) as exc:  # diagram, parameter, export and build errors
        print(f"{PROG}: error: {_first_line(exc)}", file=sys.stderr)
        return 2


def _export(args: argparse.Namespace) -> int:
    from .build import export_fmu
    from .examples import example

    if args.route == "python" and args.fmi != "2":
        raise UsageError(ROUTE_PYTHON_FMI3_MESSAGE)
    out = Path(args.output)
    if out.suffix != ".fmu":
        raise UsageError(f"-o {args.output}: the output file must end in .fmu")
    if out.is_dir():
        raise UsageError(f"-o {args.output}: is a directory; give the .fmu file to write")
    if out.parent.exists() and not out.parent.is_dir():
        raise UsageError(f"-o {args.output}: {out.parent} is not a directory")
    if not (args.dt > 0):
        raise UsageError(f"--dt {args.dt!r}: the base step must be > 0")
    params = parse_params(args.param)
    diagram = example(args.diagram, dt=args.dt)
    check_names(diagram, params)
    version = int(args.fmi)
    route = "python" if args.route == "python" else "c"
    path = export_fmu(diagram, out, version, params=params, route=route)
    ins = ", ".join(diagram.inputs) or "none"
    outs = ", ".join(diagram.outputs) or "none"
    needs = "; python route: the importer needs Python and shad-blocks" if route == "python" else ""
    print(
        f"wrote {path} (FMI {version}.0 co-simulation of {args.diagram!r}, dt = {args.dt:g} s; "
        f"inputs: {ins}; outputs: {outs}{needs})"
    )
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main_export())
