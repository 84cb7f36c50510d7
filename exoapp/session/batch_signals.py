"""Signals of a headless batch (:mod:`exoapp.session.batch`): which ones stop it, and how
the batch process defers them while its process pool starts."""

from __future__ import annotations

import signal

__all__ = ["STOP_SIGNALS", "BatchTerminated", "signals_deferred", "stop_signals_as_interrupt"]


class BatchTerminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP reached the batch process: handled as a Ctrl-C (``signum``)."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"signal {signum}")
        self.signum = signum


#: signals the batch process stops on as on Ctrl-C (the sessions stop, vent, keep data)
STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGTERM", "SIGHUP") if hasattr(signal, n))


class signals_deferred:
    """SIGINT, SIGTERM and SIGHUP during the block are only noted (the main thread's
    handlers; elsewhere the block changes nothing) and raised at its end: a SIGINT as
    KeyboardInterrupt, the others as :class:`BatchTerminated`."""

    def __init__(self) -> None:
        self._old: dict = {}
        self.seen: int | None = None

    def __enter__(self):
        try:
            for sig in (signal.SIGINT, *STOP_SIGNALS):
                self._old[sig] = signal.signal(sig, self._note)
        except ValueError:      # not the main thread
            pass
        return self

    def _note(self, signum, frame) -> None:
        if self.seen is None:
            self.seen = signum

    def __exit__(self, *exc):
        for sig, h in self._old.items():
            signal.signal(sig, h)
        if self._old and self.seen is not None and exc[0] is None:
            if self.seen == signal.SIGINT:
                raise KeyboardInterrupt
            raise BatchTerminated(self.seen)
        return False


class stop_signals_as_interrupt:
    """For the batch: SIGTERM/SIGHUP to this process raise :class:`BatchTerminated`, so
    they stop the sessions as a Ctrl-C does (they killed the parent and left the workers
    running unsupervised; main thread only)."""

    def __enter__(self):
        self._old = {}
        try:
            for sig in STOP_SIGNALS:
                self._old[sig] = signal.signal(sig, self._raise)
        except ValueError:
            pass
        return self

    @staticmethod
    def _raise(signum, frame) -> None:
        raise BatchTerminated(signum)

    def __exit__(self, *exc):
        for sig, h in self._old.items():
            signal.signal(sig, h)
        return False
