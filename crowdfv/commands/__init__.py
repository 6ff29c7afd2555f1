"""Subcommands of the ``crowdfv`` command line: one module each, with ``add_parser`` and ``main``."""
