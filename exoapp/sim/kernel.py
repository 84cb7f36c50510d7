"""Fused fast path of the default plant mode: knee (1-DOF) + cylinder + two valves.

:meth:`KneeKernel.run` performs exactly what, per substep, ::

    x0 = mech.x
    mech.advance(h, chambers.force())          # KneeMechanics (Karnopp or no friction)
    chambers.advance(h, x0, mech.x, ua, ub)    # ChamberPair

does, with every constant unpacked once and the state held in local variables for the
whole tick (Python attribute access costs more than the arithmetic here). The component
classes stay the readable reference; ``tests/sim/test_kernel.py`` checks that both paths
produce the same trajectory. The plant uses the kernel when the mode is ``knee`` with the
actuator attached, Karnopp or no friction, isothermal chambers (n = 1) and no midpoint
option; anything else takes the component path.
"""

from __future__ import annotations

import math

from exoapp.model.valve import CENTRE_VOLTAGE_V
from exoapp.sim.mechanics import _MIN_B, _SLIP, _STUCK, KneeMechanics, _rom
from exoapp.sim.pneumatic import (_CHOKED_K, _MIN_DP_Pa, _UNCHOKED_K, CRITICAL_RATIO,
                                  ChamberPair)

__all__ = ["KneeKernel", "kernel_applies", "STATE"]


def kernel_applies(mech, ch: ChamberPair) -> bool:
    """True if :class:`KneeKernel` reproduces the component path for this plant."""
    return (type(mech) is KneeMechanics and mech.attached
            and (mech.friction is None or mech.karnopp)
            and ch.n == 1.0 and not ch.midpoint)


#: layout of :attr:`KneeKernel.S` (the state while the kernel runs)
STATE = ("q", "w", "qdd", "cos", "sin", "b", "bp", "x", "load", "fric", "fstop", "stuck",
         "contact", "pa", "pb", "sa", "sb", "va", "vb", "ps", "sup_a", "sup_b", "exh_a",
         "exh_b", "sflow")
I_Q, I_W, I_B, I_X, I_LOAD, I_CONTACT, I_PA, I_PB = (STATE.index(k) for k in (
    "q", "w", "b", "x", "load", "contact", "pa", "pb"))


class KneeKernel:
    """Fused substeps for ``mech`` (:class:`KneeMechanics`) and ``ch``
    (:class:`ChamberPair`).

    While the kernel runs, the state lives in the flat list :attr:`S` (layout
    :data:`STATE`); :meth:`sync` writes it back into ``mech``/``ch`` (the plant does so
    before anything reads them) and :meth:`load` reads it from them (after a reset).
    """

    def __init__(self, mech: KneeMechanics, ch: ChamberPair):
        self.mech, self.ch = mech, ch
        fr = mech.friction
        cyl = mech.cyl
        (dba, ama, lka, sca), (dbb, amb, lkb, scb) = ch._vk
        self._c = (
            mech.l1l2, mech.l1s, mech.l3, mech.gc, mech.gs, mech.mkk,
            mech.m_rod, mech.damping, mech.lo, mech.hi, mech.rom_k, mech.rom_c,
            cyl.stroke_m, cyl.end_stop_stiffness_N_m, cyl.end_stop_damping_N_s_m,
            fr is not None, fr.velocity_threshold_m_s if fr is not None else 0.0,
            mech.fs, fr.viscous_N_s_m if fr is not None else 0.0,
            fr.coulomb_N if fr is not None else 0.0,
            ch.aa, ch.ab, ch.arod, ch.patm, ch.v0a, ch.v0b, ch.nrt, ch.r_line, ch.ps_source,
            dba, ama, lka, sca, dbb, amb, lkb, scb)
        self.S: list = []
        self.load()
        self._build()

    def load(self) -> None:
        """Take the state from ``mech`` and ``ch``."""
        m, c = self.mech, self.ch
        self.S = [m.q[1], m.qd[1], m.qdd[1], m._cos, m._sin, m._b, m._bp, m._x, m.load_N,
                  m.friction_N, m.stop_N, m.fstate.stuck and m.karnopp, m.in_contact,
                  c.pa, c.pb, c.spool_a, c.spool_b, c.va, c.vb, c.ps, c.supply_a_kg,
                  c.supply_b_kg, c.exhaust_a_kg, c.exhaust_b_kg, c.supply_flow_kg_s]

    def sync(self) -> None:
        """Write the state back into ``mech`` and ``ch``."""
        (q, w, qdd, cq, sq, b, bp, x, load, fric, fstop, stuck, contact, pa, pb, sa, sb,
         va, vb, ps, sup_a, sup_b, exh_a, exh_b, sflow) = self.S
        mech, ch = self.mech, self.ch
        mech.q[1], mech.qd[1], mech.qdd[1] = q, w, qdd
        mech._cos, mech._sin = cq, sq
        mech._x, mech._b, mech._bp = x, b, bp
        mech.x, mech.v = x, b * w
        mech.load_N, mech.friction_N, mech.stop_N = load, fric, fstop
        mech.fstate = _STUCK if stuck else _SLIP
        mech.in_contact = contact
        ch.pa, ch.pb, ch.spool_a, ch.spool_b = pa, pb, sa, sb
        ch.va, ch.vb, ch.ps = va, vb, ps
        ch.supply_a_kg, ch.supply_b_kg, ch.exhaust_a_kg, ch.exhaust_b_kg = \
            sup_a, sup_b, exh_a, exh_b
        ch.supply_flow_kg_s = sflow

    def omega_max(self) -> tuple[float, float]:
        """:meth:`KneeMechanics.omega_max` with :meth:`ChamberPair.stiffness`, from
        :attr:`S` (no sync needed)."""
        (q, _w, _qdd, _c, _s, b, _bp, x, _l, _f, _fs, _st, _co, pa, pb, _sa, _sb, va, vb,
         *_rest) = self.S
        mech, ch = self.mech, self.ch
        b2 = b * b
        inertia = mech.mkk + mech.m_rod * b2
        k = ch.n * (pa * ch.aa * ch.aa / va + pb * ch.ab * ch.ab / vb) * b2
        c = mech.damping + mech.b_imp[1]
        if q > mech.hi or q < mech.lo:
            k += mech.rom_k
            c += mech.rom_c
        cyl = mech.cyl
        if x < 0.0 or x > cyl.stroke_m:
            k += cyl.end_stop_stiffness_N_m * b2
            c += cyl.end_stop_damping_N_s_m * b2
        if mech.friction is not None:
            c += mech.friction.viscous_N_s_m * b2
        return math.sqrt(k / inertia), c / inertia

    def _build(self) -> None:
        """Make :meth:`run`: a closure over the constants (cell loads are cheaper than
        unpacking a tuple of 39 every tick)."""
        (l1l2, l1s, l3, gcos, gsin, mkk, m, damp, lo, hi, rom_k, rom_c,
         stroke, k_stop, c_stop, has_fr, vt, fs, cv, fc,
         aa, ab, arod, patm, v0a, v0b, nrt, r_line, ps_src,
         dba, ama, lka, sca, dbb, amb, lkb, scb) = self._c
        sin, cos, sqrt, exp = math.sin, math.cos, math.sqrt, math.exp
        kernel = self

        def run(n: int, h: float, ua: float, ub: float) -> None:
            """``n`` substeps of ``h`` seconds with valve commands ``ua``, ``ub``
            (clamped V)."""
            mech, ch = kernel.mech, kernel.ch
            if h != ch._spool_h:
                ch.advance_spools(h, ch.spool_a, ch.spool_b)   # caches the factors only
            (fa, hma), (fb, hmb) = ch._spool_f
            S = kernel.S
            (q, w, qdd, cq, sq, b, bp, x, load, fric, fstop, stuck, contact, pa, pb, sa, sb,
             va, vb, ps, sup_a, sup_b, exh_a, exh_b, sflow) = S
            tau_m = mech.tau_muscle[1]
            bj = damp + mech.b_imp[1]
            kimp, qref, wref = mech.k_imp[1], mech.q_ref[1], mech.qd_ref[1]
            for _ in range(n):
                # ---------------------------------------------------- mechanics
                fp = pa * aa - pb * ab - patm * arod
                qq = -(tau_m + gcos * cq + gsin * sq) - bj * w
                if kimp:
                    qq -= kimp * (q - qref)
                if q > hi or q < lo:
                    qq += _rom(q, w, lo, hi, rom_k, rom_c)
                qref += wref * h                # the intended trajectory is continuous
                v = b * w
                fstop = 0.0
                if x < 0.0:
                    fstop = -k_stop * x - c_stop * v
                    if fstop < 0.0:
                        fstop = 0.0
                elif x > stroke:
                    fstop = -k_stop * (x - stroke) - c_stop * v
                    if fstop > 0.0:
                        fstop = 0.0
                qq += b * (fp + fstop) - m * b * bp * w * w
                bb = b if b > _MIN_B else _MIN_B
                applied = qq / bb
                stuck = False
                if not has_fr:
                    fric = 0.0
                elif -vt < v < vt:
                    if -fs <= applied <= fs:
                        fric, stuck = -applied, True
                    else:
                        fric = -fs if applied > 0.0 else fs
                else:
                    fric = -(cv * v + (fc if v > 0.0 else -fc))
                if stuck:
                    qdd, w_new = 0.0, 0.0
                else:
                    qdd = (qq + b * fric) / (mkk + m * b * b)
                    w_new = w + qdd * h
                    if has_fr and w_new * w < 0.0 and -fs <= applied <= fs:
                        fric, w_new, qdd = -applied, 0.0, -w / h
                        stuck = True
                load = fp + fstop + fric - m * (b * qdd + bp * w * w)
                q += w_new * h
                w = w_new
                cq, sq = cos(q), sin(q)
                d = sqrt(l1s + 2.0 * l1l2 * cq)
                b = -l1l2 * sq / d
                x0, x = x, d - l3
                bp = (-l1l2 * cq - b * b) / d
                # ---------------------------------------------------- spools
                da, db_ = sa - ua, sb - ub
                sa, sb = ua + da * fa, ub + db_ * fb
                spa, spb = ua + da * hma, ub + db_ * hmb
                # ---------------------------------------------------- volumes (exact, n = 1)
                if x != x0:
                    xc = 0.0 if x < 0.0 else stroke if x > stroke else x
                    va1, vb1 = v0a + aa * xc, v0b + ab * (stroke - xc)
                    pa *= va / va1
                    pb *= vb / vb1
                    va, vb = va1, vb1
                if r_line > 0.0:
                    ps = ps_src - r_line * sflow
                    if ps < patm:
                        ps = patm
                # ---------------------------------------------------- flows (A, then B)
                ms = 0.0
                # ---- chamber A
                u = spa - CENTRE_VOLTAGE_V
                if u > dba or u < -dba or lka > 0.0:
                    if u > dba:
                        a_s, a_e = lka + (u - dba) * ama, lka
                    elif u < -dba:
                        a_s, a_e = lka, lka - (u + dba) * ama
                    else:
                        a_s = a_e = lka
                    p = pa
                    gs = ge = 0.0
                    if a_s > 0.0:                       # supply <-> chamber (secant conductance)
                        if ps >= p:
                            hp, lp = ps, p
                        else:
                            hp, lp = p, ps
                        dp = hp - lp
                        if dp < _MIN_DP_Pa:
                            dp = _MIN_DP_Pa
                            lp = hp - dp
                        if hp > 0.0:
                            r = lp / hp
                            if r <= CRITICAL_RATIO:
                                gs = a_s * sca * _CHOKED_K * hp / dp
                            else:
                                s = r ** 0.14285714285714285
                                s2 = s * s
                                gs = a_s * sca * _UNCHOKED_K * hp * s2 * s2 * s \
                                    * sqrt(1.0 - s2) / dp
                    if a_e > 0.0:                       # chamber <-> exhaust
                        if p >= patm:
                            hp, lp = p, patm
                        else:
                            hp, lp = patm, p
                        dp = hp - lp
                        if dp < _MIN_DP_Pa:
                            dp = _MIN_DP_Pa
                            lp = hp - dp
                        if hp > 0.0:
                            r = lp / hp
                            if r <= CRITICAL_RATIO:
                                ge = a_e * sca * _CHOKED_K * hp / dp
                            else:
                                s = r ** 0.14285714285714285
                                s2 = s * s
                                ge = a_e * sca * _UNCHOKED_K * hp * s2 * s2 * s \
                                    * sqrt(1.0 - s2) / dp
                    kk = nrt / va
                    gt = gs + ge
                    bk = kk * gt
                    bh = bk * h
                    if bh < 1e-9:
                        dpp = h * kk * (gs * (ps - p) - ge * (p - patm))
                        pa, ip = p + dpp, h * (p + 0.5 * dpp)
                    else:
                        p_inf = (gs * ps + ge * patm) / gt
                        e = exp(-bh)
                        pa, ip = p_inf + (p - p_inf) * e, p_inf * h + (p - p_inf) * (1.0 - e) / bk
                    m_s = gs * (ps * h - ip)
                    sup_a += m_s
                    exh_a += ge * (ip - patm * h)
                    ms += m_s
                # ---- chamber B
                u = spb - CENTRE_VOLTAGE_V
                if u > dbb or u < -dbb or lkb > 0.0:
                    if u > dbb:
                        a_s, a_e = lkb + (u - dbb) * amb, lkb
                    elif u < -dbb:
                        a_s, a_e = lkb, lkb - (u + dbb) * amb
                    else:
                        a_s = a_e = lkb
                    p = pb
                    gs = ge = 0.0
                    if a_s > 0.0:                       # supply <-> chamber (secant conductance)
                        if ps >= p:
                            hp, lp = ps, p
                        else:
                            hp, lp = p, ps
                        dp = hp - lp
                        if dp < _MIN_DP_Pa:
                            dp = _MIN_DP_Pa
                            lp = hp - dp
                        if hp > 0.0:
                            r = lp / hp
                            if r <= CRITICAL_RATIO:
                                gs = a_s * scb * _CHOKED_K * hp / dp
                            else:
                                s = r ** 0.14285714285714285
                                s2 = s * s
                                gs = a_s * scb * _UNCHOKED_K * hp * s2 * s2 * s \
                                    * sqrt(1.0 - s2) / dp
                    if a_e > 0.0:                       # chamber <-> exhaust
                        if p >= patm:
                            hp, lp = p, patm
                        else:
                            hp, lp = patm, p
                        dp = hp - lp
                        if dp < _MIN_DP_Pa:
                            dp = _MIN_DP_Pa
                            lp = hp - dp
                        if hp > 0.0:
                            r = lp / hp
                            if r <= CRITICAL_RATIO:
                                ge = a_e * scb * _CHOKED_K * hp / dp
                            else:
                                s = r ** 0.14285714285714285
                                s2 = s * s
                                ge = a_e * scb * _UNCHOKED_K * hp * s2 * s2 * s \
                                    * sqrt(1.0 - s2) / dp
                    kk = nrt / vb
                    gt = gs + ge
                    bk = kk * gt
                    bh = bk * h
                    if bh < 1e-9:
                        dpp = h * kk * (gs * (ps - p) - ge * (p - patm))
                        pb, ip = p + dpp, h * (p + 0.5 * dpp)
                    else:
                        p_inf = (gs * ps + ge * patm) / gt
                        e = exp(-bh)
                        pb, ip = p_inf + (p - p_inf) * e, p_inf * h + (p - p_inf) * (1.0 - e) / bk
                    m_s = gs * (ps * h - ip)
                    sup_b += m_s
                    exh_b += ge * (ip - patm * h)
                    ms += m_s
                sflow = ms / h
            mech.q_ref[1] = qref
            S[:] = (q, w, qdd, cq, sq, b, bp, x, load, fric, fstop, stuck,
                    fstop != 0.0 or q > hi or q < lo, pa, pb, sa, sb, va, vb, ps, sup_a, sup_b,
                    exh_a, exh_b, sflow)

        self.run = run
