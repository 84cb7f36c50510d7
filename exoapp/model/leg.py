"""Planar dynamics of the leg: thigh, shank and foot hanging from a translating pelvis.

Conventions (owned here, summarised in docs/conventions.md)
-----------------------------------------------------------
World frame: the subject faces +x, +y is up; the origin of every position below is the hip
joint, which moves with the pelvis (pelvis acceleration ``[xdd, ydd]`` in m/s^2, world frame).
The pelvis may be tilted by a constant ``pelvis_angle_rad`` (counter-clockwise, CCW; 0 =
upright, > 0 = leaning back, e.g. a reclined seat). It translates but does not rotate in time.

``q = [hip, knee, ankle]`` (rad), relative angles, CCW positive:

* hip: thigh from the pelvis' vertical; 0 = thigh hanging straight down, + = flexion;
* knee: shank from the thigh axis; 0 = straight, -pi/2 = bent 90 deg (flexion negative);
* ankle: foot from "90 deg to the shank"; + = dorsiflexion.

Absolute (world) link angles, from straight down, CCW: ``phi1 = pelvis + hip``,
``phi2 = phi1 + knee`` and, for the ankle->foot-COM line, ``phi3 = phi2 + ankle + delta``
where ``delta = subject.foot.com_angle_rad`` (the foot COM is off the shank axis, Table 2).
With ``e(phi) = (sin phi, -cos phi)`` the unit vector of a link:

    thigh COM  r1 = a1 e(phi1)                     knee   = L1 e(phi1)
    shank COM  r2 = L1 e(phi1) + a2 e(phi2)        ankle  = L1 e(phi1) + L2 e(phi2)
    foot COM   r3 = ankle + a3 e(phi3)

(L = length, a = COM distance from the proximal joint, m = mass, I = inertia about the COM.)

Derivation (Lagrange)
---------------------
In the absolute angles ``phi`` (rates ``w = S qd`` with S the lower-triangular ones matrix)
the kinetic energy is ``T = 1/2 sum_ij K_ij cos(phi_i - phi_j) w_i w_j`` with

    K11 = I1 + m1 a1^2 + (m2+m3) L1^2   K22 = I2 + m2 a2^2 + m3 L2^2   K33 = I3 + m3 a3^2
    K12 = L1 G2    K13 = L1 G3    K23 = L2 G3,
    G1 = m1 a1 + (m2+m3) L1        G2 = m2 a2 + m3 L2        G3 = m3 a3   (kg m)

and the potential energy (zero at hip height) ``V = -g sum_i G_i cos phi_i``. Lagrange's
equations in ``phi`` give ``Ma(phi) wd + ca = Qa`` with ``Ma_ij = K_ij cos(phi_i - phi_j)``
and ``ca_i = sum_j K_ij sin(phi_i - phi_j) w_j^2``. A translating pelvis adds the fictitious
force ``-m_k [xdd, ydd]`` at each COM, i.e. ``Qa_i = -G_i (xdd cos phi_i + ydd sin phi_i)``
(so a constant upward pelvis acceleration a is the same as gravity g + a). Because
``phi = S q + const``, the relative-angle equations are the same ones premultiplied by S^T:
``M = S^T Ma S``, ``c = S^T ca``, ``dV/dq = S^T dV/dphi``.

The result, with ``sk = sin(knee)``, ``s23 = sin(ankle + delta)``,
``s13 = sin(knee + ankle + delta)`` (and cosines likewise):

    M_aa = K33                  M_ka = K33 + K23 c23         M_kk = K22 + K33 + 2 K23 c23
    M_ha = M_ka + K13 c13       M_hk = M_kk + K12 ck + K13 c13
    M_hh = K11 + K22 + K33 + 2 (K12 ck + K13 c13 + K23 c23)

Torque convention and thesis Eq. 1
----------------------------------
Every torque returned here is in the JOINT-TORQUE convention of docs/conventions.md:
clockwise positive (hip extension, knee flexion, ankle plantarflexion), opposite to q; the
generalized force of a joint torque tau is ``-tau``. In that convention

    gravity g(q)      = +dV/dq                          (= minus the generalized gravity force)
    velocity c(q, qd) = C qd^2 + V [qh qk, qh qa, qk qa]  (the c of  M qdd + c = Q)
    pelvis            = P [xdd, ydd]                    (= minus the generalized pelvis force)
    passive p         = g + c + P [xdd, ydd]
    tau_muscle + tau_actuator + p = -M qdd              (docs/conventions.md, Eq. 13)

Relation to thesis Eq. 1, ``M qdd = C qd^2 + V(..) + P [xdd ydd] + g + tau_MUSCLE -
tau_ACTUATOR``: our C, V, P and g are the thesis' matrices with the signs for which its
quasi-static Eq. 14, ``tau_MUSCLE = -C qd^2 - g + tau_ACTUATOR``, holds with Table 3's torque
sign, and the thesis' tau_ACTUATOR is minus ours. Eq. 1's left side then needs a minus sign
(``-M qdd``): the printed sign would only be right if the angles were clockwise. It does not
matter for Eq. 14 (qdd = 0); for the dynamics use the equation above.

All methods take plain sequences or numpy arrays and use closed forms with ``math`` (a few
microseconds per call), suitable for a 1 kHz simulator. The leg is pure: no joint damping.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from exoapp.model.subject import Subject

__all__ = ["LegModel", "STANDARD_GRAVITY", "SEATED_HIP_RAD", "SEATED_ANKLE_RAD"]

#: Standard acceleration of gravity (m/s^2).
STANDARD_GRAVITY = 9.80665
#: the rig's posture, in which every session runs (its hip and ankle held): seated, the hip
#: flexed 90 deg, the ankle neutral; the standalone commands (solve, profile check, bank
#: build, model show) and the profile check default to it too
SEATED_HIP_RAD = math.pi / 2
SEATED_ANKLE_RAD = 0.0

Vec = Sequence[float] | np.ndarray

# S^T (upper-triangular ones): maps absolute-angle generalized forces to relative ones.
_ST = np.triu(np.ones((3, 3)))
# w^2 = W qd^2 + U [qh qk, qh qa, qk qa]  for w = S qd.
_W = np.tril(np.ones((3, 3)))
_U = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 2.0, 2.0]])


class LegModel:
    """Three-link planar leg (thigh, shank, foot) on a translating pelvis.

    ``subject`` gives the segment parameters; ``pelvis_angle_rad`` is the constant CCW tilt of
    the pelvis' vertical from the world vertical (0 = upright); ``g_mps2`` the gravity
    magnitude (m/s^2, 0 for weightlessness). Angles in rad, rates rad/s, accelerations
    rad/s^2, torques N m (joint-torque convention, see the module docstring).
    ``joint_damping_Nms_rad`` is the subject's passive joint viscosity: not part of
    :meth:`passive_torque` (the rigid-body terms); who models the whole leg adds ``c qd``
    (the inverse solver, the session planner, the simulated mechanics).
    """

    def __init__(self, subject: Subject, pelvis_angle_rad: float = 0.0, *,
                 g_mps2: float = STANDARD_GRAVITY):
        th, sh, ft = subject.thigh, subject.shank, subject.foot
        self.subject = subject
        self.joint_damping_Nms_rad = float(getattr(subject, "joint_damping_Nms_rad", 0.0))
        self.pelvis_angle_rad = float(pelvis_angle_rad)
        self.g_mps2 = float(g_mps2)
        L1, a1, m1, I1 = th.length_m, th.com_m, th.mass_kg, th.inertia_kgm2
        L2, a2, m2, I2 = sh.length_m, sh.com_m, sh.mass_kg, sh.inertia_kgm2
        a3, m3, I3 = ft.com_m, ft.mass_kg, ft.inertia_kgm2
        self._L1, self._L2, self._a1, self._a2, self._a3 = L1, L2, a1, a2, a3
        self._delta = ft.com_angle_rad
        self._m = (m1, m2, m3)
        self._I = (I1, I2, I3)
        self._G1 = m1 * a1 + (m2 + m3) * L1
        self._G2 = m2 * a2 + m3 * L2
        self._G3 = m3 * a3
        self._K11 = I1 + m1 * a1 * a1 + (m2 + m3) * L1 * L1
        self._K22 = I2 + m2 * a2 * a2 + m3 * L2 * L2
        self._K33 = I3 + m3 * a3 * a3
        self._K12 = L1 * self._G2
        self._K13 = L1 * self._G3
        self._K23 = L2 * self._G3

    # ------------------------------------------------------------------ kinematics
    def _phi(self, q: Vec) -> tuple[float, float, float]:
        p1 = self.pelvis_angle_rad + float(q[0])
        p2 = p1 + float(q[1])
        return p1, p2, p2 + float(q[2]) + self._delta

    def segment_positions(self, q: Vec) -> np.ndarray:
        """Rows hip, knee, ankle, foot COM: (4, 2) positions (m) relative to the hip."""
        p1, p2, p3 = self._phi(q)
        knee = (self._L1 * math.sin(p1), -self._L1 * math.cos(p1))
        ankle = (knee[0] + self._L2 * math.sin(p2), knee[1] - self._L2 * math.cos(p2))
        foot = (ankle[0] + self._a3 * math.sin(p3), ankle[1] - self._a3 * math.cos(p3))
        return np.array([(0.0, 0.0), knee, ankle, foot])

    def com_positions(self, q: Vec) -> np.ndarray:
        """Rows thigh, shank, foot centre of mass: (3, 2) positions (m) relative to the hip."""
        p1, p2, p3 = self._phi(q)
        s1, c1, s2, c2 = math.sin(p1), math.cos(p1), math.sin(p2), math.cos(p2)
        L1, L2, a2 = self._L1, self._L2, self._a2
        return np.array([
            (self._a1 * s1, -self._a1 * c1),
            (L1 * s1 + a2 * s2, -L1 * c1 - a2 * c2),
            (L1 * s1 + L2 * s2 + self._a3 * math.sin(p3),
             -L1 * c1 - L2 * c2 - self._a3 * math.cos(p3))])

    # ------------------------------------------------------------------ dynamics terms
    def _mass(self, q: Vec) -> tuple[float, float, float, float, float, float]:
        """(M_hh, M_hk, M_ha, M_kk, M_ka, M_aa)."""
        qk, qa = float(q[1]), float(q[2])
        b12 = self._K12 * math.cos(qk)
        b13 = self._K13 * math.cos(qk + qa + self._delta)
        b23 = self._K23 * math.cos(qa + self._delta)
        maa = self._K33
        mka = maa + b23
        mkk = self._K22 + maa + 2.0 * b23
        return (self._K11 + self._K22 + maa + 2.0 * (b12 + b13 + b23),
                mkk + b12 + b13, mka + b13, mkk, mka, maa)

    def mass_matrix(self, q: Vec) -> np.ndarray:
        """M(q), (3, 3) symmetric positive definite (kg m^2)."""
        hh, hk, ha, kk, ka, aa = self._mass(q)
        return np.array([[hh, hk, ha], [hk, kk, ka], [ha, ka, aa]])

    def _static(self, q: Vec, xdd: float, ydd: float) -> tuple[float, float, float]:
        """Gravity + pelvis terms (joint-torque convention) as three floats."""
        g = self.g_mps2 + ydd
        p1, p2, p3 = self._phi(q)
        t1 = self._G1 * (g * math.sin(p1) + xdd * math.cos(p1))
        t2 = self._G2 * (g * math.sin(p2) + xdd * math.cos(p2))
        t3 = self._G3 * (g * math.sin(p3) + xdd * math.cos(p3))
        return t1 + t2 + t3, t2 + t3, t3

    def gravity(self, q: Vec) -> np.ndarray:
        """Gravity torque g(q) = +dV/dq (N m, joint-torque convention: clockwise positive)."""
        return np.array(self._static(q, 0.0, 0.0))

    def _velocity(self, q: Vec, qd: Vec) -> tuple[float, float, float]:
        qk, qa = float(q[1]), float(q[2])
        w1 = float(qd[0])
        w2 = w1 + float(qd[1])
        w3 = w2 + float(qd[2])
        e12 = self._K12 * math.sin(qk)
        e13 = self._K13 * math.sin(qk + qa + self._delta)
        e23 = self._K23 * math.sin(qa + self._delta)
        w1s, w2s, w3s = w1 * w1, w2 * w2, w3 * w3
        c1 = -e12 * w2s - e13 * w3s
        c2 = e12 * w1s - e23 * w3s
        c3 = e13 * w1s + e23 * w2s
        return c1 + c2 + c3, c2 + c3, c3

    def velocity_torque(self, q: Vec, qd: Vec) -> np.ndarray:
        """Centrifugal + Coriolis terms c(q, qd) of ``M qdd + c = Q`` (N m).

        Equals ``C qd^2 + V [qh qk, qh qa, qk qa]``.
        """
        return np.array(self._velocity(q, qd))

    def _abs_velocity_matrix(self, q: Vec) -> np.ndarray:
        """A with ca = A w^2 in absolute coordinates (antisymmetric, N m s^2)."""
        qk, qa = float(q[1]), float(q[2])
        e12 = self._K12 * math.sin(qk)
        e13 = self._K13 * math.sin(qk + qa + self._delta)
        e23 = self._K23 * math.sin(qa + self._delta)
        return np.array([[0.0, -e12, -e13], [e12, 0.0, -e23], [e13, e23, 0.0]])

    def centrifugal_matrix(self, q: Vec) -> np.ndarray:
        """Thesis C (3, 3): multiplies ``[qh^2, qk^2, qa^2]`` (N m s^2)."""
        return _ST @ self._abs_velocity_matrix(q) @ _W

    def coriolis_matrix(self, q: Vec) -> np.ndarray:
        """Thesis V (3, 3): multiplies ``[qh qk, qh qa, qk qa]`` (N m s^2)."""
        return _ST @ self._abs_velocity_matrix(q) @ _U

    def pelvis_matrix(self, q: Vec) -> np.ndarray:
        """Thesis P (3, 2): multiplies the pelvis acceleration ``[xdd, ydd]`` (kg m)."""
        p1, p2, p3 = self._phi(q)
        a = np.array([[self._G1 * math.cos(p1), self._G1 * math.sin(p1)],
                      [self._G2 * math.cos(p2), self._G2 * math.sin(p2)],
                      [self._G3 * math.cos(p3), self._G3 * math.sin(p3)]])
        return _ST @ a

    def _passive(self, q: Vec, qd: Vec, pelvis_acc: Vec) -> tuple[float, float, float]:
        s = self._static(q, float(pelvis_acc[0]), float(pelvis_acc[1]))
        v = self._velocity(q, qd)
        return s[0] + v[0], s[1] + v[1], s[2] + v[2]

    def passive_tuple(self, q: Vec, qd: Vec,
                      pelvis_acc: Vec = (0.0, 0.0)) -> tuple[float, float, float]:
        """:meth:`passive_torque` as a plain tuple (no array: the per-tick path)."""
        return self._passive(q, qd, pelvis_acc)

    def knee_passive(self, q: Vec, wk: float) -> float:
        """``passive_tuple(q, (0, wk, 0))[1]``: the same arithmetic (zero terms kept, for
        identical signed zeros) in one call, for the planner's per-tick use."""
        sin, cos = math.sin, math.cos
        qk, qa = float(q[1]), float(q[2])
        p2 = self.pelvis_angle_rad + float(q[0]) + qk
        p3 = p2 + qa + self._delta
        g = self.g_mps2 + 0.0
        st = (self._G2 * (g * sin(p2) + 0.0 * cos(p2))
              + self._G3 * (g * sin(p3) + 0.0 * cos(p3)))
        w2 = 0.0 + wk
        w3 = w2 + 0.0
        e23 = self._K23 * sin(qa + self._delta)
        c2 = self._K12 * sin(qk) * 0.0 - e23 * (w3 * w3)
        c3 = self._K13 * sin(qk + qa + self._delta) * 0.0 + e23 * (w2 * w2)
        return st + (c2 + c3)

    def passive_torque(self, q: Vec, qd: Vec, pelvis_acc: Vec = (0.0, 0.0)) -> np.ndarray:
        """p = gravity + velocity + pelvis terms (N m, joint-torque convention).

        ``tau_muscle + tau_actuator + p = -M qdd``; quasi-static: ``tau_muscle = -p -
        tau_actuator``. ``pelvis_acc`` = ``[xdd, ydd]`` (m/s^2, world frame).
        """
        return np.array(self._passive(q, qd, pelvis_acc))

    # ------------------------------------------------------------------ equations of motion
    def forward_dynamics(self, q: Vec, qd: Vec, tau: Vec,
                         pelvis_acc: Vec = (0.0, 0.0)) -> np.ndarray:
        """Joint accelerations qdd (rad/s^2) = solve(M, -(tau + p)).

        ``tau`` is the total applied joint torque (muscle + actuator, N m, joint-torque
        convention: clockwise positive).
        """
        a, b, c, d, e, f = self._mass(q)
        p = self._passive(q, qd, pelvis_acc)
        r0 = -(float(tau[0]) + p[0])
        r1 = -(float(tau[1]) + p[1])
        r2 = -(float(tau[2]) + p[2])
        # Symmetric 3x3 solve by cofactors (M is SPD and well conditioned).
        A = d * f - e * e
        B = c * e - b * f
        C = b * e - c * d
        D = a * f - c * c
        E = b * c - a * e
        F = a * d - b * b
        inv_det = 1.0 / (a * A + b * B + c * C)
        return np.array([(A * r0 + B * r1 + C * r2) * inv_det,
                         (B * r0 + D * r1 + E * r2) * inv_det,
                         (C * r0 + E * r1 + F * r2) * inv_det])

    def inverse_dynamics(self, q: Vec, qd: Vec, qdd: Vec,
                         pelvis_acc: Vec = (0.0, 0.0)) -> np.ndarray:
        """Applied joint torque tau (N m, joint-torque convention) = -M qdd - p."""
        hh, hk, ha, kk, ka, aa = self._mass(q)
        x, y, z = float(qdd[0]), float(qdd[1]), float(qdd[2])
        p = self._passive(q, qd, pelvis_acc)
        return np.array([-(hh * x + hk * y + ha * z) - p[0],
                         -(hk * x + kk * y + ka * z) - p[1],
                         -(ha * x + ka * y + aa * z) - p[2]])

    def energy(self, q: Vec, qd: Vec) -> float:
        """Kinetic + potential energy (J) relative to the pelvis frame; V = 0 at hip height.

        Computed from the COM velocities (not from M), so it can check M independently.
        """
        p1, p2, p3 = self._phi(q)
        w1 = float(qd[0])
        w2 = w1 + float(qd[1])
        w3 = w2 + float(qd[2])
        s1, c1, s2, c2, s3, c3 = (math.sin(p1), math.cos(p1), math.sin(p2), math.cos(p2),
                                  math.sin(p3), math.cos(p3))
        m1, m2, m3 = self._m
        I1, I2, I3 = self._I
        L1, L2, a1, a2, a3 = self._L1, self._L2, self._a1, self._a2, self._a3
        # COM velocity components: d/dt e(phi) = w (cos phi, sin phi).
        v2x, v2y = L1 * w1 * c1 + a2 * w2 * c2, L1 * w1 * s1 + a2 * w2 * s2
        v3x = L1 * w1 * c1 + L2 * w2 * c2 + a3 * w3 * c3
        v3y = L1 * w1 * s1 + L2 * w2 * s2 + a3 * w3 * s3
        kinetic = 0.5 * (m1 * (a1 * w1) ** 2 + I1 * w1 * w1
                         + m2 * (v2x * v2x + v2y * v2y) + I2 * w2 * w2
                         + m3 * (v3x * v3x + v3y * v3y) + I3 * w3 * w3)
        y1 = -a1 * c1
        y2 = -L1 * c1 - a2 * c2
        y3 = -L1 * c1 - L2 * c2 - a3 * c3
        return kinetic + self.g_mps2 * (m1 * y1 + m2 * y2 + m3 * y3)
