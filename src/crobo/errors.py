"""Errors a user can act on. The CLI prints their message without a traceback."""

import signal


class CroboError(Exception):
    """A bad input or state: the message says what was wrong, where, and what to do."""


class ConfigError(CroboError):
    """A config key that does not exist, a value of the wrong type, or an invalid combination."""


class CheckpointError(CroboError):
    """A file that is missing, corrupt, or not the kind of checkpoint that was expected."""


class DataError(CroboError):
    """Input data that cannot be read, or too much of it broken to continue."""


class RunStopped(CroboError):
    """A stop signal arrived; the run checkpointed its last step and can be resumed. The CLI
    exits with 128 + the signal's number, as a process killed by it would."""

    def __init__(self, message: str, signum: int | None) -> None:
        super().__init__(message)  # signum None: another rank was signalled (torchrun: SIGTERM)
        self.exit_code = 128 + (signal.SIGTERM if signum is None else signum)
