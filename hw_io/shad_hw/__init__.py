"""shad_hw: live hardware I/O for shad-blocks diagrams (Quanser Q8, a fake HIL card, an emulated robot).

It takes the controller diagram as an argument (:func:`shad_hw.runner.run_live`)
and creates backends with :func:`shad_hw.backends.make_backend`; it never imports the
application layer (``shad_diagrams``), and the core package ``shad_blocks``
never imports this one. See ``hw_io/README.md``.
"""

from .backends import BACKEND_OPTIONS, BACKENDS, make_backend

__all__ = ["BACKENDS", "BACKEND_OPTIONS", "make_backend"]
