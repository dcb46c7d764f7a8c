"""Simulation settings (time base, sub-stepping, recording, runaway limits)."""

from __future__ import annotations

from dataclasses import dataclass

from ..devices import EstimatorParams
from ..parameters import Params, param
from ..plants.motor import EncoderParams, MotorParams

# fields that shape the sample loop and so must agree across a batch
STRUCTURAL = ("sim.duration_s", "sim.period_s", "sim.substeps", "sim.record_every")


@dataclass(frozen=True)
class SimParams(Params):
    """How a scenario is simulated."""

    duration_s: float = param(10.0, lo=0.0, lo_open=True, hi=1e5, unit="s",
                              doc="simulated time")
    period_s: float = param(0.001, lo=1e-6, hi=0.1, unit="s", doc="control period T",
                            source="thesis §2.1.4: 1 kHz")
    substeps: int = param(10, lo=10, hi=10000, unit="",
                          doc="physics sub-steps per control period (currents held)",
                          source="issue: >= 10")
    seed: int = param(0, lo=0, hi=2**63 - 1, doc="seed of every random element of the run")
    record_every: int = param(1, lo=1, hi=10**6, doc="record every n-th sample")
    axes: int = param(1, lo=1, hi=16, doc="independent axes of every device (a Cartesian set-up: "
                      "one linear motor per axis); per-axis keys take a number or a list of n")
    axis: int = param(0, lo=0, hi=15, doc="which axis of a Cartesian set-up a one-axis scenario "
                      "is (seeds its random intent); 0 when sim.axes > 1")
    # one key for the whole scenario, not one per device section: the laws couple the
    # master's and the slave's positions and forces (x_m - x_s, f_m + f_s) without a scale,
    # so both devices, and every axis, are in the same units (bilateral.parameters.ROTARY_UNITS)
    axis_kind: str = param("linear", choices=("linear", "rotary"),
                           doc="units of every device axis: 'linear' (m, m/s, N, kg, N/A) or "
                               "'rotary' (rad, rad/s, N·m, kg·m², N·m/A); the kernels and all "
                               "values are the same, only the units printed and recorded differ")
    runaway_position_m: float = param(1.0, lo=0.0, lo_open=True, hi=1e6, unit="m",
                                      doc="a true position beyond ±this stops the run as unstable",
                                      source="assumption: far beyond any linear-motor stroke")
    runaway_velocity_m_s: float = param(20.0, lo=0.0, lo_open=True, hi=1e6, unit="m/s",
                                        doc="a true velocity beyond ±this stops the run as unstable",
                                        source="assumption: far beyond 12 N on 0.5 kg for a stroke")


# the sections every world with a master and a slave device starts with, in TOML order
TWO_DEVICE_SECTIONS: dict[str, type] = {
    "sim": SimParams, "master": MotorParams, "slave": MotorParams,
    "encoder": EncoderParams, "estimators": EstimatorParams,
}
