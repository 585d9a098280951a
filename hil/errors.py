"""The one marker for errors caused by the user's input (printed as one line, exit 2)."""


class UserError(Exception):
    """Bad input: a scenario, a key file, a recording, a command. Never a traceback."""
