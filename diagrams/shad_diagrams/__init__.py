"""The SHAD paper's diagrams, studies and the ``shad-blocks`` command line."""
