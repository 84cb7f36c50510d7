"""The session recorder: round trip, crash safety (SIGKILL), disk full/slow, O(1) append."""

import errno
import json
import os
import random
import signal
import struct
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from exoapp.errors import InputError
from exoapp.session import recorder as recmod
from exoapp.session.codes import State
from exoapp.session.recorder import (BASE_COLUMNS, TIMING_COLUMNS, Recorder, read_session,
                                     session_columns)

MUSCLES = ["rectus_femoris", "vasti"]


def _cols():
    return session_columns(MUSCLES, ["rectus_femoris"])


def _row(i, n):
    """Row i: [i, then a deterministic function of (i, column)]."""
    return [float(i)] + [i * 0.5 + j for j in range(1, n)]


def _expected(n_rows, n_cols):
    i = np.arange(n_rows, dtype=float)[:, None]
    j = np.arange(n_cols, dtype=float)[None, :]
    out = i * 0.5 + j
    out[:, 0] = i[:, 0]
    return out


def _wait(cond, timeout=5.0):
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            return False
        time.sleep(0.005)
    return True


def test_columns_canonical_order():
    cols = _cols()
    assert cols[:len(BASE_COLUMNS)] == list(BASE_COLUMNS)
    assert cols[len(BASE_COLUMNS):len(BASE_COLUMNS) + 5] == [
        "f_pred_rectus_femoris", "f_pred_vasti", "f_true_rectus_femoris", "f_true_vasti",
        "true_knee_angle_rad"]
    assert "emg_raw_rectus_femoris_V" in cols and "emg_env_rectus_femoris" in cols
    assert cols[-4:] == list(TIMING_COLUMNS)
    assert len(set(cols)) == len(cols)


def test_round_trip(tmp_path):
    cols = _cols()
    d = tmp_path / "s"
    man = {"protocol": {"name": "table4"}, "sets": [{"index": 1, "profile": "c200",
                                                     "mode": "direct"}],
           "model_hash": "abc", "calibration": {"stiction_N": np.float64(12.5)}}
    rec = Recorder(d, cols, man, block_rows=64)
    m0 = json.loads((d / "manifest.json").read_text())
    assert m0["outcome"] == "running" and m0["ended_cleanly"] is False
    assert m0["columns"] == cols and m0["protocol"] == {"name": "table4"}
    assert set(m0["versions"]) >= {"exoapp", "numpy", "scipy", "python"}
    assert "started_at" in m0 and m0["calibration"]["stiction_N"] == 12.5
    n = 1000
    for i in range(n):
        row = _row(i, len(cols))
        rec.append(np.array(row) if i % 2 else tuple(row))   # arrays and sequences
        if i == 10:
            rec.event("transition", 0.01, source="IDLE", dest=State.TRACK)
    rec.update_manifest(calibration={"stiction_N": 13.0})
    assert rec.alarm is None
    final = rec.close("completed", faults=[])
    assert final["ended_cleanly"] is True and final["outcome"] == "completed"
    assert rec.close("again") == final            # idempotent
    s = read_session(d)
    assert s.complete and s.truncated_bytes == 0 and s.missing_rows == 0
    assert list(s.columns) == cols and s.data.shape == (n, len(cols))
    np.testing.assert_array_equal(s.data, _expected(n, len(cols)))
    np.testing.assert_array_equal(s.column("t_s"), np.arange(n))
    assert s.manifest["calibration"] == {"stiction_N": 13.0}
    assert s.manifest["rows_appended"] == n == s.manifest["rows_written"]
    assert "ended_at" in s.manifest and s.manifest["data_complete"] is True
    assert s.events == [{"t_s": 0.01, "kind": "transition", "source": "IDLE",
                         "dest": "TRACK"}]
    assert s.names_with_prefix("f_pred_") == MUSCLES
    with pytest.raises(InputError, match="no column 'nope'"):
        s.column("nope")
    with pytest.raises(InputError, match="already holds a recording"):
        Recorder(d, cols, {})


def test_bad_rows_never_raise(tmp_path):
    rec = Recorder(tmp_path / "s", ["a", "b", "c"], {})
    rec.append([1, 2])                  # too short
    rec.append([1, None, "x", 4])       # non-numbers, too long
    rec.append((1.0, 2.0, 3.0))
    rec.close()
    s = read_session(tmp_path / "s")
    np.testing.assert_array_equal(s.data, [[1, 2, np.nan], [1, np.nan, np.nan], [1, 2, 3]])
    assert s.manifest["bad_rows"] == 2
    assert any(e["kind"] == "recorder_bad_row" for e in s.events)


def test_torn_and_corrupt_tail_is_ignored(tmp_path):
    d = tmp_path / "s"
    rec = Recorder(d, ["a", "b"], {}, block_rows=10, flush_interval_s=10.0)  # frame/block
    for i in range(35):
        rec.append((i, -i))
        if i % 10 == 9:
            assert _wait(lambda: rec.rows_written == i + 1)  # one frame per block
    rec.close()
    p = d / "samples.bin"
    full = p.read_bytes()
    p.write_bytes(full[:-7])                          # torn last frame
    s = read_session(d)
    assert len(s) == 30 and s.truncated_bytes > 0 and not s.complete
    np.testing.assert_array_equal(s.column("a"), np.arange(30))
    bad = bytearray(full)
    bad[-3] ^= 0xFF                                   # CRC mismatch in the last frame
    p.write_bytes(bytes(bad))
    assert len(read_session(d)) == 30
    with open(d / "events.jsonl", "ab") as f:
        f.write(b'{"t_s": 1, "kind": "x"')            # torn event line
    assert read_session(d).events == []


def test_append_is_cheap(tmp_path):
    cols = _cols()
    # a burst with no sleeps starves the writer of the GIL (a real loop sleeps between
    # ticks): room for the whole burst, so this measures the cost of append() only
    rec = Recorder(tmp_path / "s", cols, {}, max_pending_chunks=1000)
    row = tuple(float(i) for i in range(len(cols)))
    t0 = time.perf_counter()
    for _ in range(100_000):
        rec.append(row)
    dt = time.perf_counter() - t0
    rec.close()
    assert dt < 0.8, f"100k appends took {dt:.2f} s"
    assert len(read_session(tmp_path / "s")) == 100_000


_CHILD = textwrap.dedent("""
    import mmap, struct, sys, time
    from exoapp.session.recorder import Recorder
    d, prog, ncol = sys.argv[1], sys.argv[2], int(sys.argv[3])
    f = open(prog, "r+b"); mm = mmap.mmap(f.fileno(), 24)
    rec = Recorder(d, [f"c{j}" for j in range(ncol)], {"who": "child"},
                   flush_interval_s=0.1, block_rows=64)
    print("ready", flush=True)
    i = 0
    nxt = time.perf_counter()
    while True:
        t = time.time()
        row = [float(i)] + [i * 0.5 + j for j in range(1, ncol)]
        row[1] = t
        rec.append(row)
        if i == 0:
            mm[16:24] = struct.pack("<d", t)
        mm[:16] = struct.pack("<qd", i, t)        # progress, survives SIGKILL
        if i % 97 == 0:
            rec.event("tick", t, i=i)
        i += 1
        nxt += 0.0005
        while time.perf_counter() < nxt:
            time.sleep(0.0002)
""")


@pytest.mark.parametrize("trial", range(8))
def test_sigkill_leaves_a_readable_prefix(tmp_path, trial):
    ncol = 12
    rng = random.Random(1000 + trial)
    prog = tmp_path / "progress"
    prog.write_bytes(struct.pack("<qdd", -1, 0.0, 0.0))
    d = tmp_path / "session"
    p = subprocess.Popen([sys.executable, "-c", _CHILD, str(d), str(prog), str(ncol)],
                         stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        time.sleep(0.0 if trial == 0 else rng.uniform(0.02, 1.0))
        os.kill(p.pid, signal.SIGKILL)
        p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == -signal.SIGKILL
    with open(prog, "rb") as f:
        last_i, last_t, t_first = struct.unpack("<qdd", f.read(24))
    s = read_session(d)
    assert s.manifest["ended_cleanly"] is False and s.manifest["outcome"] == "running"
    assert s.manifest["who"] == "child" and not s.complete
    n = len(s)
    assert n <= last_i + 1
    exp = _expected(n, ncol)
    np.testing.assert_array_equal(s.data[:, 0], exp[:, 0])        # exactly a prefix
    np.testing.assert_array_equal(s.data[:, 2:], exp[:, 2:])
    if last_i >= 0:
        # at most about one flush interval (0.1 s) of rows lost
        lost_s = last_t - (s.data[-1, 1] if n else t_first)
        assert lost_s <= 0.1, f"lost {lost_s:.3f} s ({last_i + 1 - n} rows)"
    ticks = [e["i"] for e in s.events]
    assert ticks == list(range(0, 97 * len(ticks), 97))       # readable, in order


def _raise_after(budget_bytes):
    """A fake os.write: the disk fills after ``budget_bytes`` (partial last write)."""
    left = [budget_bytes]

    def write(fd, data):
        if left[0] <= 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        k = min(len(data), left[0])
        left[0] -= k
        return os.write(fd, bytes(data[:k]))
    return write


def test_disk_full_sets_alarm_and_never_raises(tmp_path, monkeypatch):
    d = tmp_path / "s"
    rec = Recorder(d, ["a", "b"], {}, flush_interval_s=0.04, block_rows=16)
    monkeypatch.setattr(recmod, "_os_write", _raise_after(3000))
    worst = 0.0
    i = 0
    t_end = time.monotonic() + 5
    while rec.alarm is None and time.monotonic() < t_end:
        t0 = time.perf_counter()
        rec.append((i, 2 * i))
        worst = max(worst, time.perf_counter() - t0)
        i += 1
        time.sleep(0.0005)
    assert rec.alarm is not None and "ENOSPC" in rec.alarm
    for _ in range(5000):              # the loop goes on appending until it stops
        rec.append((i, 2 * i))
        i += 1
    assert worst < 0.05
    m = rec.close("aborted", faults=[rec.alarm])
    assert m["ended_cleanly"] is True and m["data_complete"] is False
    assert m["outcome"] == "aborted" and "ENOSPC" in m["faults"][0]
    s = read_session(d)
    assert not s.complete and 0 < len(s) < i
    np.testing.assert_array_equal(s.column("a"), np.arange(len(s)))   # a prefix
    np.testing.assert_array_equal(s.column("b"), 2 * np.arange(len(s)))


def test_slow_disk_alarms_instead_of_stalling(tmp_path, monkeypatch):
    d = tmp_path / "s"
    rec = Recorder(d, ["a"], {}, flush_interval_s=0.04, stall_timeout_s=0.2, block_rows=8,
                   max_pending_chunks=3)

    def hung_write(fd, data):
        time.sleep(1.0)
        return os.write(fd, data)
    monkeypatch.setattr(recmod, "_os_write", hung_write)
    t0 = time.monotonic()
    worst, i = 0.0, 0
    while rec.alarm is None and time.monotonic() - t0 < 3:
        ts = time.perf_counter()
        rec.append((i,))
        worst = max(worst, time.perf_counter() - ts)
        i += 1
        time.sleep(0.001)
    assert rec.alarm is not None and time.monotonic() - t0 < 0.9
    assert "has not returned" in rec.alarm or "behind" in rec.alarm
    assert worst < 0.05
    for _ in range(2000):              # far behind: rows beyond 4 x 3 blocks are dropped
        rec.append((i,))
        i += 1
    assert rec.pending_chunks <= 12 and rec.dropped_rows > 0
    m = rec.close("aborted")
    assert m["dropped_rows"] > 0 and m["data_complete"] is False
    s = read_session(d)
    a = s.column("a")
    assert np.all(np.diff(a) > 0) and s.missing_rows == i - len(s)
    np.testing.assert_array_equal(a[:16], np.arange(min(16, len(a))))


def test_lockstep_waits_for_a_slow_writer_instead_of_alarming(tmp_path, monkeypatch):
    rec = Recorder(tmp_path / "s", ["a"], {}, block_rows=4, max_pending_chunks=2,
                   stall_timeout_s=30, wait_when_behind=True)

    def slow_write(fd, data):
        time.sleep(0.02)
        return os.write(fd, data)
    monkeypatch.setattr(recmod, "_os_write", slow_write)
    time.sleep(0.05)
    t0 = time.monotonic()
    for i in range(80):
        rec.append((i,))
        assert rec.alarm is None
    assert time.monotonic() - t0 > 0.05          # the appends waited for the writer
    rec.close()
    assert list(read_session(tmp_path / "s").column("a")) == list(range(80))


def test_writer_behind_alarm(tmp_path, monkeypatch):
    rec = Recorder(tmp_path / "s", ["a"], {}, block_rows=4, max_pending_chunks=2,
                   stall_timeout_s=30)

    def slow_write(fd, data):
        time.sleep(0.3)
        return os.write(fd, data)
    monkeypatch.setattr(recmod, "_os_write", slow_write)
    time.sleep(0.05)
    for i in range(40):
        rec.append((i,))
    assert rec.alarm is not None and "behind" in rec.alarm
    rec.close()


def test_the_manifest_is_replaced_atomically_and_its_directory_synced(tmp_path, monkeypatch):
    """After os.replace the directory is fsynced: otherwise a power loss can lose the new
    name (the manifest, or the samples file)."""
    import os as _os

    from exoapp.session import manifest

    synced = []
    real = _os.fsync

    def fsync(fd):
        import stat
        if stat.S_ISDIR(_os.fstat(fd).st_mode):
            synced.append(fd)
        return real(fd)
    monkeypatch.setattr(manifest.os, "fsync", fsync)
    manifest.write_json_atomic(tmp_path / "m.json", {"a": 1})
    assert synced and (tmp_path / "m.json").read_text().startswith("{")
    assert [f.name for f in tmp_path.iterdir()] == ["m.json"]     # no temp file left


def test_a_writer_stuck_in_a_manifest_write_cannot_replace_the_final_one(tmp_path,
                                                                         monkeypatch):
    """close() with the writer stuck on the disk in a manifest write: when that write
    finally went through it replaced the final manifest with a stale 'running' one (the
    report then read the session as killed)."""
    import json
    import threading

    from exoapp.session import recorder as R

    real, gate, entered = R.write_json_atomic, threading.Event(), threading.Event()

    def slow(path, obj):
        if threading.current_thread().name == "exoapp-recorder" and not gate.is_set():
            obj = json.loads(json.dumps(obj))   # serialized, then stuck in the fsync
            entered.set()
            gate.wait(10)           # the disk hangs, then comes back
        real(path, obj)
    monkeypatch.setattr(R, "write_json_atomic", slow)
    rec = Recorder(tmp_path / "s", ["a"], {})
    rec.append((1.0,))
    rec.update_manifest(note="an update the writer writes")
    assert entered.wait(5)
    m = rec.close("completed", timeout_s=0.3)
    assert m["outcome"] == "completed"
    gate.set()                                  # the stuck write now goes through
    rec._thread.join(5)
    assert not rec._thread.is_alive()
    on_disk = json.loads((tmp_path / "s" / "manifest.json").read_text())
    assert on_disk["outcome"] == "completed" and on_disk["ended_cleanly"] is True
