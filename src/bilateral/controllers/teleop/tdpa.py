"""Time-domain passivity: passivity observers on both sides of the delayed channel, and controllers.

Each side counts the energy its controller force ``f`` exchanges with its device
over the samples, split by direction (Ryu, Kwon & Hannaford 2004; Ryu & Preusche
2007; Artigas et al. 2010, 2011)::

    E_in[k]  = E_in[k-1]  + T max(0, -f v)    energy the device puts into the network
    E_out[k] = E_out[k-1] + T max(0,  f v)    energy the network gives the device

and sends its ``E_in`` with every packet. The observer on the other side compares
what it has given out with what has arrived from across the channel::

    W[k] = E_in,remote(as received) - E_out[k]

which must stay >= 0 for the network (channel and both controllers) to be passive.
Where it would go negative the passivity controller adds a series damper,
``f' = f - alpha v`` with ``alpha = -W / (T v^2)`` (Ryu et al. 2004, eq 14), which
makes ``W[k] = 0`` exactly. Written as ``f' = f + W / (T v)``, it divides by ``v``
only where ``W`` would go negative, i.e. where ``T f v > E_in,remote - E_out[k-1] >= 0``:
there ``f v > 0``, so ``v != 0``, and ``f'`` lies between 0 and ``f`` (the controller
never reverses nor amplifies the force). So no velocity floor is needed (the field's
bug of an unguarded division by ``v``): the guard is this condition, and
``tests/test_teleop.py`` checks ``0 <= f' / f <= 1``. Should ``W`` already be negative
(never, with the controller on from the start) the force is at most removed.
The observers run on every scheme of the ``teleop`` world (``po_min_*`` metrics);
the controller acts only under ``tdpa``.

References
----------
Hannaford & Ryu, "Time-domain passivity control of haptic interfaces", IEEE TRA 18(1), 2002;
Ryu, Kwon & Hannaford, "Stable teleoperation with time-domain passivity control", IEEE TRA
20(2), 2004; Ryu & Preusche, "Stable bilateral control of teleoperators under time-varying
communication delay: time domain passivity approach", ICRA 2007; Artigas, Ryu, Preusche &
Hirzinger, "Network representation and passivity of delayed teleoperation systems", IROS
2011; Artigas et al., "Time domain passivity control for position-position teleoperation
architectures", Presence 19(5), 2010.
"""

from __future__ import annotations

from numba import njit

from .pf import pf_master, pf_master_force, pf_slave, pf_slave_force
from .pp import pp_master, pp_master_force, pp_slave, pp_slave_force
from .scheme import P_DAMP_M, P_DAMP_S, P_KD, P_KF, P_KP, P_TDPA_PF, LawChoice, Scheme


@njit(inline="always", cache=True)
def passivity_step(on, period, e_in_prev, e_out_prev, e_in_remote, f, v):
    """Observer and controller of one side at one sample.

    Parameters
    ----------
    on : float
        1.0: apply the controller; 0.0: observe only.
    period : float
        ``T``, s.
    e_in_prev, e_out_prev : float
        This side's energies after the previous sample, J.
    e_in_remote : float
        The other side's ``E_in`` as last received, J.
    f, v : float
        The controller's force (N) and the device velocity (m/s).

    Returns
    -------
    f_new, e_in, e_out, w, alpha : float
        Force to apply, the updated energies, the observed energy ``W`` after the
        controller, and the equivalent damping ``(f - f_new) / v`` added (N s/m).
    """
    p = f * v
    w_free = e_in_remote - (e_out_prev + period * (p if p > 0.0 else 0.0))
    need = (on > 0.5) & (w_free < 0.0) & (p > 0.0)
    v_safe = v if need else 1.0
    f_pc = f + w_free / (period * v_safe)
    f_pc = f_pc if f_pc * f >= 0.0 else 0.0
    f_new = f_pc if need else f
    alpha = (f - f_new) / v_safe if need else 0.0
    p_new = f_new * v
    e_out = e_out_prev + period * (p_new if p_new > 0.0 else 0.0)
    e_in = e_in_prev + period * (-p_new if p_new < 0.0 else 0.0)
    return f_new, e_in, e_out, e_in_remote - e_out, alpha


@njit(inline="always", cache=True)
def tdpa_master(p, c, s, i, st, x, v, f_own, x_rx, v_rx, a_rx, f_rx, w_rx, friction_rx):
    """The master law in the house's signature (:mod:`.scheme`): pp's or pf's
    (``controller.tdpa_base``), which the passivity controller then limits."""
    f_pp = pp_master_force(p[c + P_KP, i], p[c + P_KD, i], p[c + P_DAMP_M, i], x, v, x_rx, v_rx)
    f_pf = pf_master_force(p[c + P_KF, i], p[c + P_DAMP_M, i], v, f_rx)
    return (f_pf if p[c + P_TDPA_PF, i] > 0.5 else f_pp), 0.0


@njit(inline="always", cache=True)
def tdpa_slave(p, c, s, i, st, x, v, f_own, x_rx, v_rx, a_rx, f_rx, w_rx, friction_rx):
    """The slave law in the house's signature: pp's or pf's, as on the master."""
    f_pp = pp_slave_force(p[c + P_KP, i], p[c + P_KD, i], p[c + P_DAMP_S, i], x, v, x_rx, v_rx)
    f_pf = pf_slave_force(p[c + P_KP, i], p[c + P_KD, i], x, v, x_rx, v_rx)
    return (f_pf if p[c + P_TDPA_PF, i] > 0.5 else f_pp), 0.0


# the scheme's record (collected in params.RECORDS): its fields, linearity, gain labels
# nonlinear: the passivity controller switches (no exact margin; its observers instead)
SCHEME = Scheme(
    name="tdpa", title="time-domain passivity on pp or pf", linear=False,
    fields=("position_gain_n_per_m", "velocity_gain_n_s_per_m", "master_damping_n_s_per_m",
            "slave_damping_n_s_per_m", "force_reflection_gain", "tdpa_base", "tdpa_controller"),
    gain_labels=(("position_gain_n_per_m", "K_p"), ("velocity_gain_n_s_per_m", "K_d"),
                 ("master_damping_n_s_per_m", "B_m"), ("slave_damping_n_s_per_m", "B_s"),
                 ("force_reflection_gain", "K_f")),
    master=tdpa_master, slave=tdpa_slave, passivity=True,
    # the compiled selection reuses pf's or pp's outputs (computed for their own codes) rather
    # than a second copy of each law: the laws above, as a choice (the same bits)
    choice=LawChoice(P_TDPA_PF, high=(pf_master, pf_slave), low=(pp_master, pp_slave)))
