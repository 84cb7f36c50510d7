"""The batch's progress display: one rich progress bar per virtual subject, fed by the
workers' progress messages ``(subject, set index, sets, repetition, repetitions, state,
session time)`` (:mod:`exoapp.session.batch` puts them on a queue, best effort)."""

from __future__ import annotations

import queue
from typing import Any

__all__ = ["ProgressBars", "drain_progress"]


def drain_progress(q, bars: "ProgressBars") -> None:
    """Every progress message waiting in the workers' queue ``q`` to ``bars`` (never
    blocks; a closed queue ends it)."""
    while True:
        try:
            msg = q.get_nowait()
        except (queue.Empty, OSError, EOFError):
            return
        bars.update(*msg)


class ProgressBars:
    """One rich progress bar per subject (repetitions done over the protocol's total)."""

    def __init__(self, names: list[str], protocol, enabled: bool):
        self.enabled = enabled
        self.total = protocol.total_repetitions
        self.reps = [s.repetitions for s in protocol.sets]
        self.names = list(names)
        self.progress = None
        self.tasks: dict[str, Any] = {}

    def __enter__(self):
        if not self.enabled:
            return self
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        self.progress = Progress(TextColumn("{task.fields[name]}"), BarColumn(),
                                 TextColumn("{task.description}"), TimeElapsedColumn(),
                                 transient=False)
        self.progress.__enter__()
        for n in self.names:
            self.tasks[n] = self.progress.add_task("waiting", total=self.total, name=n)
        return self

    def __exit__(self, *exc):
        if self.progress is not None:
            self.progress.__exit__(*exc)
        return False

    def update(self, name, set_index, n_sets, rep, reps, state, t_s) -> None:
        if self.progress is None or name not in self.tasks:
            return
        done = sum(self.reps[:set_index]) + min(rep, reps)
        self.progress.update(self.tasks[name], completed=done,
                             description=f"set {set_index + 1}/{n_sets} "
                                         f"rep {min(rep + 1, reps)}/{reps} "
                                         f"{state.lower():<18s} t={t_s:6.1f} s")
