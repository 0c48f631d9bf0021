"""Sphinx additions for the project's docstrings.

* The ``Ports`` section of the blocks' numpydoc docstrings: numpydoc knows only its own sections;
  ``conf.py`` registers ``Ports`` with its parser and this extension renders it, under a "Ports"
  rubric, after the docstring's other sections.
* Short cross-references (``:class:`Batch``` written inside another module) resolve to the one
  project object of that name.
"""

from __future__ import annotations

from typing import Any

from numpydoc.docscrape_sphinx import SphinxDocString


def _str_ports(self: SphinxDocString) -> list[str]:
    lines = list(self["Ports"]) if "Ports" in self._parsed_data else []
    while lines and not lines[-1].strip():
        lines.pop()
    if not any(line.strip() for line in lines):
        return []
    if any(set(line.strip()) <= {"=", " "} and line.strip() for line in lines):
        body = lines  # an RST simple table: as written
    else:
        # numpydoc-style "name : description" entries: a definition list
        body = []
        for line in lines:
            if line.strip() and not line[0].isspace():
                name, _, rest = line.partition(" : ")
                body += [f"**{name.strip()}**", f"    {rest.strip()}"] if rest else [line]
            else:
                body.append(line)
    return [".. rubric:: Ports", ""] + body + [""]


_original_str = SphinxDocString.__str__


def _str_with_ports(self: SphinxDocString, indent: int = 0, func_role: str = "obj") -> str:
    text: str = _original_str(self, indent=indent, func_role=func_role)
    ports = _str_ports(self)
    if not ports:
        return text
    pad = " " * indent
    return text + "\n" + "\n".join(pad + line if line else "" for line in ports) + "\n"


def setup(app: Any) -> dict[str, Any]:
    """Install the Ports rendering into numpydoc's Sphinx docstring class."""
    SphinxDocString.__str__ = _str_with_ports  # type: ignore[method-assign]
    app.connect("missing-reference", _resolve_short_name)
    app.connect("autodoc-skip-member", _skip_main_modules)
    return {"parallel_read_safe": True, "parallel_write_safe": True}


def _skip_main_modules(app: Any, what: str, name: str, obj: Any, skip: bool, options: Any) -> bool | None:
    """Keep ``python -m`` entry points (``__main__``) out of the API pages: they are command lines, not API."""
    return True if name.split(".")[-1] == "__main__" else None


def _resolve_short_name(app: Any, env: Any, node: Any, contnode: Any) -> Any:
    """Resolve a Python reference written with a short name (``:class:`Batch```) when exactly one
    documented object of the project ends with that name; anything else stays unresolved (and fails
    the nitpicky build)."""
    if node.get("refdomain") != "py":
        return None
    target = node["reftarget"].lstrip("~.")
    domain = env.get_domain("py")
    matches = [name for name in domain.objects if name == target or name.endswith("." + target)]
    if not matches and "." in target:
        # the public spelling (shad_blocks.Diagram) of an object documented where it is defined
        wanted = _import(target)
        last = target.rsplit(".", 1)[1]
        matches = [n for n in domain.objects if n.endswith("." + last) and wanted is not None and _import(n) is wanted]
    # a re-exported object may be documented under several names: all of them must be that one object
    if not matches or len({id(_import(name)) for name in matches}) != 1 or _import(matches[0]) is None:
        return None
    from sphinx.util.nodes import make_refnode

    name = min(matches, key=len)
    obj = domain.objects[name]
    return make_refnode(app.builder, node["refdoc"], obj.docname, obj.node_id, contnode, name)


def _import(dotted: str) -> Any:
    """The object named ``dotted`` (module path, then attributes), or None."""
    import importlib

    # attribute first, as Python resolves it: shad_blocks.core.linearize is the function, not its module
    parts = dotted.split(".")
    try:
        obj: Any = importlib.import_module(parts[0])
    except ImportError:
        return None
    for i, attr in enumerate(parts[1:], start=1):
        if hasattr(obj, attr):
            obj = getattr(obj, attr)
            continue
        try:
            obj = importlib.import_module(".".join(parts[: i + 1]))
        except ImportError:
            return None
    return obj
