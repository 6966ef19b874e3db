"""Stopping a training cleanly: SIGINT (Ctrl-C) and SIGTERM (a job scheduler's stop, ``kill``)
request a stop, and the loop honours it at its next safe point, where it saves the checkpoint.

A handler that raised instead could land anywhere: inside tensordict's ``to_module`` (the loss's
target network, the collector's weight sync), which turns a ``KeyboardInterrupt`` or ``SystemExit``
into a ``RuntimeError``, or half way through an optimiser step. So the handler only sets a flag; a
second stop ends the run at once, keeping the last checkpoint saved.
"""

from __future__ import annotations

import os
import signal
import threading
from types import FrameType, TracebackType

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""The signals that request a stop."""


class StopRequests:
    """While open (``with StopRequests() as stop:``), SIGINT and SIGTERM set `signum` instead
    of raising; the handlers before are restored on the way out. Outside the main thread (where
    Python takes no signal handler) it only ever reports no stop."""

    def __init__(self) -> None:
        self.signum: int | None = None
        """The first stop signal received (``None``: none yet)."""
        self.forced = False
        """Whether a second stop ended the run at once (raising ``KeyboardInterrupt`` where it landed)."""
        self._previous: dict[int, object] = {}

    @property
    def requested(self) -> bool:
        """Whether a stop was requested."""
        return self.signum is not None

    def __enter__(self) -> StopRequests:
        if threading.current_thread() is threading.main_thread():
            self._previous = {number: signal.signal(number, self._handle) for number in STOP_SIGNALS}
        return self

    def __exit__(self, kind: type | None, error: BaseException | None, trace: TracebackType | None) -> None:
        for number, handler in self._previous.items():
            signal.signal(number, handler)
        self._previous = {}

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        if self.signum is not None:  # a second stop: at once
            self.forced = True
            raise KeyboardInterrupt
        self.signum = signum
        # os.write, not print: a handler that printed while the program was printing would raise
        os.write(
            2, b"\nstopping: the checkpoint is saved at the next safe point (stop again to end at once)\n"
        )

    def raise_stop(self) -> None:
        """End the program as the stop signal does by default: ``KeyboardInterrupt`` for SIGINT,
        ``SystemExit(128 + signum)`` (a terminated process's exit status) for SIGTERM."""
        if self.signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise SystemExit(128 + (self.signum or signal.SIGTERM))
