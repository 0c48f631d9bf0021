"""The one registry of named diagrams: what ``reproduce``, ``export``, ``live`` and the station look up.

Each name has a one-line description and, per command that may use it, a
factory. One name can mean related things to different commands (the
``admittance`` study, the ``admittance`` closed loop exported as an FMU, the
``admittance`` controller run live): the registry says which.

==============  ========================================================================
command         factory
==============  ========================================================================
``reproduce``   ``study_run(out, config=None) -> summary``; the study's configuration
                class is :attr:`NamedDiagram.config` (a dataclass; ``--param
                STUDY.FIELD=VALUE`` sets its fields)
``export``      ``factory(dt=...) -> Diagram`` (an FMU's diagram, ports exported)
``live``        ``factory() -> Diagram``, inputs ``q_enc``, ``f_meas``; output ``w_cmd``
``station``     ``station``: ``factory(th_i=...) -> Diagram``, the controller of a live
                session (M and B retuned between trials); ``admittance``:
                ``factory(robot, M=..., B=..., th_i=..., operator=...) -> Diagram``,
                the closed loop of the simulated trials and subjects
==============  ========================================================================

>>> sorted(names("live"))
['admittance', 'admittance-noavoid']
>>> list(lookup("plant", "export")().inputs)
['w_cmd', 'f_human']
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from . import admittance, controllers, demo, examples, factories, frequency, obstacle

__all__ = ["COMMANDS", "REGISTRY", "NamedDiagram", "lookup", "names"]

#: the commands that look diagrams up here
COMMANDS = ("reproduce", "export", "live", "station")


@dataclass(frozen=True)
class NamedDiagram:
    """A name of the registry: its description and its factory for each command that may use it.

    Parameters
    ----------
    name : str
        The name users type (``shad-blocks export plant``).
    description : str
        One line saying what it is.
    factories : mapping of str to callable
        ``{command: factory}`` for the commands of :data:`COMMANDS` that may use it.
    config : type, optional
        ``reproduce`` only: the study's configuration dataclass (its fields are
        what ``--param STUDY.FIELD=VALUE`` may set).
    """

    name: str
    description: str
    factories: Mapping[str, Callable[..., Any]]
    config: type | None = None

    def __post_init__(self) -> None:
        unknown = sorted(set(self.factories) - set(COMMANDS))
        if unknown:
            raise ValueError(f"registry entry {self.name!r}: unknown command {unknown[0]!r} (commands: {COMMANDS})")


def _entries(*entries: NamedDiagram) -> dict[str, NamedDiagram]:
    return {e.name: e for e in entries}


#: name -> entry; the order is the order of ``reproduce all`` and of the help texts
REGISTRY: dict[str, NamedDiagram] = _entries(
    NamedDiagram(
        "demo",
        "one-axis admittance 1/(Ms+B) under a force step, checked against the closed form",
        {"reproduce": demo.run},
        config=demo.DemoStudy,
    ),
    NamedDiagram(
        "obstacle",
        "Sec. 4.1: position tracking with and without null-space obstacle avoidance (Fig. 6-8)",
        {"reproduce": obstacle.run},
        config=obstacle.ObstacleStudy,
    ),
    NamedDiagram(
        "admittance",
        "admittance control with avoidance (Fig. 4, M = B = 100): the Sec. 4.2 study, the closed loop with "
        "the simulated robot (export), the controller alone (live)",
        {
            "reproduce": admittance.run,
            "export": examples.admittance,
            "live": controllers.admittance_controller,
            "station": factories.admittance_loop,
        },
        config=admittance.AdmittanceStudy,
    ),
    NamedDiagram(
        "frequency",
        "the admittance's frequency response against 1/(Ms+B) (Table III terms, chirp and sine sweep)",
        {"reproduce": frequency.run},
        config=frequency.FrequencyStudy,
    ),
    NamedDiagram(
        "tracking",
        "the closed tracking loop of the obstacle study (Fig. 3), no inputs",
        {"export": examples.tracking},
    ),
    NamedDiagram(
        "controller-admittance",
        "the controller of 'admittance' alone (q_enc, f_meas -> w_cmd), for co-simulation",
        {"export": examples.controller_admittance},
    ),
    NamedDiagram(
        "plant",
        "the simulated robot of 'admittance' alone (w_cmd, f_human -> q_enc, f_meas, ...)",
        {"export": examples.plant},
    ),
    NamedDiagram(
        "admittance-noavoid",
        "the live admittance controller without the null-space avoidance (eq. 4)",
        {"live": controllers.admittance_controller_noavoid},
    ),
    NamedDiagram(
        "station",
        "the station's live admittance controller (the session retunes adm.M and adm.B between trials)",
        {"station": controllers.station_controller},
    ),
)


def names(command: str) -> list[str]:
    """The names ``command`` may use, in registry order.

    Parameters
    ----------
    command : str
        One of :data:`COMMANDS`.

    Returns
    -------
    list of str
        The names whose entry has a factory for ``command``.

    Raises
    ------
    ValueError
        ``command`` is not one of :data:`COMMANDS`.
    """
    if command not in COMMANDS:
        raise ValueError(f"unknown command {command!r}: the registry serves {', '.join(COMMANDS)}")
    return [n for n, e in REGISTRY.items() if command in e.factories]


def lookup(name: str, command: str) -> Callable[..., Any]:
    """The factory of ``name`` for ``command``.

    Parameters
    ----------
    name : str
        A name of the registry.
    command : str
        One of :data:`COMMANDS`.

    Returns
    -------
    callable
        The factory (not called; see the module's table for its arguments).

    Raises
    ------
    LookupError
        ``name`` has no factory for ``command``; the message lists the names that have one.
    """
    valid = names(command)
    entry = REGISTRY.get(name)
    if entry is None or command not in entry.factories:
        raise LookupError(f"no {command} diagram {name!r}; choose one of {', '.join(valid)}")
    return entry.factories[command]
