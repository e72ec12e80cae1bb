"""One exception hierarchy for the whole stack.

The CLI turns any :class:`MecanumHilError` into a one-line message and exit code 2.
"""

ERROR_EXIT_STATUS = 2
"""The command's exit status for a :class:`MecanumHilError`."""
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143
"""The command's exit status when SIGINT (Ctrl-C) or SIGTERM ended it: 128 + the signal's
number, as a shell reports a process a signal ended."""


class MecanumHilError(Exception):
    """Base of every error the stack raises on purpose."""


class ReportedError(MecanumHilError):
    """A failure a process of the run has said in its own line already: the command ends with
    ERROR_EXIT_STATUS and does not say it again."""


class ConfigError(MecanumHilError):
    """A scenario or robot file is malformed; the message names the key path and value."""


class ModelError(MecanumHilError):
    """A system does not satisfy the assumptions of the paper (relative degree, Assumptions 1-2)."""


class ProtocolError(MecanumHilError):
    """A CAN frame does not match the DBC (unknown ID, wrong length, non-finite value).

    ``kind`` names the defect for counting: ``unknown_id``, ``wrong_length``, ``non_finite``,
    ``extended_id``, ``error_frame``, ``out_of_range``, ``unexpected_node``.
    """

    def __init__(self, message: str, kind: str = "invalid") -> None:
        super().__init__(message)
        self.kind = kind


class BusError(MecanumHilError):
    """The CAN interface failed under a node: it went down, vanished, or refuses every frame.

    The message names the interface (python-can's ``channel_info``) and the system's reason.
    """


class SafetyError(MecanumHilError):
    """The robot was stopped for safety: stale feedback, a drive error, a singular command."""


class SingularityError(SafetyError):
    """The decoupling matrix A_sigma(x) is singular (eq. Atilde): no bounded command exists."""


class StartupError(SafetyError):
    """The drives did not come up: missing heartbeats, or an axis refused closed-loop control."""


class InvalidSigmaError(MecanumHilError, ValueError):
    """sigma must be exactly 0 or 1: for 0 < sigma < 1, A_sigma is singular at some v1."""


class CampaignError(MecanumHilError):
    """A campaign cannot start: its cluster is unreachable or its options contradict."""
