"""The full, true state of a simulated plant at one instant (ground truth for tests and
reports). Built on demand by :meth:`exoapp.sim.plant.SimPlant.state`; never in the hot path.

Units SI, pressures absolute, torques in the joint-torque convention of docs/conventions.md
(+ = hip extension / knee flexion / ankle plantarflexion), cylinder forces + = push.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PlantState"]


@dataclass(frozen=True)
class PlantState:
    t_s: float
    seq: int
    mechanics: str
    # leg (hip, knee, ankle); NaN-free zeros without a leg
    q_rad: tuple[float, float, float]
    qd_rad_s: tuple[float, float, float]
    qdd_rad_s2: tuple[float, float, float]
    # rod and cylinder
    rod_position_m: float
    rod_velocity_m_s: float
    pressure_a_Pa: float
    pressure_b_Pa: float
    spool_a_V: float
    spool_b_V: float
    command_a_V: float
    command_b_V: float
    supply_pressure_Pa: float
    piston_force_N: float            # Pa Aa - Pb Ab - Patm Arod
    friction_force_N: float          # seal friction on the rod
    end_stop_force_N: float
    actuator_force_N: float          # through the rod into the leg (what the load cell sees)
    actuator_torque_Nm: float        # on the knee: -B F_actuator
    moment_arm_m: float              # linkage B at the knee angle
    friction_stuck: bool
    # air bookkeeping (kg): chamber masses P V / (R T), cumulative supply/exhaust flows
    mass_a_kg: float
    mass_b_kg: float
    supply_mass_kg: float
    exhaust_mass_kg: float
    # subject (empty tuples / zeros without a subject)
    phase: str
    intended_knee_rad: float
    muscle_names: tuple[str, ...]
    muscle_forces_N: tuple[float, ...]
    activations: tuple[float, ...]
    excitations: tuple[float, ...]
    muscle_torque_Nm: tuple[float, float, float]
    repetitions_done: int
    substeps: int

    @property
    def knee_angle_rad(self) -> float:
        return self.q_rad[1]

    @property
    def knee_velocity_rad_s(self) -> float:
        return self.qd_rad_s[1]

    def muscle_force(self, name: str) -> float:
        return self.muscle_forces_N[self.muscle_names.index(name)]
