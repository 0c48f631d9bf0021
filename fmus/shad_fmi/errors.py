"""The error of an FMU export."""

from shad_blocks import cgen

#: Errors of the export: the code generator's (a block that cannot be exported, a bad
#: parameter for it) and the build's (no compiler, a failed compile, no FMI headers, no
#: pythonfmu for the python route). An alias of :class:`shad_blocks.cgen.CodegenError`, so one
#: ``except`` catches both.
ExportError = cgen.CodegenError
