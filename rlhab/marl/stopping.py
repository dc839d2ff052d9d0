"""Stopping a training cleanly on Ctrl-C, so its last checkpoint is written from a consistent state."""

from __future__ import annotations

import signal
import threading


class StopFlag:
    """Ctrl-C (SIGINT) during training asks the loop to stop at the end of the iteration, so a
    checkpoint can be written from a consistent state; a second Ctrl-C interrupts at once."""

    def __init__(self):
        self.set = False
        self._previous = None

    def __enter__(self) -> "StopFlag":
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.getsignal(signal.SIGINT)
            signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        if self.set:
            raise KeyboardInterrupt
        self.set = True

    def __exit__(self, *exc) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
