"""FMU export of shad-blocks diagrams: generated C, FMI 2.0 and 3.0 co-simulation.

>>> import shad_blocks as sb, shad_fmi
>>> d = sb.Diagram("gain_demo", dt=1e-3)
>>> _ = d.add("k", sb.Gain(2.0))
>>> d.export_input("u", "k"); d.export_output("y", "k")
>>> gm = shad_fmi.generate_model(d)
>>> [(v.name, v.causality, v.variability) for v in gm.variables]
[('u', 'input', 'discrete'), ('y', 'output', 'discrete'), ('k.k', 'parameter', 'tunable')]
>>> gm.by_name("y").depends_on
('u',)

``export_fmu(diagram, "gain_demo.fmu", fmi_version=2)`` compiles it with gcc
into a co-simulation FMU whose ``doStep(t, h)`` runs ``h / dt`` ticks of
the diagram exactly as ``diagram.simulate`` does.

The C model of the diagram comes from ``shad_blocks.cgen`` (the code
generator shared with the compiled mode); this package adds the FMI 2 / 3
wrappers, ``modelDescription.xml`` and the build. The core package
``shad_blocks`` never imports this one.
"""

__version__ = "0.1.0"

from shad_blocks.cgen import (  # noqa: E402
    C_EMITTERS,
    GeneratedModel,
    UnsupportedBlockError,
    Variable,
    register,
    supported_types,
)

from .build import export_fmu, generate_model  # noqa: E402
from .errors import ExportError  # noqa: E402

__all__ = [
    "C_EMITTERS",
    "ExportError",
    "GeneratedModel",
    "UnsupportedBlockError",
    "Variable",
    "__version__",
    "export_fmu",
    "generate_model",
    "register",
    "supported_types",
]
