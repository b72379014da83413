"""The command lines of the paper's studies: one module per :mod:`gazelayer.evaluate` study, each
with ``register_cli(subparsers)`` adding its ``gazelayer evaluate <study>`` command, which turns
the options into the study's config dataclass and calls the study's function.

The studies themselves import nothing from :mod:`gazelayer.cli` (``tests/test_import_rules.py``):
they are functions of their configs, usable from Python without a parser.
"""
