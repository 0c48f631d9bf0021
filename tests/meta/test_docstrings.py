"""Meta-tests: every public block documents its ports and arguments.

Modelled on python-control's ``docstrings_test.py``: an undocumented block or
constructor argument fails the suite, so documentation cannot rot silently.
"""

from __future__ import annotations

import inspect

import pytest

import shad_blocks as sb
import shad_blocks.shad as shad


def _blocks(module: object) -> list[type]:
    objs = [getattr(module, n) for n in getattr(module, "__all__", [])]
    return [o for o in objs if inspect.isclass(o) and issubclass(o, sb.Block) and o is not sb.Block]


# the general library and the SHAD model
PUBLIC_BLOCKS = list(dict.fromkeys(_blocks(sb) + _blocks(shad)))


def _section(doc: str, title: str) -> str:
    lines = doc.splitlines()
    for i, line in enumerate(lines):
        if line.strip() == title and i + 1 < len(lines) and set(lines[i + 1].strip()) == {"-"}:
            body = []
            for nxt in lines[i + 2 :]:
                if nxt.strip() and set(nxt.strip()) == {"-"}:
                    body.pop()  # the next section's title
                    break
                body.append(nxt)
            return "\n".join(body)
    return ""


@pytest.mark.parametrize("cls", PUBLIC_BLOCKS, ids=lambda c: c.__name__)
def test_block_documents_ports_and_parameters(cls: type) -> None:
    doc = inspect.getdoc(cls) or ""
    assert doc, f"{cls.__name__} has no docstring"
    if cls is not sb.Diagram:
        assert _section(doc, "Ports"), f"{cls.__name__} docstring has no 'Ports' section"
    params = _section(doc, "Parameters")
    sig = inspect.signature(cls.__init__)
    missing = [
        name
        for name, p in sig.parameters.items()
        if name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD) and name not in params
    ]
    assert not missing, f"{cls.__name__}: arguments not documented under 'Parameters': {missing}"


def test_simulate_rejects_unknown_keywords() -> None:
    # Diagram.simulate forwards **kwargs: an unknown one must not be silently accepted
    d = sb.Diagram("d", dt=0.1)
    d.add("c", sb.Constant(1.0))
    with pytest.raises(TypeError, match="unexpected keyword argument 'tend'"):
        d.simulate(1.0, tend=2.0)
