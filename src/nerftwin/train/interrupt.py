"""Ctrl-C during training: finish the step in flight, then stop, so the checkpoint written on the
way out is a consistent state (never weights half-updated by an interrupted optimiser step)."""

from __future__ import annotations

import signal
import threading
from types import FrameType


class DeferredInterrupt:
    """Defers SIGINT while installed: the first Ctrl-C sets ``requested``; a second one raises
    ``KeyboardInterrupt`` at once (``forced``), for a user who does not want to wait.

    Installed only in the main thread (where Python delivers signals); elsewhere it does nothing
    and a KeyboardInterrupt arrives as usual.
    """

    def __init__(self) -> None:
        self.count = 0
        self._previous: object = None
        self._installed = False

    @property
    def requested(self) -> bool:
        """True once Ctrl-C was pressed."""
        return self.count > 0

    @property
    def forced(self) -> bool:
        """True when a second Ctrl-C interrupted a step (the in-memory state may be inconsistent)."""
        return self.count > 1

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.count += 1
        if self.count > 1:
            raise KeyboardInterrupt

    def install(self) -> "DeferredInterrupt":
        """Start deferring SIGINT (no-op outside the main thread)."""
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
            self._installed = True
        return self

    def restore(self) -> None:
        """Put the previous SIGINT handler back."""
        if self._installed:
            signal.signal(signal.SIGINT, self._previous)  # type: ignore[arg-type]
            self._installed = False
