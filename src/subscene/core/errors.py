"""Errors that reach the user: each says what is wrong (file, frame, key) and what to do."""


class SubsceneError(RuntimeError):
    """A problem with the user's input or configuration; the CLI prints it without a traceback."""


class InputError(SubsceneError):
    """Missing, unreadable or malformed input file."""


class ConfigError(SubsceneError):
    """Bad option or configuration key."""
