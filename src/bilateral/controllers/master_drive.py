"""What moves the master in the network world (thesis §3.1.3).

Two set-ups of the thesis's experiments:

* ``reference``: the master motor is position-controlled along a computer-generated
  reference (the operator section's intended motion; the hand is not attached),
  with acceleration control through its DOB and a critically damped PD,
  ``a_m = w^2 (x_ref - x_m) + 2 w (v_ref - v_m)`` (Figs 3.3-3.4);
* ``hand``: the master is an unpowered handle moved by the human-hand model
  (mass-spring-damper driven by the intended motion) (Fig 3.5). The position-only
  scheme of §3.1 reflects no force, so the master applies no current.
"""

from __future__ import annotations

from dataclasses import dataclass

from numba import njit

from ..layout import declare
from ..parameters import Params, param

MASTER_MODES = ("reference", "hand")
PARAMS = declare("master drive", "mode_hand", "kp", "kd")
P_MODE_HAND, P_KP, P_KD = PARAMS.offsets
N_PARAMS = PARAMS.size


@dataclass(frozen=True)
class MasterDriveParams(Params):
    """How the master is moved."""

    mode: str = param("reference", choices=MASTER_MODES,
                      doc="'reference' (computer-generated, master position-controlled) or "
                          "'hand' (unpowered handle moved by the operator model)",
                      source="thesis §3.1.3: both set-ups were run")
    bandwidth_rad_s: float = param(
        40.0, lo=0.0, lo_open=True, hi=1e4, unit="rad/s",
        doc="critically damped double pole of the master's reference tracking ('reference')",
        source="assumption: thesis gives no master gains; 40 rad/s keeps a 3 mm step within "
               "the 12 N drive limit and 5x below the velocity filter")


def pack_master_drive(params: MasterDriveParams):
    w = params.bandwidth_rad_s
    return [1.0 if params.mode == "hand" else 0.0, w * w, 2.0 * w]


@njit(inline="always", cache=True)
def master_reference_acceleration(P, p0, b, x_ref, v_ref, x_m, v_m):
    """``w^2 (x_ref - x_m) + 2 w (v_ref - v_m)``, m/s² (``reference`` mode)."""
    return P[p0 + P_KP, b] * (x_ref - x_m) + P[p0 + P_KD, b] * (v_ref - v_m)
