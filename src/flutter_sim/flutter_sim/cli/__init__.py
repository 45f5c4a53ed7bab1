"""Subcommands of ``scripts/flutter`` that need only the simulation layer."""
