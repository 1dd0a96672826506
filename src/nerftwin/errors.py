"""Exceptions raised by nerftwin's library code.

Library code raises these with a message that says what went wrong and what to do; only
``nerftwin.cli`` turns them into a one-line error and a non-zero exit code.
"""


class NerftwinError(Exception):
    """Base class of every error nerftwin raises on purpose."""


class InputError(NerftwinError):
    """A user-supplied path, option or value is missing, malformed or out of range."""


class FormatError(InputError):
    """A file exists but its contents do not follow the expected format."""


class UnsafePathError(InputError):
    """A path inside a data file escapes the folder it must stay in."""


class PoseError(NerftwinError):
    """Camera poses are missing, degenerate or could not be estimated."""


class PoseVerificationError(PoseError):
    """A reconstruction did not pass its verification (a fold, cameras behind their points, ...).

    Attributes:
        lines: one line per failed check, naming the flagged frames (the CLI prints them).
    """

    def __init__(self, message: str, lines: list[str] | None = None) -> None:
        super().__init__(message)
        self.lines = list(lines or [])


class DatasetError(NerftwinError):
    """A data set is inconsistent (missing images, mismatched sizes, empty split, ...)."""


class CheckpointError(NerftwinError):
    """A checkpoint is missing, corrupt or from an incompatible version."""


class OutputError(NerftwinError):
    """An output could not be written (disk full, no permission, read-only folder); nothing partial is left."""


class NotAvailableError(NerftwinError):
    """A pipeline stage that is not built yet, or an optional dependency that is not installed."""


class NerftwinWarning(UserWarning):
    """Something was done differently from what was asked (a fallback, a downsampling); the CLI shows it as one line."""
