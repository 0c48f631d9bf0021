"""The command line's front ends: each parses its arguments, looks its diagram up in
:mod:`shad_diagrams.registry` and calls the public functions of the package doing the work
(``shad_fmi`` exports, ``shad_hw`` runs live, ``shad_station`` serves the display and the study).
"""
