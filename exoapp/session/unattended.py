"""Ending a session whose front end went away.

A session run from the operator's console (:mod:`exoapp.tui.link`) or a headless batch
(:mod:`exoapp.session.batch`) runs in a child process; when its parent is killed (SIGKILL:
nothing runs there to stop it), nobody can stop the session any more, so it ends itself at
its next check: one fault on record naming the cause (``console``, ``batch``) and why, and
an ``abort`` to ABORTED at the next tick, its reason saying why (the safe command,
recorded, then the loop stops) - outcome ``interrupted`` (:attr:`SessionEngine.end_as`),
not an operator's ``aborted``, and not a signal (a killed batch's sessions were on record
as stopped by a SIGINT nobody sent). In FAULT (vented already; only a console session
waits there) it ends at once, outcome ``fault``, an ``end`` event saying why.
"""

from __future__ import annotations

from exoapp.session.codes import State

__all__ = ["end_unattended"]


def end_unattended(engine, cause: str, reason: str, why: str) -> str | None:
    """End ``engine``'s session (see the module doc): ``reason`` goes with the fault,
    ``why`` with the abort (or the ``end`` event). Returns the outcome, or None if it had
    ended or its abort is on its way. Call it again until the session has ended: a fault
    that latched before the abort came due refuses it (FAULT is left by a reset only),
    and the next call ends the session there."""
    if engine.finished:
        return None
    t = engine.ctx.now_s
    if engine.end_as != "interrupted":          # the first call: on record, then the abort
        engine.faults.append({"t_s": t, "cause": cause, "reason": reason})
        engine.end_as = "interrupted"
        if engine.state is not State.FAULT:
            engine.request("abort", reason=why)
            return "interrupted"
    elif engine.state is not State.FAULT:
        return None                             # the abort is on its way
    engine.finished, engine.outcome = True, "fault"
    if engine.recorder is not None:
        engine.recorder.event("end", t, outcome="fault", reason=why)
    return "fault"
