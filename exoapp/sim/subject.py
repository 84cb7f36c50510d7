"""The virtual subject: a person with a name, a seed, a body, a "true" muscle model, an
intention and a motor system; :func:`generate_subjects` makes a cohort.

The subject's nervous system shares joint torque among its muscles by the same static
optimization the controller uses (thesis Ch. 6), but with the subject's *own* model: the
controller's nominal model with :class:`Perturbations` applied (per-muscle f_max and
moment-arm scale factors), optionally on another model file (``true_model``, e.g.
``"thesis_corrected"``). So model error can be studied: the controller predicts forces with
the nominal model, the plant produces them with the true one.

Motor system (:class:`MotorParams`), physiologically motivated defaults:

* Feedback on the intended trajectory, PD + slow integral, on the joint state as sensed
  ``reaction_delay_s`` ago (long-latency/voluntary loop, 60 ms) plus the internal model's
  gravity/inertia feedforward and a load compensation: the felt pad (actuator) torque,
  delayed, low-pass filtered (``load_tau_s`` = 0.5 s while moving: load adaptation is
  slower than the reflex loop, a fast one forms a limit cycle with the device's force
  loop; ``load_tau_hold_s`` = 0.15 s while holding a posture, pushing against the pad) and
  compensated by the fraction ``load_compensation``. The torque is limited to the
  muscles' capacity at the posture.
* Muscle: excitation = SO force / f_max; first-order activation (15 ms up, 50 ms down);
  the mechanical force follows the activation after the electromechanical delay
  (``electromechanical_delay_s``, 30 ms) so the EMG leads the force, as measured.
* Intrinsic (non-delayed) impedance of the active muscles about the intended trajectory
  (short-range stiffness and force-velocity damping, which grow with activation: at the
  knee ``K = K0 + stiffness_per_torque |tau|``, ``B = B0 + damping_per_torque |tau|``,
  about 310 N m/rad and 23 N m s/rad at 100 N m, the order of knee stiffness measured
  under load), lumped as joint impedance outside the
  static optimization: it stabilizes what a 60 ms loop alone cannot (a subject pushing
  against a load, stick-slip of the seals; ankle and hip in 3-DOF). Its rest point is the
  intended trajectory itself, continuous in time: between two nervous-system updates the
  mechanics advances it with the intended velocity (a 200 Hz staircase would make the
  stiff impedance a 200 Hz torque sawtooth, ~1.3 N m at 0.6 rad/s).
* The leg's passive joint viscosity is the body's (``joints.damping_Nms_rad`` of the
  anthropometrics file, :mod:`exoapp.model.subject`), which the controller's leg model
  shares.
* The nervous system (feedback + static optimization) runs at ``ns_rate_Hz`` = 200 Hz:
  the motor command is updated every 5 ms, far above the ~10 Hz bandwidth of voluntary
  force; muscle forces are held between updates.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from exoapp.errors import ConfigError
from exoapp.model.muscles import JOINT_INDEX, ModelWarning, MomentArm, MuscleModel, load_model
from exoapp.model.subject import Subject, load_subject
from exoapp.sim.emg import EmgParams
from exoapp.sim.intent import IntentParams
from exoapp.sim.noise import stream

__all__ = ["Perturbations", "MotorParams", "VirtualSubject", "generate_subjects",
           "perturb_model"]


def _pairs(value, key: str) -> tuple[tuple[str, float], ...]:
    items = value.items() if isinstance(value, dict) else value
    out = []
    for name, scale in items:
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) \
                or not math.isfinite(scale) or scale <= 0:
            raise ConfigError(f"scale must be a positive number, got {scale!r}",
                              key=f"{key}.{name}", value=scale)
        out.append((str(name), float(scale)))
    return tuple(sorted(out))


@dataclass(frozen=True)
class Perturbations:
    """Differences of the subject's true muscles from the nominal model.

    ``f_max_scale``: muscle -> factor on f_max; ``moment_arm_scale``: ``"muscle"`` (every
    joint) or ``"muscle.joint"`` -> factor on that moment arm. Dicts are accepted and stored
    as sorted tuples (hashable). Unknown muscles raise when applied.
    """

    f_max_scale: tuple[tuple[str, float], ...] = ()
    moment_arm_scale: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "f_max_scale", _pairs(self.f_max_scale, "f_max_scale"))
        object.__setattr__(self, "moment_arm_scale",
                           _pairs(self.moment_arm_scale, "moment_arm_scale"))

    @property
    def is_identity(self) -> bool:
        return all(s == 1.0 for _, s in self.f_max_scale + self.moment_arm_scale)

    @staticmethod
    def random(rng: np.random.Generator, muscles, f_max_sd: float = 0.15,
               moment_arm_sd: float = 0.05) -> Perturbations:
        """Log-normal factors per muscle (SD of the log ~ relative SD)."""
        names = list(muscles)
        fs = np.exp(rng.standard_normal(len(names)) * f_max_sd)
        ms = np.exp(rng.standard_normal(len(names)) * moment_arm_sd)
        return Perturbations(dict(zip(names, fs.tolist())), dict(zip(names, ms.tolist())))


def _scaled_arm(arm: MomentArm, s: float) -> MomentArm:
    p = list(arm.params)
    if arm.form in ("poly",):
        p = [c * s for c in p]
    elif arm.form == "const":
        p = [p[0] * s]
    elif arm.form == "expsin":          # a exp(b t^2) sin(-t) + c
        p = [p[0] * s, p[1], p[2] * s]
    elif arm.form == "offset_linear":   # a (t + s0) + c
        p = [p[0] * s, p[1], p[2] * s]
    else:  # pragma: no cover - muscles.FORMS is closed
        raise ConfigError(f"cannot scale moment-arm form {arm.form!r}")
    return dataclasses.replace(arm, params=tuple(p))


def perturb_model(model: MuscleModel, pert: Perturbations) -> MuscleModel:
    """``model`` with ``pert`` applied (a new :class:`MuscleModel`; A scales exactly).

    Note: builds the model's private moment-arm table the way
    :func:`exoapp.model.muscles.load_model` does (there is no public constructor yet).
    """
    if pert.is_identity:
        return model
    names = set(model.names)
    fs = dict(pert.f_max_scale)
    arms: dict[tuple[str, str | None], float] = {}
    for key, s in pert.moment_arm_scale:
        m, _, j = key.partition(".")
        if j and j not in JOINT_INDEX:
            raise ConfigError(f"unknown joint {j!r}", key=f"moment_arm_scale.{key}")
        arms[(m, j or None)] = s
    for m in list(fs) + [k[0] for k in arms]:
        if m not in names:
            raise ConfigError(f"unknown muscle {m!r} (known: {', '.join(model.names)})",
                              key="perturbations", value=m)
    muscles = []
    for mu in model.muscles:
        new_arms = tuple(_scaled_arm(a, arms.get((mu.name, a.joint), 1.0)
                                     * arms.get((mu.name, None), 1.0)) for a in mu.arms)
        muscles.append(dataclasses.replace(mu, f_max_N=mu.f_max_N * fs.get(mu.name, 1.0),
                                           arms=new_arms))
    entries = tuple((JOINT_INDEX[a.joint], i, a) for i, m in enumerate(muscles)
                    for a in m.arms)
    tag = hashlib.sha256(repr(pert).encode()).hexdigest()[:8]
    return dataclasses.replace(model, name=f"{model.name}+perturbed", muscles=tuple(muscles),
                               digest=f"{model.digest}+{tag}",
                               _entries=entries)


@dataclass(frozen=True)
class MotorParams:
    """Motor-control parameters of a virtual subject (SI; see the module doc)."""

    kp_Nm_rad: float = 40.0
    kd_Nms_rad: float = 5.0
    ki_Nm_rad_s: float = 10.0
    reaction_delay_s: float = 0.06
    load_compensation: float = 1.0
    load_tau_s: float = 0.5
    load_tau_hold_s: float = 0.15
    activation_tau_s: float = 0.015
    deactivation_tau_s: float = 0.05
    electromechanical_delay_s: float = 0.03
    ns_rate_Hz: float = 200.0
    capacity_fraction: float = 0.98
    #: (hip, knee, ankle) intrinsic stiffness (N m/rad) and damping (N m s/rad) at rest
    intrinsic_stiffness: tuple[float, float, float] = (150.0, 10.0, 15.0)
    intrinsic_damping: tuple[float, float, float] = (10.0, 3.0, 0.4)
    #: knee: intrinsic stiffness and damping grow with the muscle torque |tau| (1/rad, s/rad)
    stiffness_per_torque: float = 3.0
    damping_per_torque: float = 0.2
    #: (hip, ankle) hold gains in leg3 mode: delayed PD on the held posture
    hold_kp_Nm_rad: tuple[float, float] = (60.0, 3.0)
    hold_kd_Nms_rad: tuple[float, float] = (8.0, 0.2)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            vals = v if isinstance(v, tuple) else (v,)
            for x in vals:
                if isinstance(x, bool) or not isinstance(x, (int, float)) \
                        or not math.isfinite(x) or x < 0:
                    raise ConfigError(f"must be a finite number >= 0, got {v!r}",
                                      key=f"motor.{f.name}", value=v)
        for k in ("activation_tau_s", "deactivation_tau_s", "ns_rate_Hz", "load_tau_s",
                  "load_tau_hold_s"):
            if getattr(self, k) <= 0:
                raise ConfigError(f"must be > 0, got {getattr(self, k)!r}",
                                  key=f"motor.{k}", value=getattr(self, k))
        if not 0 < self.capacity_fraction <= 1 or self.load_compensation > 1:
            raise ConfigError("capacity_fraction must be in (0, 1], load_compensation in "
                              "[0, 1]", key="motor")


@dataclass(frozen=True)
class VirtualSubject:
    """A named, seeded virtual person.

    ``body`` anthropometrics (None = the thesis subject, Table 2); ``true_model`` None =
    the nominal (controller's) model, else a model file or built-in name used as the truth;
    ``perturbations`` applied on top; ``intent``, ``motor``, ``emg`` as documented in their
    classes. ``seed`` seeds the subject's own variability (stroke velocity jitter).
    """

    name: str = "S00"
    seed: int = 0
    body: Subject | None = None
    true_model: str | None = None
    perturbations: Perturbations = field(default_factory=Perturbations)
    intent: IntentParams = field(default_factory=IntentParams)
    motor: MotorParams = field(default_factory=MotorParams)
    emg: EmgParams = field(default_factory=EmgParams)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"must be a non-empty string, got {self.name!r}",
                              key="subject.name", value=self.name)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"must be a non-negative integer, got {self.seed!r}",
                              key="subject.seed", value=self.seed)

    def anthropometrics(self) -> Subject:
        return self.body if self.body is not None else load_subject()

    def muscle_model(self, nominal: MuscleModel | None = None) -> MuscleModel:
        """The subject's true muscle model (nominal or ``true_model``, perturbed)."""
        if self.true_model is not None or nominal is None:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ModelWarning)
                base = load_model(self.true_model)
        else:
            base = nominal
        return perturb_model(base, self.perturbations)


def generate_subjects(n: int, seed: int = 0, *, f_max_sd: float = 0.15,
                      moment_arm_sd: float = 0.05, height_sd_m: float = 0.07,
                      mass_sd_kg: float = 10.0, gain_sd: float = 0.1,
                      base: VirtualSubject | None = None,
                      muscles: tuple[str, ...] | None = None) -> list[VirtualSubject]:
    """``n`` distinct virtual subjects ``S01..``, reproducible from ``seed``.

    Each differs from ``base`` (default :class:`VirtualSubject`) by: body height/mass
    (geometric scaling of the thesis subject), log-normal f_max and moment-arm factors per
    muscle (``muscles`` default: the thesis model's nine), feedback gains and delays
    (relative SD ``gain_sd``) and the intended velocity (+/- 10%).
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise ConfigError(f"number of subjects must be a non-negative integer, got {n!r}")
    base = base or VirtualSubject()
    if muscles is None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ModelWarning)
            muscles = load_model(base.true_model).names
    body0 = base.anthropometrics()
    out = []
    for k in range(n):
        rng = stream((int(seed), k), "subject")
        h = float(np.clip(body0.height_m + height_sd_m * rng.standard_normal(), 1.5, 2.05))
        m = float(np.clip(body0.body_mass_kg + mass_sd_kg * rng.standard_normal(), 50, 110))
        pert = Perturbations.random(rng, muscles, f_max_sd, moment_arm_sd)

        def g(v, r=rng):
            return float(v * math.exp(gain_sd * r.standard_normal()))

        mo = base.motor
        motor = dataclasses.replace(
            mo, kp_Nm_rad=g(mo.kp_Nm_rad), kd_Nms_rad=g(mo.kd_Nms_rad),
            ki_Nm_rad_s=g(mo.ki_Nm_rad_s), reaction_delay_s=g(mo.reaction_delay_s),
            electromechanical_delay_s=g(mo.electromechanical_delay_s))
        intent = dataclasses.replace(
            base.intent, velocity_rad_s=base.intent.velocity_rad_s
            * float(np.clip(1 + 0.1 * rng.standard_normal(), 0.8, 1.2)))
        out.append(dataclasses.replace(
            base, name=f"S{k + 1:02d}", seed=int(rng.integers(0, 2**31 - 1)),
            body=dataclasses.replace(body0.scaled(h, m), name=f"S{k + 1:02d}"),
            perturbations=pert, motor=motor, intent=intent))
    return out
