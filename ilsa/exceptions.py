"""One exception tree for the whole project.

Every message names the bad value and what is allowed, so the CLI can print it as one line.
"""


class IlsaError(Exception):
    """Base class of every error this project raises on purpose."""


class UnknownNameError(IlsaError, KeyError):
    """A name (task, condition, variant, operator, config) that no registry holds."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class ConfigError(IlsaError, ValueError):
    """A configuration or protocol value that is out of range or of the wrong type."""


class DataError(IlsaError):
    """A data file (trajectories, checkpoint, log) that is missing, damaged or inconsistent."""


class RobotError(IlsaError):
    """The robot backend cannot do what was asked (unreachable pose, no device)."""


class OperatorError(IlsaError):
    """An operator cannot be used (no gamepad present, no terminal)."""


class StudyError(IlsaError):
    """A study-management rule was broken (double enrolment, unknown participant, bad resume)."""


class TerminalHungUp(KeyboardInterrupt):
    """The operator's terminal went away in a trial (its input reads EOF or fails: a dropped ssh
    connection, a closed window). A KeyboardInterrupt, so a session stops on it as on Ctrl-C or
    SIGHUP: the trial in flight is kept as an aborted attempt and `--resume` reruns it."""
