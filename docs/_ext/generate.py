"""Pages generated from the code at build time: the block library table and the benchmark tables.

Run by ``conf.py`` before Sphinx reads the sources; writes Markdown into ``docs/generated/``
(git-ignored), each file replaced atomically so an interrupted build leaves no half-written page.
"""

from __future__ import annotations

import inspect
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import control

import shad_blocks as sb
import shad_blocks.shad as shad
from shad_blocks.cgen import C_EMITTERS
from shad_blocks.core.files import atomic_write

# blocks that need constructor arguments to exist: the smallest meaningful ones
EXAMPLE_BLOCKS: dict[str, Callable[[], sb.Block]] = {
    "FromArray": lambda: sb.FromArray([0.0, 1.0], [0.0, 1.0]),
    "TransferFunction": lambda: sb.TransferFunction(control.tf([1.0], [1.0, 1.0])),
    "StateSpace": lambda: sb.StateSpace(control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])),
    "ZeroOrderHold": lambda: sb.ZeroOrderHold(sample_period=0.01),
    "Function": lambda: sb.Function(lambda t, u: 2.0 * u, inputs={"u": ()}, outputs={"y": ()}),
    "ODE": lambda: sb.ODE(lambda t, x: -x, x0=[1.0]),
}
# blocks whose ports come from a file or the user: described, not instantiated
DESCRIBED_PORTS = {"FMU": "the FMU's Real/Float64 inputs and outputs, named after its variables"}


def write_atomic(path: Path, text: str) -> None:
    """Replace ``path`` with ``text`` in one rename; skip when unchanged (keeps Sphinx's cache valid)."""
    if path.exists() and path.read_text(encoding="utf-8") == text:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda f: f.write(text))


def _cell(text: Any) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _shape(shape: tuple[int, ...]) -> str:
    return "scalar" if shape == () else str(shape)


def _public_blocks() -> list[tuple[str, type]]:
    found = []
    for where, module in (("shad_blocks", sb), ("shad_blocks.shad", shad)):
        for name in module.__all__:
            obj = getattr(module, name)
            if inspect.isclass(obj) and issubclass(obj, sb.Block) and obj not in (sb.Block, sb.Diagram):
                found.append((f"{where}.{name}", obj))
    return found


def _ports(block: sb.Block) -> str:
    rows = []
    for name, port in block.inputs.items():
        rows.append(f"in `{name}` {_shape(port.shape)} {port.unit or '-'}")
    for name, port in block.outputs.items():
        ft = port.feedthrough
        if ft == (sb.ALL_INPUTS,):
            ft_text = "all inputs" if block.inputs else "none"
        else:
            ft_text = ", ".join(ft) or "none"
        rows.append(f"out `{name}` {_shape(port.shape)} {port.unit or '-'}, feedthrough: {ft_text}")
    return "<br>".join(_cell(r) for r in rows)


def block_table() -> str:
    """The block library as a Markdown table, one row per public block."""
    lines = [
        "| block | ports (direction, name, shape, unit, feedthrough) | parameters | C emitter |",
        "|---|---|---|---|",
    ]
    for qualname, cls in _public_blocks():
        name = cls.__name__
        summary = _cell((inspect.getdoc(cls) or "").splitlines()[0])
        if name in DESCRIBED_PORTS:
            ports, params = _cell(DESCRIBED_PORTS[name]), "the FMU's parameters"
        else:
            block = EXAMPLE_BLOCKS[name]() if name in EXAMPLE_BLOCKS else cls()
            ports = _ports(block)
            params = ", ".join(f"`{p}`" + (" (tunable)" if par.tunable else "") for p, par in block.params.items())
        c_emitter = "yes" if cls in C_EMITTERS else "no"
        lines.append(f"| {{py:class}}`{name} <{qualname}>`<br>{summary} | {ports} | {params or '-'} | {c_emitter} |")
    n_c = sum(cls in C_EMITTERS for _, cls in _public_blocks())
    lines += ["", f"{n_c} of {len(_public_blocks())} public blocks have a C emitter."]
    return "\n".join(lines) + "\n"


BENCH_COLUMNS = [
    ("tool", "tool"),
    ("mode", "mode"),
    ("steps_per_s", "steps/s"),
    ("x_final", "x final"),
    ("abs_error", "abs. error"),
    ("ratio_to_interpreted", "x interpreted"),
    ("ratio_to_compiled", "x compiled"),
    ("note", "note"),
]


# significant digits per column: the final value to compare with the reference, the rest at a glance
DIGITS = {"x_final": 12}


def _number(value: Any, key: str) -> str:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return _cell("" if value is None else value)
    if key not in DIGITS and (isinstance(value, int) or abs(value) >= 1000):
        return f"{value:,.0f}"
    return f"{value:.{DIGITS.get(key, 3)}g}"


def benchmark_tables(results_dir: Path) -> str:
    """Every ``*-latest.json`` of ``results_dir`` as a section with its rows as a table."""
    files = sorted(results_dir.glob("*-latest.json"))
    if not files:
        return (
            f"No benchmark results were present when this site was built (no `*-latest.json` in "
            f"`benchmarks/{results_dir.name}/`).\n"
        )
    out = []
    for path in files:
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            rows = data["rows"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise RuntimeError(f"benchmark results {path.name}: not a results file ({exc})") from exc
        out.append(f"### {_cell(data.get('benchmark', path.stem))}\n")
        machine = ", ".join(f"{k} {v}" for k, v in (data.get("machine") or {}).items())
        versions = ", ".join(f"{k} {v}" for k, v in (data.get("versions") or {}).items())
        out.append(f"`benchmarks/{results_dir.name}/{path.name}`, {_cell(data.get('date', 'undated'))}.\n")
        if machine:
            out.append(f"Machine: {_cell(machine)}.\n")
        if versions:
            out.append(f"Versions: {_cell(versions)}.\n")
        if data.get("reference") is not None:
            out.append(f"Reference: {_cell(data['reference'])}.\n")
        keys = [k for k, _ in BENCH_COLUMNS if any(k in r for r in rows)]
        out.append("| " + " | ".join(title for k, title in BENCH_COLUMNS if k in keys) + " |")
        out.append("|" + "---|" * len(keys))
        for r in rows:
            out.append("| " + " | ".join(_number(r.get(k), k) for k in keys) + " |")
        out.append("")
    return "\n".join(out) + "\n"


def readme_section(readme: Path, title: str) -> str:
    """The body of the ``## title`` section of the README."""
    lines = readme.read_text(encoding="utf-8").splitlines()
    start = lines.index(f"## {title}") + 1
    end = next((i for i in range(start, len(lines)) if lines[i].startswith("## ")), len(lines))
    return "\n".join(lines[start:end]).strip() + "\n"


def generate(docs: Path) -> None:
    """Write every generated page into ``docs/generated``."""
    root = docs.parent
    out = docs / "generated"
    write_atomic(out / "block_table.md", block_table())
    write_atomic(out / "benchmarks.md", benchmark_tables(root / "benchmarks" / "results"))
    write_atomic(out / "readme_performance.md", readme_section(root / "README.md", "Performance"))
    station_readme = root / "station" / "README.md"
    if station_readme.exists():
        # the page has its own title: drop the README's, keep its sections
        body = station_readme.read_text(encoding="utf-8").split("\n", 1)[1]
        write_atomic(out / "station_readme.md", body)
    else:
        write_atomic(out / "station_readme.md", "The station's modules are documented in {py:mod}`shad_station`.\n")
