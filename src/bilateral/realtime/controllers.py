"""Per-side controllers: the simulator's controller kernels split between two processes.

A side controller is a small step object with two methods, called once per tick:

``payload(out, x, v, f)``
    fill ``out`` (6 floats) with what this side sends to its peer, from its own
    encoder position ``x`` (m), velocity ``v`` (m/s) and reaction-force estimate
    ``f`` (N);
``acceleration(x, v, f, remote) -> a_ref``
    the acceleration reference (m/s²) of this side from its own measurement and
    the newest payload received from the peer (``remote``, 6 floats).

The real-time loop owns the clock, the transport and the safety logic; the
controller does not know which one drives it. The same compiled kernels as the
simulator's sample loop do the arithmetic.
"""

from __future__ import annotations

import numpy as np

from ..controllers.bilateral import bilateral_accelerations, pack_bilateral
from ..errors import ConfigError


class BilateralSide:
    """Table 2.1 (thesis §2.2, eqs 16-22) evaluated on one side of the network.

    Each side evaluates eq 22 with its own measurement and the peer's newest
    one, and applies its own half: the master ``a_m_ref``, the slave
    ``a_s_ref``. Without delay this is exactly the simulator's centralised law;
    with delay each side sees the other's state as it was one channel delay ago
    (no delay compensation: use the network position controller for that).

    Parameters
    ----------
    params : BilateralParams
    nominal_mass_kg : float
    role : {'master', 'slave'}
    """

    name = "bilateral"

    def __init__(self, params, nominal_mass_kg: float, role: str) -> None:
        self.P = np.ascontiguousarray(pack_bilateral(params, nominal_mass_kg)[:, None])
        self.is_master = role == "master"

    def payload(self, out: np.ndarray, x: float, v: float, f: float) -> None:
        out[0] = x
        out[1] = v
        out[2] = f

    def acceleration(self, x: float, v: float, f: float, remote: np.ndarray) -> float:
        if self.is_master:
            return bilateral_accelerations(self.P, 0, 0, x, v, f, remote[0], remote[1], remote[2])[0]
        return bilateral_accelerations(self.P, 0, 0, remote[0], remote[1], remote[2], x, v, f)[1]


def make_side_controller(config, role: str):
    """The side controller of the scenario's world, for ``role``."""
    sc = config.scenario
    if sc.world == "bilateral":
        return BilateralSide(sc.controller, sc.estimators.nominal_mass_kg, role)
    raise ConfigError("world", f"no real-time side controller for world {sc.world!r}", "bilateral")
