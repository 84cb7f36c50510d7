"""Signals of a headless batch (:mod:`exoapp.session.batch`): which ones stop it, and how
the batch process defers them while its process pool and helper processes start."""

from __future__ import annotations

import signal
import threading

__all__ = ["STOP_SIGNALS", "BatchTerminated", "signals_deferred", "signals_held",
           "stop_signals_as_interrupt"]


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
    running unsupervised; main thread only). SIGINT raises KeyboardInterrupt even if this
    process started with it ignored (a shell's background job), as in the control loop and
    the workers (a SIGINT to the group stopped the sessions while the batch ignored it: it
    listed them as incomplete, exit 4, instead of 'interrupted', 130)."""

    def __enter__(self):
        self._old = {}
        try:
            self._old[signal.SIGINT] = signal.signal(signal.SIGINT, signal.default_int_handler)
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


class signals_held:
    """During the block ``sigs`` are ignored, so a process started meanwhile begins with
    them ignored (a Python child keeps SIG_IGN across exec, not a handler), and blocked in
    this thread, so one that arrives stays pending (an ignored, unblocked signal is
    discarded); at the end the handlers are back first, then a pending signal reaches
    them. Main thread only (elsewhere the block changes nothing). A thread of this process
    that does not block them could still take one, and it is lost."""

    def __init__(self, sigs) -> None:
        self.sigs = tuple(sigs)
        self._old: dict = {}
        self._masked = False

    def __enter__(self):
        if threading.current_thread() is not threading.main_thread():
            return self
        try:
            if hasattr(signal, "pthread_sigmask"):
                # blocked before ignored: nothing arriving in between is discarded
                signal.pthread_sigmask(signal.SIG_BLOCK, self.sigs)
                self._masked = True
            for sig in self.sigs:
                self._old[sig] = signal.signal(sig, signal.SIG_IGN)
        except BaseException:   # a signal raised by a handler while this set up
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc):
        try:
            for sig, h in self._old.items():
                signal.signal(sig, h)
        finally:
            self._old = {}
            if self._masked:
                self._masked = False
                signal.pthread_sigmask(signal.SIG_UNBLOCK, self.sigs)
        return False
