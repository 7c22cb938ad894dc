"""The base of every error a user can fix from its message alone (bad input, bad file, bad option).

The CLI prints these as one line and exits non-zero; anything else is a bug and keeps its
traceback.
"""


class UserError(ValueError):
    """Bad input: the message names what is wrong and what is allowed."""
