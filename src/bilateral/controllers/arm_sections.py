"""The ``arm`` world's own scenario sections: the master arm's defaults, the joints' estimators,
the joint-space reference of ``mode = 'joint_tracking'`` (and the minimum-jerk profiles).

Here, below the worlds, so that ``worlds/`` holds worlds only (``tests/test_sample_tail.py``).

The slave arm is :class:`bilateral.plants.arm.ArmParams` as it stands (a 2-link desk arm,
0.25 m and 0.20 m links); the master is a smaller haptic arm (0.15 m and 0.12 m links),
so the two differ in kinematics by default, as the thesis's §1.2.4 describes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..devices import EstimatorParams
from ..errors import ConfigError
from ..parameters import Params, param
from ..plants.arm import ArmParams
from ..plants.tip_loads import PlanarOperatorParams, PlanarWallParams
from ..plugins.registry import ReferenceChoices


@dataclass(frozen=True)
class MasterArmParams(ArmParams):
    """The master arm: a smaller, lighter haptic arm than the slave (the other fields as ArmParams)."""

    link_lengths_m: tuple = param((0.15, 0.12), lo=0.01, hi=2.0, unit="m", doc="link lengths l_a",
                                  source="assumption: a desk haptic arm (Phantom-sized links)")
    link_masses_kg: tuple = param((0.3, 0.2), lo=0.0, lo_open=True, hi=100.0, unit="kg",
                                  doc="link masses m_a", source="assumption: light links")
    com_distances_m: tuple = param((0.075, 0.06), lo=0.0, hi=2.0, unit="m",
                                   doc="centre of mass from the link's joint, c_a <= l_a",
                                   source="assumption: uniform links (c = l/2)")
    link_inertias_kg_m2: tuple = param((5.6e-4, 2.4e-4), lo=0.0, hi=100.0, unit="kg·m²",
                                       doc="link inertia about its centre of mass I_a",
                                       source="assumption: uniform rod m l^2 / 12")
    gear_ratios: tuple = param((10.0, 10.0), lo=1.0, hi=1000.0, unit="",
                               doc="gear ratio N_j (motor turns per joint turn)",
                               source="assumption: a low-ratio capstan (backdrivable)")
    initial_angles_rad: tuple = param((0.6, 1.4), lo=-np.pi, hi=np.pi, unit="rad",
                                      doc="joint angles at t = 0 (relative)")
    nominal_inertias_kg_m2: tuple = param((0.0215, 0.0056), lo=0.0, lo_open=True, hi=100.0,
                                          unit="kg·m²", doc="nominal joint inertia M_n,j of each "
                                          "joint's DOB and RFOB (the diagonal nominal model)",
                                          source="assumption: M_jj(q) of the default master with "
                                                 "the hand's 0.3 kg at its tip, at its initial pose")


@dataclass(frozen=True)
class JointEstimatorParams(Params):
    """Every joint's estimators (velocity, DOB, RFOB), both arms; the nominal inertias are the arms'."""

    velocity_source: str = param("pseudo_derivative", choices=("pseudo_derivative", "exact"),
                                 doc="joint velocity used by the controller and observers "
                                     "('exact' = ideal sensor, for analysis)")
    velocity_cutoff_rad_s: float = param(200.0, lo=0.0, lo_open=True, hi=1e5, unit="rad/s",
                                         doc="pseudo-derivative cut-off", source="thesis §3.1.3: g = 200")
    dob_cutoff_rad_s: float = param(250.0, lo=0.0, lo_open=True, hi=1e5, unit="rad/s",
                                    doc="joint DOB low-pass cut-off g",
                                    source="measured (docs/arms.md): with the thesis's 1000 rad/s the "
                                           "task-space force loop oscillates at K_f = 0.3-1; 250 rad/s "
                                           "is quiet for K_f <= 1")
    rfob_cutoff_rad_s: float = param(250.0, lo=0.0, lo_open=True, hi=1e5, unit="rad/s",
                                     doc="joint RFOB low-pass cut-off g_r",
                                     source="assumption: equal to the DOB cut-off")
    coulomb_velocity_rad_s: float = param(0.01, lo=0.0, lo_open=True, hi=10.0, unit="rad/s",
                                          doc="boundary layer of the known Coulomb term (sat(v/v_c))",
                                          source="assumption: a few encoder steps per sample")

    def for_joint(self, arm: ArmParams, j: int) -> EstimatorParams:
        """Joint ``j``'s estimators as a device's (:func:`bilateral.devices.pack_device`).

        Nominal inertia ``M_n,j`` (the arm's), nominal torque constant ``N_j K_t,j`` (identified
        exactly), known friction the joint's own (identified exactly: assumption).
        """
        return EstimatorParams(
            nominal_mass_kg=arm.nominal_inertias_kg_m2[j],
            nominal_force_constant_n_per_a=float(arm.joint_torque_constants[j]),
            velocity_source=self.velocity_source, velocity_cutoff_rad_s=self.velocity_cutoff_rad_s,
            dob_cutoff_rad_s=self.dob_cutoff_rad_s, rfob_cutoff_rad_s=self.rfob_cutoff_rad_s,
            known_viscous_n_s_per_m=arm.viscous_n_m_s_per_rad[j], known_coulomb_n=arm.coulomb_n_m[j],
            coulomb_velocity_m_s=self.coulomb_velocity_rad_s)


@dataclass(frozen=True)
class JointReferenceParams(Params):
    """The slave's joint-space reference in ``controller.mode = 'joint_tracking'`` (minimum jerk)."""

    times_s: tuple = param((0.0, 0.2, 0.45, 0.8, 1.05), lo=0.0, hi=1e6, unit="s",
                           doc="waypoint times")
    joint0_rad: tuple = param((0.0, 0.0, 0.0, 0.0, 0.0), lo=-2 * np.pi, hi=2 * np.pi, unit="rad",
                              doc="joint 0's reference, from its initial angle",
                              source="issue 24: joint 0 holds while joint 1 moves fast")
    joint1_rad: tuple = param((0.0, 0.0, 1.0, 1.0, 0.0), lo=-2 * np.pi, hi=2 * np.pi, unit="rad",
                              doc="joint 1's reference, from its initial angle",
                              source="issue 24: a fast 1 rad move of joint 1 in 0.25 s and back")
    joint2_rad: tuple = param((0.0, 0.0, 0.0, 0.0, 0.0), lo=-2 * np.pi, hi=2 * np.pi, unit="rad",
                              doc="joint 2's reference (a 3-link slave), from its initial angle")

    def __post_init__(self):
        super().__post_init__()
        n = len(self.times_s)
        for name in ("joint0_rad", "joint1_rad", "joint2_rad"):
            if len(getattr(self, name)) != n:
                raise ConfigError(name, f"{len(getattr(self, name))} values for {n} times",
                                  f"{n} values (one per time)")
        if n < 1 or np.any(np.diff(self.times_s) <= 0):
            raise ConfigError("times_s", "times must increase strictly", "strictly increasing times")


def minimum_jerk(times, points, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration through ``points`` at ``times`` by minimum-jerk segments.

    ``x = x_j + (x_j+1 - x_j)(10 s^3 - 15 s^4 + 6 s^5)``, ``s = (t - t_j)/(t_j+1 - t_j)`` (Flash &
    Hogan, J. Neurosci. 5(7), 1985); held at the first point before and the last after.
    """
    times, points, t = np.asarray(times, float), np.asarray(points, float), np.asarray(t, float)
    x, v, a = np.full_like(t, points[0]), np.zeros_like(t), np.zeros_like(t)
    x[t >= times[-1]] = points[-1]
    for j in range(len(times) - 1):
        inside = (t >= times[j]) & (t < times[j + 1])
        span = times[j + 1] - times[j]
        s = (t[inside] - times[j]) / span
        s2 = s * s  # products, not powers: rounded alike on every CPU (plants/operator.py)
        s3 = s2 * s
        d = points[j + 1] - points[j]
        x[inside] = points[j] + d * (10 * s3 - 15 * s3 * s + 6 * s3 * s2)
        v[inside] = d * (30 * s2 - 60 * s3 + 30 * s2 * s2) / span
        a[inside] = d * (60 * s - 180 * s2 + 120 * s3) / (span * span)
    return x, v, a


@dataclass(frozen=True)
class ArmWallParams(PlanarWallParams):
    """The planar wall, whose law may be a plug-in (``plugins/arm_world.py``)."""

    model: str = param("linear", choices=ReferenceChoices(("linear",), "environment.model"),
                       doc="'linear': k delta - d v_n along the normal; or a plug-in law "
                           "'package.module:attribute' of the penetration delta and the speed "
                           "into the wall -v_n (bilateral.plugins), push only, along the normal",
                       source="issue 24 (linear); issue 26 (plug-ins)")


@dataclass(frozen=True)
class ArmOperatorParams(PlanarOperatorParams):
    """The planar hand, whose law may be a plug-in (``plugins/arm_world.py``)."""

    model: str = param("impedance", choices=ReferenceChoices(("impedance",), "operator.model"),
                       doc="'impedance': k_h (x_int - x) + d_h (v_int - v) per task axis; or a "
                           "plug-in operator model 'package.module:attribute' (bilateral.plugins), "
                           "called per task axis (x, y) with the same parameters",
                       source="issue 24 (impedance); issue 26 (plug-ins)")
