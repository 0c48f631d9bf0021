"""``reproduce --param STUDY.FIELD=VALUE``: a study's configuration from the command line.

Each study of the registry has a configuration dataclass
(:class:`~shad_diagrams.demo.DemoStudy`, :class:`~shad_diagrams.obstacle.ObstacleStudy`,
:class:`~shad_diagrams.admittance.AdmittanceStudy`,
:class:`~shad_diagrams.frequency.FrequencyStudy`); ``STUDY.FIELD`` names one of
its fields (``obstacle.kg=2``, ``demo.M=200``, ``admittance.n_subjects=3``,
``frequency.sweep_M=50``, ``admittance.table=[[100,100],[200,50]]``). A value
takes the type of the field's default: whole numbers for integers, numbers for
floats, a word for a string, lists for tuples and lists (nested as the default is).
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Mapping
from typing import Any

from .params import UsageError

__all__ = ["check_studies", "study_config"]


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _like(value: Any, default: Any, key: str) -> Any:
    """``value`` (as ``--param`` read it) converted to the type of the field's ``default``."""
    if isinstance(default, bool):
        if value not in (0.0, 1.0):
            raise UsageError(f"--param {key}: must be true or false, got {value!r}")
        return bool(value)
    if isinstance(default, int):
        if not (isinstance(value, float) and value.is_integer()):
            raise UsageError(f"--param {key}: must be a whole number, got {value!r}")
        return int(value)
    if isinstance(default, float):
        if not isinstance(value, float):
            raise UsageError(f"--param {key}: must be a number, got {value!r}")
        return value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise UsageError(f"--param {key}: must be a word (such as {default!r}), got {value!r}")
        return value
    if isinstance(default, (tuple, list)):
        if not isinstance(value, list):
            raise UsageError(f"--param {key}: must be a list (such as {list(default)!r}), got {value!r}")
        item = default[0] if len(default) else None
        items = [_like(v, item, key) if item is not None else v for v in value]
        return tuple(items) if isinstance(default, tuple) else items
    return value


def study_config(study: str, config: type | None, params: Mapping[str, Any]) -> Any:
    """The configuration of ``study`` with the ``params`` that name it (``None``: none name it).

    Parameters
    ----------
    study : str
        The study's name in the registry (the ``STUDY`` of ``STUDY.FIELD``).
    config : type or None
        Its configuration dataclass (None: a study without one).
    params : mapping of str to object
        All ``--param`` values, ``{"STUDY.FIELD": value}``; those of other studies are ignored.

    Returns
    -------
    object or None
        ``config(**fields)``, or None when no parameter names ``study`` (the study's defaults).

    Raises
    ------
    UsageError
        A field that ``config`` does not have (the message lists its fields),
        a value of the wrong type, or a configuration the study refuses.
    """
    mine = {k.partition(".")[2]: (k, v) for k, v in params.items() if k.partition(".")[0] == study}
    if not mine:
        return None
    fields = {f.name: f for f in dataclasses.fields(config)} if config is not None else {}
    kw: dict[str, Any] = {}
    for name, (key, value) in mine.items():
        if name not in fields:
            close = difflib.get_close_matches(name, list(fields), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            what = config.__name__ if config is not None else "no configuration"
            raise UsageError(
                f"--param {key}: study {study!r} ({what}) has no field {name!r}{hint} "
                f"(its fields: {', '.join(fields) or 'none'})"
            )
        kw[name] = _like(value, _default(fields[name]), key)
    assert config is not None  # fields is empty without a config, so a name was refused above
    try:
        return config(**kw)
    except (TypeError, ValueError) as exc:
        raise UsageError(f"--param {', '.join(k for k, _ in mine.values())}: {exc}") from None


def check_studies(studies: list[str], known: list[str], params: Mapping[str, Any]) -> None:
    """Refuse a ``--param`` whose ``STUDY`` is not a study, or not one being reproduced.

    Parameters
    ----------
    studies : list of str
        The studies being reproduced.
    known : list of str
        Every study of the registry.
    params : mapping of str to object
        The ``--param`` values, ``{"STUDY.FIELD": value}``.

    Raises
    ------
    UsageError
        A name whose ``STUDY`` is unknown or not among ``studies``.
    """
    for key in params:
        study = key.partition(".")[0]
        if study not in known:
            raise UsageError(f"--param {key}: no study {study!r} (studies: {', '.join(known)})")
        if study not in studies:
            raise UsageError(f"--param {key}: study {study!r} is not being reproduced ({', '.join(studies)})")
