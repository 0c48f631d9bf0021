"""The one ``--param NAME=VALUE`` parser and the ``--config FILE.toml`` reader of every command.

``--param`` sets a block parameter (``adm.M=200``, ``vc.Kp=5,5,5``,
``robot/plant.tau=0.02``) for ``export`` and ``live``, or a field of a
study's configuration (``obstacle.kg=2``) for ``reproduce``. A value is a
number, a comma-separated or ``[...]`` list (``1,2,3``; ``[[1,0],[0,1]]``),
``true``/``false``, or a word for an option (``vc.mode=paper``).

``--config FILE.toml`` holds the same settings in a file: a ``[params]``
table (``"adm.M" = 200``, ``"vc.Kp" = [5, 5, 5]``) and the command's options
by their long names (``backend = "fake"``, ``duration = 2.0``,
``samples_in_buffer = 100``, ``tare = true``, ``force = [10, 0, 0]``).
Values given on the command line win over the file's.
"""

from __future__ import annotations

import argparse
import difflib
import json
import math
import tomllib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, NoReturn

__all__ = [
    "UsageError",
    "add_config_option",
    "add_param_option",
    "OneLineParser",
    "check_names",
    "config_argv",
    "integer",
    "merge_params",
    "number",
    "parse_params",
    "parse_value",
]


class UsageError(Exception):
    """A command-line mistake, reported as one line with exit code 2."""


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors raise :class:`UsageError` (one line) instead of printing the usage."""

    def error(self, message: str) -> NoReturn:
        """Raise :class:`UsageError` with ``message``.

        Parameters
        ----------
        message : str
            What argparse found wrong.
        """
        raise UsageError(message)


def number(
    *, above: float | None = None, at_least: float | None = None, at_most: float | None = None
) -> Callable[[str], float]:
    """An argparse ``type=`` for a finite number within bounds (``inf`` and ``nan`` are refused).

    Parameters
    ----------
    above : float, optional
        The value must be greater than this.
    at_least : float, optional
        The value must be at least this.
    at_most : float, optional
        The value must be at most this.

    Returns
    -------
    callable
        ``text -> float``, raising :class:`argparse.ArgumentTypeError` (which
        argparse reports as ``argument --NAME: ...``) with the bounds.
    """
    bounds = [f"> {above:g}" if above is not None else "", f">= {at_least:g}" if at_least is not None else ""]
    bounds.append(f"<= {at_most:g}" if at_most is not None else "")
    want = " and ".join(b for b in bounds if b)
    want = f"a finite number {want}".rstrip()

    def convert(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r} (must be {want})") from None
        ok = math.isfinite(v) and (above is None or v > above) and (at_least is None or v >= at_least)
        if not ok or (at_most is not None and v > at_most):
            raise argparse.ArgumentTypeError(f"must be {want}, got {text!r}")
        return v

    convert.__name__ = "number"  # argparse names the type in some messages
    return convert


def integer(*, at_least: int | None = None, at_most: int | None = None) -> Callable[[str], int]:
    """An argparse ``type=`` for an integer within bounds.

    Parameters
    ----------
    at_least : int, optional
        The smallest value allowed.
    at_most : int, optional
        The largest value allowed.

    Returns
    -------
    callable
        ``text -> int``, raising :class:`argparse.ArgumentTypeError` with the bounds.
    """
    bounds = [f">= {at_least}" if at_least is not None else "", f"<= {at_most}" if at_most is not None else ""]
    want = f"an integer {' and '.join(b for b in bounds if b)}".rstrip()

    def convert(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r} (must be {want})") from None
        if (at_least is not None and v < at_least) or (at_most is not None and v > at_most):
            raise argparse.ArgumentTypeError(f"must be {want}, got {text!r}")
        return v

    convert.__name__ = "integer"
    return convert


def add_param_option(parser: argparse.ArgumentParser, help: str) -> None:
    """Add the repeatable ``--param NAME=VALUE`` option (raw text; read it with :func:`parse_params`).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser.
    help : str
        The option's help text.
    """
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help=help)


def add_config_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--config FILE.toml`` (read by :func:`config_argv` before the command line is parsed).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser.
    """
    parser.add_argument(
        "--config",
        metavar="FILE.toml",
        help='a TOML file: a [params] table ("block.name" = value) and the command\'s options by their long '
        "names; the command line wins over the file",
    )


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


def _check_name(name: str, item: str) -> None:
    if "." not in name:
        raise UsageError(f"--param {item!r}: NAME must be '<block path>.<parameter>', e.g. adm.M or vc.Kp")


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
        _check_name(name, item)
        if name in out:
            raise UsageError(f"--param {name!r} is given twice")
        out[name] = parse_value(value)
    return out


def _toml_value(value: Any, where: str) -> Any:
    """A value of the file's [params] table, read as the same value given to ``--param`` would be."""
    if isinstance(value, bool):
        return 1.0 if value else 0.0
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, str):
        return parse_value(value)
    if isinstance(value, list):
        return [_toml_value(v, where) for v in value]
    raise UsageError(f"{where}: a value must be a number, a list, a boolean or a string, got {type(value).__name__}")


def _read_toml(path: str) -> dict[str, Any]:
    try:
        with Path(path).open("rb") as f:
            return tomllib.load(f)
    except OSError as exc:
        raise UsageError(f"--config {path}: cannot read it ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"--config {path}: not valid TOML ({exc})") from None


def config_argv(parser: argparse.ArgumentParser, argv: Sequence[str]) -> tuple[list[str], dict[str, Any]]:
    """The file of ``--config`` in ``argv`` (if any) as arguments before ``argv``, and its [params] table.

    The file's options become command-line arguments placed before the
    given ones, so that argparse checks them as usual and a value on the
    command line wins (it comes last).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser (its options say which keys the file may hold).
    argv : sequence of str
        The command's arguments.

    Returns
    -------
    argv : list of str
        The file's options, then ``argv``.
    params : dict of str to object
        The file's ``[params]`` table, ``{"block.name": value}`` (values read
        as :func:`parse_value` reads them); empty without ``--config``.

    Raises
    ------
    UsageError
        A file that cannot be read or is not TOML, a key that is not an
        option of the command (the message lists them), a ``[params]`` that
        is not a table, or a bad value.
    """
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--config")
    known, _ = pre.parse_known_args(list(argv))
    if not known.config:
        return list(argv), {}
    path = known.config
    data = _read_toml(path)
    table = data.pop("params", {})
    if not isinstance(table, dict):
        raise UsageError(f"--config {path}: 'params' must be a table of \"block.name\" = value")
    params: dict[str, Any] = {}
    for name, value in table.items():
        _check_name(name, f"{name}={value}")
        params[name] = _toml_value(value, f"--config {path}: [params] {name!r}")
    # the long option of each key: argparse keeps no public table of them, so build one from the help's actions
    options = {
        a.dest: next((s for s in a.option_strings if s.startswith("--")), a.option_strings[0])
        for a in parser._actions  # noqa: SLF001 (argparse's documented-by-use list of actions)
        if a.option_strings and a.dest not in ("help", "config", "param")
    }
    out: list[str] = []
    for key, value in data.items():
        dest = key.replace("-", "_")
        if dest not in options:
            valid = ", ".join(sorted(options))
            close = difflib.get_close_matches(dest, list(options), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise UsageError(f"--config {path}: unknown option {key!r}{hint} (options: {valid})")
        flag = options[dest]
        if value is True:
            out.append(flag)
        elif value is False:
            continue
        elif isinstance(value, list):
            action = next(a for a in parser._actions if a.dest == dest)  # noqa: SLF001
            if isinstance(action, argparse._AppendAction):  # noqa: SLF001 (repeatable: one flag per value)
                for v in value:
                    out += [flag, str(v)]
            else:  # nargs: one flag, several values
                out += [flag, *(str(v) for v in value)]
        elif isinstance(value, dict):
            raise UsageError(f"--config {path}: option {key!r} must be a value, not a table")
        else:
            out += [flag, str(value)]
    return out + list(argv), params


def merge_params(from_file: Mapping[str, Any], items: Sequence[str]) -> dict[str, Any]:
    """The file's ``[params]`` overridden by the command line's ``--param`` items.

    Parameters
    ----------
    from_file : mapping of str to object
        The ``[params]`` table of ``--config`` (:func:`config_argv`).
    items : sequence of str
        The ``--param NAME=VALUE`` arguments (:func:`parse_params`).

    Returns
    -------
    dict of str to object
        ``{name: value}``: the file's, then the command line's (which win).
    """
    return {**from_file, **parse_params(items)}


def check_names(diagram: Any, params: Mapping[str, Any]) -> None:
    """Refuse a ``--param`` name that is not a parameter of the diagram, listing what there is.

    Parameters
    ----------
    diagram : shad_blocks.Diagram
        The diagram (it is compiled to find its blocks).
    params : mapping of str to object
        The parameter overrides, ``{"<block path>.<parameter>": value}``
        (only the names are checked).

    Raises
    ------
    UsageError
        A name whose block path is not a block of the diagram, or whose
        parameter is not one of that block's; the message suggests the
        closest name and lists the valid ones.
    """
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
