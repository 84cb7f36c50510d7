"""Rigid-body mechanics of the plant: leg + rod, with stops and seal friction.

Sign conventions: docs/conventions.md. Generalized forces ``Q`` are CCW (on ``q``); joint
torques ``tau`` (muscle, gravity, actuator) are clockwise-positive, ``Q = -tau``. The
cylinder force ``F`` (+ = push) acts on the knee as ``Q = B F`` (``B = dX/dq_knee``).

Equations (knee mode, hip and ankle held)::

    (M_kk + m B^2) qdd = -(tau_muscle + g_k) - b qd + Q_stops - m B B' qd^2
                         + B (F_piston + F_end_stop + F_friction)

``m`` the rod's moving mass (``0.5 m Xdot^2`` with ``Xdot = B qd`` gives the ``m B B'``
term), ``b`` the joint damping (passive + the subject's intrinsic damping). With the hip and
ankle still, the knee row of the leg's velocity terms vanishes. The load cell between the rod
and the leg reads ``F_load = F_piston + F_end_stop + F_friction - m Xdd``: what the leg feels
(``tau_actuator = -B F_load``).

Range-of-motion stops: one-sided spring-dampers ``k (limit - q) - c qd`` that only push back
(never pull into the stop); cylinder end stops from :func:`exoapp.model.pneumatics.
end_stop_force`. Seal friction: :func:`exoapp.model.friction.friction_force` with the
*applied* force along the rod, including the leg's load reflected through the linkage
(``Q / B``), and the Karnopp zero-crossing stick rule of that module.

Integrator: semi-implicit (symplectic) Euler per substep; the plant chooses the substep from
:meth:`omega_max` (stiffest active spring over the effective mass). The 3-DOF leg lives in
:mod:`exoapp.sim.leg3`.
"""

from __future__ import annotations

import math

from exoapp.model.friction import REST, FrictionState, KarnoppFriction, friction_force
from exoapp.model.leg import LegModel
from exoapp.model.linkage import KneeLinkage
from exoapp.model.pneumatics import CylinderParams

__all__ = ["ViscousFriction", "KneeMechanics", "FreeRodMechanics", "ClampedMechanics"]

_MIN_B = 1e-6
_STUCK = FrictionState(True, 0.0)
_SLIP = FrictionState(False, 0.0)


class ViscousFriction:
    """Viscous-only seal friction ``-Cv v`` (smooth; the accuracy check's option)."""

    kind = "viscous"

    def __init__(self, viscous_N_s_m: float):
        self.viscous_N_s_m = float(viscous_N_s_m)


class _Base:
    """Shared state. ``q``/``qd``/``qdd`` are 3-lists (hip, knee, ankle); ``x``/``v`` rod."""

    def __init__(self, friction, cyl: CylinderParams | None):
        self.friction = friction
        self.karnopp = type(friction) is KarnoppFriction
        self.viscous_only = type(friction) is ViscousFriction
        self.fs = friction.stiction_N if self.karnopp else 0.0
        self.cyl = cyl
        self.q = [0.0, 0.0, 0.0]
        self.qd = [0.0, 0.0, 0.0]
        self.qdd = [0.0, 0.0, 0.0]
        self.tau_muscle = [0.0, 0.0, 0.0]
        self.q_ref = [0.0, 0.0, 0.0]
        # the reference's velocity: q_ref advances with it between nervous-system updates
        self.qd_ref = [0.0, 0.0, 0.0]
        self.k_imp = [0.0, 0.0, 0.0]
        self.b_imp = [0.0, 0.0, 0.0]
        self.x = self.v = 0.0
        self.load_N = self.friction_N = self.stop_N = 0.0
        self.fstate = REST
        self.in_contact = False

    @property
    def stuck(self) -> bool:
        return self.karnopp and self.fstate.stuck

    def _friction(self, v: float, applied: float, h: float):
        if self.friction is None:
            return 0.0, False
        if self.viscous_only:
            return -self.friction.viscous_N_s_m * v, False
        f, st = friction_force(self.friction, v, applied, self.fstate, h)
        self.fstate = st
        return f, st.stuck

    def _end_stop(self, x: float, v: float) -> float:
        c = self.cyl
        if x < 0.0:
            f = -c.end_stop_stiffness_N_m * x - c.end_stop_damping_N_s_m * v
            return f if f > 0.0 else 0.0
        if x > c.stroke_m:
            f = -c.end_stop_stiffness_N_m * (x - c.stroke_m) - c.end_stop_damping_N_s_m * v
            return f if f < 0.0 else 0.0
        return 0.0


def _rom(q: float, w: float, lo: float, hi: float, k: float, c: float) -> float:
    """Generalized force of a range-of-motion stop (one-sided spring-damper)."""
    if q > hi:
        f = -k * (q - hi) - c * w
        return f if f < 0.0 else 0.0
    if q < lo:
        f = k * (lo - q) - c * w
        return f if f > 0.0 else 0.0
    return 0.0


class KneeMechanics(_Base):
    """1-DOF knee (hip and ankle held at ``posture``), rod tied to the knee."""

    def __init__(self, leg: LegModel, linkage: KneeLinkage, cyl: CylinderParams | None,
                 friction, posture, knee_rom, rom_k: float, rom_c: float,
                 damping: float, gravity: float):
        super().__init__(friction if cyl is not None else None, cyl)
        s = leg.subject
        hip, knee, ankle = posture
        self.q = [hip, knee, ankle]
        self.attached = cyl is not None
        self.l1l2 = linkage.l1_m * linkage.l2_m
        self.l1s = linkage.l1_m ** 2 + linkage.l2_m ** 2
        self.l3 = linkage.l3_m
        self.m_rod = cyl.moving_mass_kg if cyl is not None else 0.0
        # gravity torque at the knee (joint-torque convention) = G2 g sin(phi2) + G3 g sin(phi3)
        self.g2 = (s.shank.mass_kg * s.shank.com_m + s.foot.mass_kg * s.shank.length_m) * gravity
        self.g3 = s.foot.mass_kg * s.foot.com_m * gravity
        self.off2 = leg.pelvis_angle_rad + hip
        self.off3 = ankle + s.foot.com_angle_rad
        # g_k(q) = g2 sin(off2 + q) + g3 sin(off2 + off3 + q) = gc cos q + gs sin q
        o2, o3 = self.off2, self.off2 + self.off3
        self.gc = self.g2 * math.sin(o2) + self.g3 * math.sin(o3)
        self.gs = self.g2 * math.cos(o2) + self.g3 * math.cos(o3)
        self.mkk = float(leg.mass_matrix(self.q)[1, 1])   # constant: depends on the ankle
        self.lo, self.hi = knee_rom
        self.rom_k, self.rom_c = rom_k, rom_c
        self.damping = damping
        self.x0 = self.rod(knee)[0]      # detached: the cylinder stays here
        self.set_knee(knee, 0.0)

    def rod(self, knee: float) -> tuple[float, float, float]:
        """(X, B, B') at knee angle: rod extension (m), dX/dq (m), d2X/dq2 (m)."""
        c, s = math.cos(knee), math.sin(knee)
        d = math.sqrt(self.l1s + 2.0 * self.l1l2 * c)
        b = -self.l1l2 * s / d
        return d - self.l3, b, (-self.l1l2 * c - b * b) / d

    def set_knee(self, knee: float, velocity: float) -> None:
        self.q[1], self.qd[1] = float(knee), float(velocity)
        self._cos, self._sin = math.cos(self.q[1]), math.sin(self.q[1])
        self._x, self._b, self._bp = self.rod(self.q[1])
        if self.attached:
            self.x, self.v = self._x, self._b * self.qd[1]
        else:
            self.x, self.v = self.x0, 0.0
        self.fstate = REST

    def gravity_torque(self, knee: float) -> float:
        """Gravity torque at the knee (N m, joint-torque convention)."""
        return self.gc * math.cos(knee) + self.gs * math.sin(knee)

    def inertia(self) -> float:
        return self.mkk + self.m_rod * self._b * self._b

    def omega_max(self, air_stiffness: float) -> tuple[float, float]:
        """(largest natural frequency rad/s, largest damping rate 1/s) of the knee now."""
        b2 = self._b * self._b
        inertia = self.mkk + self.m_rod * b2
        k = air_stiffness * b2 if self.attached else 0.0
        c = self.damping + self.b_imp[1]
        q = self.q[1]
        if q > self.hi or q < self.lo:
            k += self.rom_k
            c += self.rom_c
        if self.attached:
            cyl = self.cyl
            if self._x < 0.0 or self._x > cyl.stroke_m:
                k += cyl.end_stop_stiffness_N_m * b2
                c += cyl.end_stop_damping_N_s_m * b2
            if self.friction is not None and hasattr(self.friction, "bristle_stiffness_N_m"):
                k += self.friction.bristle_stiffness_N_m * b2
            if self.friction is not None:
                c += self.friction.viscous_N_s_m * b2
        return math.sqrt(k / inertia), c / inertia

    def advance(self, h: float, f_piston: float) -> None:
        q, w = self.q[1], self.qd[1]
        b, bp, x = self._b, self._bp, self._x
        qq = (-(self.tau_muscle[1] + self.gc * self._cos + self.gs * self._sin)
              - (self.damping + self.b_imp[1]) * w)
        if self.k_imp[1]:
            qq -= self.k_imp[1] * (q - self.q_ref[1])
        if q > self.hi or q < self.lo:
            qq += _rom(q, w, self.lo, self.hi, self.rom_k, self.rom_c)
        self.q_ref[1] += self.qd_ref[1] * h          # the intended trajectory is continuous
        if not self.attached:
            qdd = qq / self.mkk
            w += qdd * h
            self.qdd[1] = qdd
            self.q[1] = q + w * h
            self.qd[1] = w
            self._cos, self._sin = math.cos(self.q[1]), math.sin(self.q[1])
            self._x, self._b, self._bp = self.rod(self.q[1])
            return
        m = self.m_rod
        v = b * w
        fstop = self._end_stop(x, v) if (x < 0.0 or x > self.cyl.stroke_m) else 0.0
        qq += b * (f_piston + fstop) - m * b * bp * w * w
        bb = b if b > _MIN_B else _MIN_B
        applied = qq / bb
        fr = self.friction
        stuck = False
        if fr is None:
            fric = 0.0
        elif self.karnopp:                 # friction_force(KarnoppFriction), inlined
            vt, fs = fr.velocity_threshold_m_s, self.fs
            if -vt < v < vt:
                if -fs <= applied <= fs:
                    fric, stuck = -applied, True
                else:
                    fric = -fs if applied > 0.0 else fs
            else:
                fric = -(fr.viscous_N_s_m * v + (fr.coulomb_N if v > 0.0 else -fr.coulomb_N))
            self.fstate = _STUCK if stuck else _SLIP
        else:
            fric, stuck = self._friction(v, applied, h)
        if stuck:
            qdd, w_new = 0.0, 0.0
        else:
            qdd = (qq + b * fric) / (self.mkk + m * b * b)
            w_new = w + qdd * h
            if self.karnopp and w_new * w < 0.0 and -self.fs <= applied <= self.fs:
                fric, w_new, qdd = -applied, 0.0, -w / h
                self.fstate = _STUCK
        q += w_new * h
        self.q[1] = q
        self.qd[1] = w_new
        self.qdd[1] = qdd
        self.friction_N, self.stop_N = fric, fstop
        self.load_N = f_piston + fstop + fric - m * (b * qdd + bp * w * w)
        # linkage at the new angle (KneeLinkage.rod_length / moment_arm, inlined)
        c, sn = math.cos(q), math.sin(q)
        self._cos, self._sin = c, sn
        d = math.sqrt(self.l1s + 2.0 * self.l1l2 * c)
        b = -self.l1l2 * sn / d
        self._x = x = d - self.l3
        self._b = b
        self._bp = (-self.l1l2 * c - b * b) / d
        self.x, self.v = x, b * w_new
        self.in_contact = fstop != 0.0 or q > self.hi or q < self.lo


class FreeRodMechanics(_Base):
    """The rod alone: moving mass, seal friction, end stops, constant external load."""

    def __init__(self, cyl: CylinderParams, friction, x0: float, load_N: float = 0.0):
        super().__init__(friction, cyl)
        self.m = cyl.moving_mass_kg
        self.ext = float(load_N)
        self.x = float(x0)

    def set_rod(self, x: float, v: float = 0.0) -> None:
        self.x, self.v = float(x), float(v)
        self.fstate = REST

    def omega_max(self, air_stiffness: float) -> tuple[float, float]:
        k, c = air_stiffness, 0.0
        if self.x < 0.0 or self.x > self.cyl.stroke_m:
            k += self.cyl.end_stop_stiffness_N_m
            c += self.cyl.end_stop_damping_N_s_m
        if self.friction is not None:
            c += self.friction.viscous_N_s_m
            if hasattr(self.friction, "bristle_stiffness_N_m"):
                k += self.friction.bristle_stiffness_N_m
        return math.sqrt(k / self.m), c / self.m

    def advance(self, h: float, f_piston: float) -> None:
        x, v = self.x, self.v
        fstop = self._end_stop(x, v)
        applied = f_piston + fstop + self.ext
        fric, stuck = self._friction(v, applied, h)
        if stuck:
            v_new, a = 0.0, 0.0
        else:
            a = (applied + fric) / self.m
            v_new = v + a * h
            if self.karnopp and v_new * v < 0.0 and abs(applied) <= self.fs:
                v_new, fric, a = 0.0, -applied, -v / h
                self.fstate = _STUCK
        self.x, self.v = x + v_new * h, v_new
        self.friction_N, self.stop_N = fric, fstop
        # the load cell sits between the rod and the external load
        self.load_N = -self.ext
        self.in_contact = fstop != 0.0


class ClampedMechanics(_Base):
    """Rod clamped at ``x``: nothing moves; the load cell reads the piston force."""

    def __init__(self, cyl: CylinderParams, x: float):
        super().__init__(None, cyl)
        self.x = min(max(float(x), 0.0), cyl.stroke_m)

    def omega_max(self, air_stiffness: float) -> tuple[float, float]:
        return 0.0, 0.0

    def advance(self, h: float, f_piston: float) -> None:
        self.load_N = f_piston
