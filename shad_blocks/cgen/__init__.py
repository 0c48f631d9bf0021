"""Generate C from a diagram: the code generator shared by every C route.

The FMU export (``fmus/``) and the compiled execution mode both turn a
compiled diagram into one C model (``model.h`` / ``model.c``) with this
package; they differ only in the wrapper around it. The emitters live beside
their blocks and register themselves when their package is imported
(``shad_blocks.blocks.c_emitters``, ``shad_blocks.shad.c_emitters``): this
package knows no block.

* :mod:`.emitter` -- the registry of per-block C emitters and what an emitter
  works with (:class:`CBlock`, :class:`Slot`, C text helpers);
* :mod:`.model` -- the whole model: the struct, the schedule (the builder);
  :mod:`.interface` -- what a model exposes (its variables, :class:`.GeneratedModel`);
  :mod:`.support` -- which diagrams compile, and the refusals naming the blocks that do not;
* :mod:`.run` -- the compiled execution mode (``simulate(mode="compiled")``):
  the model with its parameters and run constants as runtime data, one
  struct per batch member, a C loop over the whole run, built with the system
  C compiler and cached; its structs are :mod:`.compiled_run`, its memo of
  prepared runs :mod:`.memo`.

>>> import shad_blocks as sb
>>> from shad_blocks import cgen
>>> d = sb.Diagram("gain_demo", dt=1e-3)
>>> _ = d.add("k", sb.Gain(2.0))
>>> d.export_input("u", "k"); d.export_output("y", "k")
>>> gm = cgen.generate_model(d)
>>> [(v.name, v.causality, v.variability) for v in gm.variables]
[('u', 'input', 'discrete'), ('y', 'output', 'discrete'), ('k.k', 'parameter', 'tunable')]
>>> sorted(gm.files)
['model.c', 'model.h']
"""

from . import run as _run  # noqa: F401  (registers the "c" executor)
from .emitter import (
    C_EMITTERS,
    CBlock,
    CodegenError,
    Embedded,
    RunConst,
    Slot,
    UnsupportedBlockError,
    attr,
    cfloat,
    cstr,
    emitter_for,
    np_sum,
    register,
    supported_types,
)
from .model import (
    K_FIXED,
    K_INPUT,
    K_OUTPUT,
    K_TIME,
    K_TUNABLE,
    GeneratedModel,
    ScalarVariable,
    Variable,
    build_model,
    c_identifier,
    element_names,
    feedthrough_inputs,
    generate_model,
    scalarize,
)

__all__ = [
    "C_EMITTERS",
    "CBlock",
    "CodegenError",
    "Embedded",
    "GeneratedModel",
    "K_FIXED",
    "K_INPUT",
    "K_OUTPUT",
    "K_TIME",
    "K_TUNABLE",
    "RunConst",
    "ScalarVariable",
    "Slot",
    "UnsupportedBlockError",
    "Variable",
    "attr",
    "build_model",
    "c_identifier",
    "cfloat",
    "cstr",
    "element_names",
    "emitter_for",
    "feedthrough_inputs",
    "generate_model",
    "np_sum",
    "register",
    "scalarize",
    "supported_types",
]
