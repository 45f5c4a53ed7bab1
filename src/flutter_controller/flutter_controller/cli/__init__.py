"""The project's command-line interface, ``scripts/flutter SUBCOMMAND``.

Every subcommand is a module exposing ``add_arguments(parser)`` and ``run(args) -> int``;
:data:`flutter_controller.cli.main.SUBCOMMANDS` maps names to modules and one-line helps, and
only the chosen module is imported.
"""
