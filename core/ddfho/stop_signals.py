"""Stopping a long loop cleanly on SIGTERM or Ctrl-C (SIGINT).

A training loop asks :class:`StopRequest` after each step whether to stop; the first
signal only sets the request (the loop then writes its checkpoint and returns), a
second one raises ``KeyboardInterrupt`` at once.  Handlers are installed only in the
main thread (Python allows no other) and the previous ones are restored on exit.
"""

from __future__ import annotations

import logging
import signal
import threading

log = logging.getLogger("ddfho.stop")

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


class StopRequest:
    """Context manager: ``signal`` is None until SIGTERM/SIGINT arrives, then its name.

    Args:
        message: what the loop does on the first signal, for the log line.
        enabled: False leaves the handlers alone (e.g. in a distributed run, whose ranks
            could stop at different steps and hang).
    """

    def __init__(self, message: str = "stopping after this step", enabled: bool = True):
        self.message, self.enabled = message, enabled
        self.signal: str | None = None
        self.handled = False  # whether the handlers are installed
        self._previous: dict = {}

    def __enter__(self) -> "StopRequest":
        self.signal, self.handled = None, False
        if self.enabled and threading.current_thread() is threading.main_thread():
            self._previous = {sig: signal.signal(sig, self._ask_to_stop) for sig in STOP_SIGNALS}
            self.handled = True
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}

    def _ask_to_stop(self, signum, _frame) -> None:
        if self.signal is not None:  # a second signal: stop now
            raise KeyboardInterrupt
        self.signal = signal.Signals(signum).name
        log.warning("%s: %s (send it again to stop at once)", self.signal, self.message)


def ignore_stop_signals(_worker_id: int = 0) -> None:
    """For worker processes (a DataLoader's ``worker_init_fn``): ignore SIGTERM/SIGINT.

    A signal sent to the whole process group (Ctrl-C, ``pkill -f``, a service manager)
    must not kill the workers under the loop, which stops after its step and ends them
    itself (they also exit when it dies)."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
