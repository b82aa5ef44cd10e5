"""The one exception type for user errors: the CLI prints its message and exits non-zero."""


class UserError(Exception):
    """Bad input from the user (an option, a file, an expert); the message says which and why."""
