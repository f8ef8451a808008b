"""The error a user can act on: bad input, reported with exit status 2."""


class InputError(Exception):
    """Bad input: the message names the file, the key, the value and what was expected."""
