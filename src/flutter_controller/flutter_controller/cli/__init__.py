"""The project's command-line interface, ``scripts/flutter SUBCOMMAND``.

Every subcommand is a module exposing ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``; :data:`SUBCOMMANDS` maps names to modules, imported lazily so that
``--help`` and ``doctor`` work even where the workspace is not built.
"""
