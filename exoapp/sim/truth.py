"""Ground-truth read-outs of the simulated plant (mixed into
:class:`~exoapp.sim.plant.SimPlant`): the true state for tests, reports and sessions, not
what the sensors say. Every accessor first brings the component objects up to date with
the fused kernel (``_sync``). Units and signs: :mod:`exoapp.sim.state`.
"""

from __future__ import annotations

import math

from exoapp.sim.kernel import I_Q, I_W
from exoapp.optimize.static_opt import single_joint_multiplier
from exoapp.sim.state import PlantState

__all__ = ["PlantTruth"]


class PlantTruth:
    """Mixin: expects ``mech``, ``chambers``, ``ns``, ``leg``, ``config``, ``true_model``,
    ``command``, ``t``, ``seq``, ``substeps``, ``_mass0``, ``_sync()`` and the fused
    kernel's ``_kernel``/``_dirty`` on the plant (the per-tick read-outs take the knee
    state straight from a kernel not yet synced: a session reads them every tick)."""

    @property
    def intent(self):
        """The subject's :class:`~exoapp.sim.intent.IntentControl` (None: no subject)."""
        return self.ns.intent if self.ns is not None else None

    @property
    def t_s(self) -> float:
        return self.t

    @property
    def q(self) -> tuple[float, float, float]:
        self._sync()
        return tuple(self.mech.q)

    @property
    def qd(self) -> tuple[float, float, float]:
        self._sync()
        return tuple(self.mech.qd)

    def _knee_state(self) -> tuple[float, float]:
        """(knee angle, knee velocity) now, without syncing a fused kernel."""
        if self._dirty:
            S = self._kernel.S
            return S[I_Q], S[I_W]
        m = self.mech
        return m.q[1], m.qd[1]

    @property
    def knee_angle_rad(self) -> float:
        return self._knee_state()[0]

    @property
    def knee_velocity_rad_s(self) -> float:
        return self._knee_state()[1]

    @property
    def rod_position_m(self) -> float:
        self._sync()
        return self.mech.x

    @property
    def pressure_a_Pa(self) -> float:
        self._sync()
        return self.chambers.pa

    @property
    def pressure_b_Pa(self) -> float:
        self._sync()
        return self.chambers.pb

    @property
    def piston_force_N(self) -> float:
        self._sync()
        return self.chambers.force()

    @property
    def actuator_force_N(self) -> float:
        """True force through the rod into the leg (load-cell quantity; N, + = push)."""
        self._sync()
        return self.mech.load_N

    @property
    def actuator_torque_Nm(self) -> float:
        """True actuator torque on the knee, ``-B F`` (N m, + = flexion)."""
        self._sync()
        if not self.config.has_leg or not self.config.attach_actuator:
            return 0.0
        return -self.mech._b * self.mech.load_N

    @property
    def muscle_names(self) -> tuple[str, ...]:
        return self.true_model.names if self.true_model is not None else ()

    @property
    def muscle_forces_N(self) -> tuple[float, ...]:
        """The subject's true muscle forces (N), order ``muscle_names``."""
        return tuple(self.ns.forces) if self.ns is not None else ()

    def muscle_force(self, name: str) -> float:
        return self.ns.forces[self.true_model.index(name)] if self.ns is not None else 0.0

    @property
    def impedance_torque_Nm(self) -> float:
        """Knee torque of the active muscles' intrinsic impedance, joint-torque convention:
        ``k (q - q_ref) + b qd`` (the mechanics applies it as the generalized force
        ``-(k (q - q_ref) + b qd)``); 0 when the subject is relaxed."""
        self._sync()
        m = self.mech
        return m.k_imp[1] * (m.q[1] - m.q_ref[1]) + m.b_imp[1] * m.qd[1]

    @property
    def muscle_forces_total_N(self) -> tuple[float, ...]:
        """The subject's muscle forces including their intrinsic impedance (N).

        The knee's intrinsic stiffness and damping are those *of the active muscles*, so the
        torque the muscles really apply is the activation torque plus that impedance
        torque; its sharing among the knee muscles is the subject's own static optimum.
        This is the ground truth a muscle-force report compares with (1-DOF knee
        mechanics; with the 3-DOF leg it equals :attr:`muscle_forces_N`)."""
        ns = self.ns
        if ns is None:
            return ()
        forces = list(ns.forces)
        if self.config.mechanics != "knee":
            return tuple(forces)
        m = self.mech
        knee, w = self._knee_state()
        # + the impedance torque (impedance_torque_Nm, here without a kernel sync)
        tau = m.tau_muscle[1] + (m.k_imp[1] * (knee - m.q_ref[1]) + m.b_imp[1] * w)
        h, fmax = ns._k_h, ns._k_fmax
        arms = [fn(knee) for fn in ns._k_fns]
        # so_single_joint's optimum inlined (per tick, for the record): the same arithmetic
        lam = single_joint_multiplier(arms, h, fmax, tau)
        j = 0
        for i in ns._k_idx:
            a = arms[j]
            if lam != 0.0 and a * lam > 0.0:
                u = a * h[j] * lam
                forces[i] = u if u < fmax[j] else fmax[j]
            else:
                forces[i] = 0.0
            j += 1
        return tuple(forces)

    def activation(self, name: str) -> float:
        return self.ns.activation[self.true_model.index(name)] if self.ns is not None else 0.0

    def mechanical_energy_J(self) -> float:
        """Leg kinetic + potential energy (pelvis frame, V = 0 at hip height) plus the rod's
        kinetic energy, J (energy checks)."""
        self._sync()
        m = self.mech
        e = self.leg.energy(m.q, m.qd) if self.leg is not None else 0.0
        if m.cyl is not None and getattr(m, "attached", True):
            mass = m.cyl.moving_mass_kg
            e += 0.5 * mass * m.v * m.v
        return e

    def state(self) -> PlantState:
        """The full true state now."""
        self._sync()
        m, ch, ns = self.mech, self.chambers, self.ns
        ma, mb = ch.masses_kg(m.x)
        has_leg = self.config.has_leg
        b = m._b if has_leg else 0.0
        names = self.muscle_names
        tau_m = tuple(float(v) for v in ns.muscle_torque(m.q)) if ns is not None \
            else (0.0, 0.0, 0.0)
        return PlantState(
            t_s=self.t, seq=self.seq, mechanics=self.config.mechanics,
            q_rad=tuple(m.q), qd_rad_s=tuple(m.qd), qdd_rad_s2=tuple(m.qdd),
            rod_position_m=m.x, rod_velocity_m_s=m.v, pressure_a_Pa=ch.pa,
            pressure_b_Pa=ch.pb, spool_a_V=ch.spool_a, spool_b_V=ch.spool_b,
            command_a_V=self.command.valve_a_V, command_b_V=self.command.valve_b_V,
            supply_pressure_Pa=ch.ps, piston_force_N=ch.force(), friction_force_N=m.friction_N,
            end_stop_force_N=m.stop_N, actuator_force_N=m.load_N,
            actuator_torque_Nm=self.actuator_torque_Nm, moment_arm_m=b,
            friction_stuck=m.stuck, mass_a_kg=ma, mass_b_kg=mb,
            supply_mass_kg=ch.supply_a_kg + ch.supply_b_kg,
            exhaust_mass_kg=ch.exhaust_a_kg + ch.exhaust_b_kg,
            phase=ns.intent.phase.value if ns is not None else "none",
            intended_knee_rad=ns.q_int[1] if ns is not None else math.nan,
            muscle_names=names, muscle_forces_N=tuple(ns.forces) if ns else (),
            activations=tuple(ns.activation) if ns else (),
            excitations=tuple(ns.excitation) if ns else (),
            muscle_torque_Nm=tau_m,
            repetitions_done=ns.intent.repetitions_done if ns else 0,
            substeps=self.substeps)

    def air_mass_balance_kg(self) -> float:
        """(chamber masses now) - (at reset) - (supplied - exhausted): 0 for n = 1."""
        self._sync()
        ch = self.chambers
        ma, mb = ch.masses_kg(self.mech.x)
        return (ma + mb - sum(self._mass0)
                - (ch.supply_a_kg + ch.supply_b_kg - ch.exhaust_a_kg - ch.exhaust_b_kg))
