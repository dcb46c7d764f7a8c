"""The two-port of the ``teleop`` world: the field's schemes (pp, pf, 4ch, wave, tdpa).

Not a second model: the block is the one-sample map of the compiled
``worlds.teleop._one_lane`` that :mod:`bilateral.analysis.teleop_loop` linearises for
``bilateral stability`` (sensing, the scheme's laws, actuation, physics, in the engine's
sample order; received packets in, sent packets out), on the same linear scenario
(no Coulomb friction or stiction, no quantisation, no drive limit, the stick band
gone) and without the hand and the wall, which are not part of the two-port: the
hand's stiffness, damping and mass are 0 and the wall is off; ``f_h`` and ``-f_e``
act on master and slave as held forces over the sample (:mod:`.two_port`), and the
ideal force sensors (``controller.force_source = "ideal"``) read them one sample
later, as they read the sample means of the true forces in the engine.

The block's inputs are the five received payloads of each direction (``rx_b_*`` at
the master, ``rx_f_*`` at the slave: x, v, a, f, wave) and ``f_h``, ``f_e``; its
outputs the sent payloads (``tx_b_*``, ``tx_f_*``) and the true and measured
signals at ``t_k``. The channels are :class:`~.loop_parts.Link` s with
``N = ceil(mean delay / T)`` samples (as for the network world: jitter, loss and
reordering are not in the linear model; at ``N = 0`` a packet sent at ``t_k`` is
received at ``t_k``, as in the engine).

``tdpa`` is nonlinear (its passivity controllers switch on the observed energy): its
two-port is that of the scheme under it (``controller.tdpa_base``) with the passivity
controller inactive, and says so in its notes; ``bilateral stability`` reports its
passivity observers.
"""

from __future__ import annotations

import numpy as np

from ..worlds import teleop as eng
from .local_wall import builtin_terminations  # noqa: F401 (the teleop two-port's terminations)
from .loop_parts import Link, LoopParts, register_world
from .teleop_loop import N_PAY, STATE_ROWS, _one_sample
from .teleop_loop import linear_scenario as _loop_linear
from .two_port_worlds import block_from_step, channel_samples, world_ports

PAYLOAD = ("x", "v", "a", "f", "wave")
OUTPUTS = ("x_m", "v_m", "x_s", "v_s", "f_h_meas", "f_e_meas", "f_m_cmd", "f_s_cmd")
_OUT_ROWS = (eng.X_M, eng.V_M, eng.X_S, eng.V_S, eng.F_H, eng.F_E, eng.F_M_CMD, eng.F_S_CMD)


def linear_scenario(scenario):
    """:func:`.teleop_loop.linear_scenario` in free motion, without the hand (see module doc)."""
    changes = {"operator.hand_mass_kg": 0.0, "operator.hand_stiffness_n_per_m": 0.0,
               "operator.hand_damping_n_s_per_m": 0.0}
    scenario = builtin_terminations(scenario)
    if scenario.controller.scheme == "tdpa":
        changes["controller.tdpa_controller"] = False
    return _loop_linear(scenario, contact=False).with_changes(changes)


@register_world("teleop")
def teleop_parts(scenario, operating_point: str = "rest") -> LoopParts:
    """One block (the compiled sample) and the two channels as links.

    ``operating_point`` changes nothing: no teleop scheme switches on contact in its
    linear part (the wall is outside the two-port).
    """
    from ..controllers.teleop.predictors import NAMES
    from ..errors import ConfigError

    if scenario.controller.scheme in NAMES:
        raise ConfigError("controller.scheme", f"{scenario.controller.scheme!r}: its two-port (the "
                          "master's delay line a third channel) is not modelled yet",
                          "pp, pf, 4ch, wave, tdpa")
    lin = linear_scenario(scenario)
    sample = _one_sample(lin, port_forces=True)
    rx_names = tuple(f"rx_b_{n}" for n in PAYLOAD) + tuple(f"rx_f_{n}" for n in PAYLOAD)
    tx_names = tuple(f"tx_b_{n}" for n in PAYLOAD) + tuple(f"tx_f_{n}" for n in PAYLOAD)

    def step(S, u):
        y = [S[r, 0] for r in _OUT_ROWS]
        new, tx = sample(S[STATE_ROWS, 0], np.asarray(u[:2 * N_PAY]), u[2 * N_PAY], u[2 * N_PAY + 1])
        S[STATE_ROWS, 0] = new
        return list(tx) + y

    blk = block_from_step("loop", step, STATE_ROWS, eng.N_S, rx_names + ("f_h", "f_e"),
                          tx_names + OUTPUTS)
    period = lin.sim.period_s
    n_b = channel_samples(scenario.measurement_channel, period)
    n_f = channel_samples(scenario.control_channel, period)
    links = tuple(Link(f"tx_b_{n}", f"rx_b_{n}", n_b) for n in PAYLOAD) + tuple(
        Link(f"tx_f_{n}", f"rx_f_{n}", n_f) for n in PAYLOAD)
    notes = [f"delays: measurement (slave -> master) {n_b}, control {n_f} samples (mean delay, no jitter)"]
    if scenario.controller.scheme == "tdpa":
        notes.append(f"tdpa is nonlinear: this is its base scheme {scenario.controller.tdpa_base!r} "
                     "with the passivity controller inactive (the observers feed nothing back); "
                     "see `bilateral stability` for its passivity observers")
    return LoopParts((blk,), links, period, tuple(notes), ports=world_ports(eng))
