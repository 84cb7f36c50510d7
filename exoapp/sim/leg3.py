"""Mechanics of the full 3-DOF leg (hip, knee, ankle free; pelvis fixed) with the cylinder
spanning the knee. Conventions and equations as :mod:`exoapp.sim.mechanics`, with the leg's
mass matrix and passive torques from :class:`exoapp.model.leg.LegModel`:

    (M(q) + m B^2 e_k e_k^T) qdd = -(tau_muscle + p(q, qd)) - b qd + Q_stops + Q_intrinsic
                                    + e_k (B (F_piston + F_end_stop + F_friction) - m B B' qd_k^2)

When the seal sticks the knee is locked: hip and ankle follow from their two rows with
``qdd_k = 0`` and the knee row gives the torque the seal must hold (Karnopp rule on that).
numpy per substep: the 3-DOF mode is ~10x slower than the knee mode (see the benchmark).
"""

from __future__ import annotations

import math

import numpy as np

from exoapp.model.leg import LegModel
from exoapp.model.linkage import KneeLinkage
from exoapp.model.pneumatics import CylinderParams
from exoapp.model.friction import REST
from exoapp.sim.mechanics import _MIN_B, KneeMechanics, _Base, _rom

__all__ = ["Leg3Mechanics"]


class Leg3Mechanics(_Base):
    """Full 3-DOF leg on a fixed pelvis; the rod (if attached) spans the knee only."""

    def __init__(self, leg: LegModel, linkage: KneeLinkage, cyl: CylinderParams | None,
                 friction, posture, roms, rom_k: float, rom_c: float, damping: float):
        super().__init__(friction if cyl is not None else None, cyl)
        self.leg = leg
        self.knee = KneeMechanics.__new__(KneeMechanics)     # reuse the rod geometry
        self.knee.l1l2 = linkage.l1_m * linkage.l2_m
        self.knee.l1s = linkage.l1_m ** 2 + linkage.l2_m ** 2
        self.knee.l3 = linkage.l3_m
        self.attached = cyl is not None
        self.m_rod = cyl.moving_mass_kg if cyl is not None else 0.0
        self.roms = [tuple(r) for r in roms]
        self.rom_k, self.rom_c = rom_k, rom_c
        self.damping = damping
        self.q = [float(v) for v in posture]
        self.x0 = KneeMechanics.rod(self.knee, self.q[1])[0]
        self.set_state(self.q, (0.0, 0.0, 0.0))

    def set_state(self, q, qd) -> None:
        self.q = [float(v) for v in q]
        self.qd = [float(v) for v in qd]
        self._x, self._b, self._bp = KneeMechanics.rod(self.knee, self.q[1])
        self.x, self.v = (self._x, self._b * self.qd[1]) if self.attached else (self.x0, 0.0)
        self.fstate = REST

    def set_knee(self, knee: float, velocity: float) -> None:
        q, qd = list(self.q), list(self.qd)
        q[1], qd[1] = knee, velocity
        self.set_state(q, qd)

    def omega_max(self, air_stiffness: float) -> tuple[float, float]:
        m = self.leg.mass_matrix(self.q)
        b2 = self._b * self._b
        m[1, 1] += self.m_rod * b2
        k = np.zeros(3)
        c = np.full(3, self.damping) + np.array(self.b_imp)
        k += np.array(self.k_imp)
        for j in range(3):
            lo, hi = self.roms[j]
            if not lo <= self.q[j] <= hi:
                k[j] += self.rom_k
                c[j] += self.rom_c
        if self.attached:
            k[1] += air_stiffness * b2
            if self._x < 0.0 or self._x > self.cyl.stroke_m:
                k[1] += self.cyl.end_stop_stiffness_N_m * b2
                c[1] += self.cyl.end_stop_damping_N_s_m * b2
            if self.friction is not None:
                c[1] += self.friction.viscous_N_s_m * b2
                if hasattr(self.friction, "bristle_stiffness_N_m"):
                    k[1] += self.friction.bristle_stiffness_N_m * b2
        # trace(M^-1 K) bounds the largest eigenvalue of M^-1 K (both PSD): cheap, safe
        d = np.diag(np.linalg.inv(m))
        return math.sqrt(float(d @ k)), float(d @ c)

    def advance(self, h: float, f_piston: float) -> None:
        q, w = self.q, self.qd
        b, bp, x = self._b, self._bp, self._x
        p = self.leg.passive_torque(q, w)
        m = self.leg.mass_matrix(q)
        tm = self.tau_muscle
        r = [0.0, 0.0, 0.0]
        for j in range(3):
            rj = -(tm[j] + float(p[j])) - (self.damping + self.b_imp[j]) * w[j]
            if self.k_imp[j]:
                rj -= self.k_imp[j] * (q[j] - self.q_ref[j])
            lo, hi = self.roms[j]
            if not lo <= q[j] <= hi:
                rj += _rom(q[j], w[j], lo, hi, self.rom_k, self.rom_c)
            r[j] = rj
            self.q_ref[j] += self.qd_ref[j] * h      # the intended trajectory is continuous
        fstop = fric = 0.0
        if self.attached:
            mr = self.m_rod
            m[1, 1] += mr * b * b
            v = b * w[1]
            fstop = self._end_stop(x, v) if (x < 0.0 or x > self.cyl.stroke_m) else 0.0
            r[1] += b * (f_piston + fstop) - mr * b * bp * w[1] * w[1]
        stuck = False
        if self.friction is not None:
            bb = b if b > _MIN_B else _MIN_B
            # knee locked: hip/ankle from rows 0, 2; the constraint torque the seal must give
            det = m[0, 0] * m[2, 2] - m[0, 2] * m[2, 0]
            a0 = (r[0] * m[2, 2] - m[0, 2] * r[2]) / det
            a2 = (m[0, 0] * r[2] - m[2, 0] * r[0]) / det
            lam = m[1, 0] * a0 + m[1, 2] * a2 - r[1]
            fric, stuck = self._friction(b * w[1], -lam / bb, h)
            if stuck:
                qdd = [a0, 0.0, a2]
                fric = lam / bb
        if not stuck:
            r[1] += b * fric
            qdd = [float(v) for v in np.linalg.solve(m, r)]
        w_new = [w[j] + qdd[j] * h for j in range(3)]
        if stuck:
            w_new[1] = 0.0
        elif self.karnopp and w_new[1] * w[1] < 0.0:
            w_new[1] = 0.0
        self.q = [q[j] + w_new[j] * h for j in range(3)]
        self.qd, self.qdd = w_new, qdd
        self.friction_N, self.stop_N = fric, fstop
        if self.attached:
            self.load_N = f_piston + fstop + fric - self.m_rod * (b * qdd[1] + bp * w[1] ** 2)
        self._x, self._b, self._bp = KneeMechanics.rod(self.knee, self.q[1])
        if self.attached:
            self.x, self.v = self._x, self._b * w_new[1]
        self.in_contact = fstop != 0.0 or any(
            not lo <= qj <= hi for qj, (lo, hi) in zip(self.q, self.roms))

    def gravity_torque(self, knee: float) -> float:
        q = list(self.q)
        q[1] = knee
        return float(self.leg.gravity(q)[1])
