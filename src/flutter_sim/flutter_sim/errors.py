"""Errors that reach the user as one line and exit status 2."""


class InputError(Exception):
    """Bad user input (parameter file, CLI argument, message, bag file).

    The message is a single line that names what is wrong, e.g.
    ``"params.yaml: structure.mu must be positive, got -3"``. The CLI prints it as
    ``flutter <command>: error: <message>`` and exits with status 2, without a traceback.
    """
