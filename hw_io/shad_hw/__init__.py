"""shad_hw: live hardware I/O for shad-blocks diagrams (Quanser Q8, a fake HIL card, an emulated robot).

The core package ``shad_blocks`` never imports this one. See ``hw_io/README.md``.
"""
