"""Dispatcher of ``scripts/flutter``: parses the subcommand, runs it, maps errors to exit 2."""
import argparse
import importlib
import sys

from flutter_sim.errors import InputError

# name -> module; each module has HELP, add_arguments(parser), run(args) -> int.
SUBCOMMANDS = {
    "doctor": "flutter_controller.cli.doctor",
    "smoke": "flutter_controller.cli.smoke",
    "analyze": "flutter_sim.cli.analyze",
    "report": "flutter_controller.cli.report",
    "design": "flutter_controller.cli.design",
    "simulate": "flutter_controller.cli.simulate",
    "launch": "flutter_controller.cli.launch",
    "scenarios": "flutter_controller.cli.scenarios",
    "bag": "flutter_sim.cli.bag",
}


class OneLineErrorParser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line on stderr and exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _available_subcommands():
    """Subcommand modules that exist in this checkout, imported lazily."""
    found = {}
    for name, module_name in SUBCOMMANDS.items():
        try:
            found[name] = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            # Only a missing subcommand module is skipped; a missing dependency inside an
            # existing module is a real error and must surface.
            if exc.name != module_name:
                raise
    return found


def build_parser(modules):
    parser = OneLineErrorParser(
        prog="flutter",
        description="Active flutter suppression of a wing section with plain or morphing "
        "trailing-edge flaps: analysis, controller design, ROS 2 loop, bag tools.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineErrorParser)
    sub.required = True
    for name, module in modules.items():
        sub_parser = sub.add_parser(name, help=module.HELP, description=module.HELP)
        sub_parser.prog = f"flutter {name}"
        module.add_arguments(sub_parser)
        sub_parser.set_defaults(_run=module.run)
    return parser


def main(argv=None):
    modules = _available_subcommands()
    parser = build_parser(modules)
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except InputError as exc:
        print(f"flutter {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
