"""Errors a user can act on. The CLI prints their message without a traceback."""


class CroboError(Exception):
    """A bad input or state: the message says what was wrong, where, and what to do."""


class ConfigError(CroboError):
    """A config key that does not exist, a value of the wrong type, or an invalid combination."""


class CheckpointError(CroboError):
    """A file that is missing, corrupt, or not the kind of checkpoint that was expected."""


class DataError(CroboError):
    """Input data that cannot be read, or too much of it broken to continue."""
