"""The lock-free flags a session process reads every tick (exoapp.session.flags).

``multiprocessing.Event`` leaked its lock when a raising signal handler landed inside
``is_set()``: then every later ``set()`` and ``is_set()`` waited forever (a batch hung on
a SIGHUP to its group; in a harness like the one below, 4 of 5 trials hung)."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
import time

from exoapp.session.flags import SharedFlag, SharedText


def _reader(flag: SharedFlag, ready: SharedFlag) -> None:
    flags_py = SharedFlag.is_set.__code__.co_filename

    def raise_(signum, frame):
        # raise where it matters, inside the flag's code; elsewhere (this harness's own
        # ``except``/``continue``) a raise would end the reader, not test the flag
        if frame is not None and frame.f_code.co_filename == flags_py:
            raise KeyboardInterrupt
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGUSR1})
    signal.signal(signal.SIGUSR1, raise_)
    ready.set()
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGUSR1})
    while True:
        try:
            while True:
                if flag.is_set():
                    os._exit(0)
        except KeyboardInterrupt:       # as the loop's and a worker's handlers raise
            continue


def test_a_flag_survives_raising_signals_in_its_reader():
    ctx = mp.get_context("spawn")
    for _ in range(3):
        flag, ready = SharedFlag(ctx), SharedFlag(ctx)
        p = ctx.Process(target=_reader, args=(flag, ready), daemon=True)
        p.start()
        try:
            t0 = time.monotonic()
            while not ready.is_set():
                assert time.monotonic() - t0 < 30 and p.is_alive()
                time.sleep(0.01)
            for _ in range(300):
                os.kill(p.pid, signal.SIGUSR1)
                time.sleep(0.0005)
            setter = threading.Thread(target=flag.set, daemon=True)
            setter.start()
            setter.join(3.0)
            assert not setter.is_alive(), "set() blocked"
            p.join(5.0)
            assert p.exitcode == 0, "the reader never saw the flag"
        finally:
            if p.is_alive():
                p.kill()


def test_flag_and_text_semantics():
    ctx = mp.get_context("spawn")
    f = SharedFlag(ctx)
    assert not f.is_set()
    f.set()
    assert f.is_set()
    f.clear()
    assert not f.is_set()
    t = SharedText(ctx, size=8)
    assert t.value == b""
    t.put("SIGTERM to the console")              # cut to size - 1 bytes
    assert t.value == b"SIGTERM"
    t.put("another")                             # the first reason stands
    assert t.value == b"SIGTERM"
    # a reader that sees the checksum before the whole text (another CPU's store order)
    # takes no reason yet, rather than a torn one
    t._text.value = b"SIG"
    assert t.value == b""
    t._text.value = b"SIGTERM"
    assert t.value == b"SIGTERM"
