"""The arm world's task-space two-port, linearised at a configuration ``q0``.

The loop linearised is the one :mod:`bilateral.analysis.arm_loop` linearises for the
margin: one sample of the arm world's own compiled chunk on the scenario's linear part
(no Coulomb or static friction, no stick band, no encoder quantum, the clutch engaged),
at rest at the slave's joint angles ``q0`` and the master's initial angles. As in the
1-D worlds (:mod:`bilateral.analysis.two_port_worlds`) the hand and the wall are not
part of the two-port: the hand's mass is left off the master's tip (it belongs to the
operator), and the port forces are held over the sample.

Ports. Per task-space axis ``c`` (x, y) of each arm's base frame, four ports
(:class:`~bilateral.analysis.loop_parts.Port`): ``f_h,c`` the operator's force on the
master's tip, ``f_e,c`` the slave's force on the environment (the environment pushes the
slave's tip with ``-f_e``), and the tips' velocities ``v = J(q) q'`` at ``t_k`` (the true
joint rates). The compiled sample has no force input of its own, so each port force
enters through the world's own tip loads with a *carrier* stiffness
``k_c = 1e-12 N/m``: the hand's spring ``k_c (x_int - x)`` with its intent moved by
``f / k_c`` (the profile input), the wall's ``k_c delta n`` with its line moved by
``f / k_c`` along the normal ``n = -+ e_c`` (push only: each sign of a force is its own
wall). The carrier adds a spring ``k_c`` to each port, an impedance ``k_c / w`` below
``1e-11 N s/m`` above 0.01 Hz: ten orders under the ports' own. With the state Jacobian
``A`` of :func:`~bilateral.analysis.arm_loop.sample_jacobian`, the port columns ``B``
(central differences, ``+-1 mN``) and ``C = [J_m(q_m0) 0; 0 J_s(q0)]`` on the joint
rates::

    s[k+1] = A s[k] + B f[k],   v[k] = C s[k],   Y(z) = C (zI - A)^-1 B     (v = Y f)

registered as the ``arm`` entry of :data:`~bilateral.analysis.loop_parts.WORLDS`, so
:func:`~bilateral.analysis.two_port.port_admittance` gives the 4-port and
:meth:`~bilateral.analysis.two_port.NPort.hybrid` the task-space hybrid matrix in 2x2
blocks, ``[f_h; -v_s] = H [v_m; f_e]`` (``f_h``, ``v_m``, ... each 2-vectors x, y).
Per axis, :meth:`~bilateral.analysis.two_port.NPort.select` keeps that axis's two ports
and leaves the other axis free (its forces 0): the per-axis two-port. The blocks'
off-diagonal entries are the axes' coupling (0 where ``J`` and ``M`` are diagonal at
``q0``, docs/arms.md).

At low frequency Table 2.1's modes give, per axis, the ideal (Hannaford 1989; thesis eq 8
with the scalings of eq 7, ``x_m = alpha x_s``, ``f_m = -beta f_s``)::

    H(0) = [[0, beta_c], [-1/alpha_c, 0]]

the differential mode's PD holding ``x_m - alpha x_s`` at 0 at rest, the common mode's
force servo ``f_m + beta f_s`` (the RFOBs, exact at rest: known viscous friction, no
acceleration) at 0.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import ConfigError
from .arm_loop import STEP, _rest_state, _step, linear_arm_scenario
from .loop_parts import Block, LoopParts, Port, register_world

CARRIER_STIFFNESS_N_PER_M = 1e-12  # the tip loads' spring that carries a port force (module doc)
PORT_FORCE_N = 1e-3                # the port forces' central-difference step
AXES = ("x", "y")
PORTS = (Port("master.x", "hand", "f_h_x", "v_m_x"), Port("master.y", "hand", "f_h_y", "v_m_y"),
         Port("slave.x", "wall", "f_e_x", "v_s_x"), Port("slave.y", "wall", "f_e_y", "v_s_y"))


def port_scenario(scenario, at: Sequence[float] | None = None):
    """The linear scenario of the two-port: :func:`linear_arm_scenario`, the hand a carrier.

    The hand and the wall are the two-port's terminations, not part of it (module docstring):
    the carriers are the built-in loads' springs, so a plug-in hand or wall (plugins/kinds.py)
    is replaced by the built-in one here (a plug-in wall enters the figures against the wall
    by its slopes, :func:`bilateral.plugins.law_slopes.wall_coefficients`).
    """
    from ..plugins.arm_world import builtin_loads

    return linear_arm_scenario(builtin_loads(scenario), at).with_changes({
        "operator.hand_mass_kg": 0.0, "operator.hand_damping_n_s_per_m": 0.0,
        "operator.hand_stiffness_n_per_m": CARRIER_STIFFNESS_N_PER_M})


def port_model(scenario, at: Sequence[float] | None = None, step: float = STEP) -> dict:
    """``A``, ``B``, ``C`` of the task-space 4-port at ``at`` (module docstring).

    ``step``: the state's central-difference step, relative to ``max(1, |s_r|)``.

    Returns
    -------
    dict
        ``a`` (n, n), ``b`` (n, 4), ``c`` (4, n) over the dynamic rows ``rows``;
        ``period_s``; ``at_rad`` (the slave's angles), ``master_rad``; ``jacobian_m``,
        ``jacobian_s`` (2, n_j) at them; ``fixed_point_residual``.
    """
    from ..plants.arm import forward_kinematics, jacobian
    from ..plants.tip_loads import TIP_WALL
    from ..sim.loop import allocate_record, run_tasks
    from ..worlds import arm as world

    sc = port_scenario(scenario, at)
    spec, P, s_star, inputs = _rest_state(sc)
    variant = world.VARIANTS[sc.slave.joints]
    n = s_star.size
    h = step * np.maximum(1.0, np.abs(s_star))
    cols = np.repeat(s_star[:, None], 2 * n + 1 + 8, axis=1)
    idx = np.arange(n)
    cols[idx, 1 + idx] += h
    cols[idx, 1 + n + idx] -= h
    P_batch = np.repeat(P, cols.shape[1], axis=1)
    per_column = [inputs] * cols.shape[1]
    shift = PORT_FORCE_N / CARRIER_STIFFNESS_N_PER_M
    tip_s = forward_kinematics(sc.slave.link_lengths_m, sc.slave.initial_angles_rad)
    wall = variant.rows["wall"].start
    px, py, nx, ny, k_row, d_row = (wall + o for o in TIP_WALL.offsets)
    for port in range(4):
        for side, sign in ((0, 1.0), (1, -1.0)):
            col = 2 * n + 1 + 2 * port + side
            axis = port % 2
            if port < 2:  # the hand's intent moved by f / k_c along the axis (profile rows 0, 1)
                prof = inputs[0].copy()
                prof[:, axis, 0] += sign * shift
                per_column[col] = (prof, inputs[1])
            else:  # the wall pushes the slave with -f_e: normal -sign e_c, its line f / k_c in
                normal = np.zeros(2)
                normal[axis] = -sign
                point = tip_s + shift * normal
                P_batch[[px, py, nx, ny, k_row, d_row], col] = (*point, *normal,
                                                                CARRIER_STIFFNESS_N_PER_M, 0.0)
    S = np.ascontiguousarray(cols)
    _step(spec, P_batch, S, per_column, sc.sim, allocate_record, run_tasks)
    a_full = (S[:, 1:1 + n] - S[:, 1 + n:1 + 2 * n]) / (2.0 * h)
    b_full = (S[:, 2 * n + 1::2] - S[:, 2 * n + 2::2]) / (2.0 * PORT_FORCE_N)
    eye = np.eye(n)
    keep = [r for r in range(n) if np.abs(a_full[r] - eye[r]).max() > 1e-9]
    dropped = np.setdiff1d(idx, keep)
    if dropped.size and np.abs(b_full[dropped]).max() > 1e-9:
        raise RuntimeError("arm_two_port: a port force moved a row the sample never changes")
    q_m, q_s = sc.master.initial_angles_rad, sc.slave.initial_angles_rad
    jac_m, jac_s = jacobian(sc.master.link_lengths_m, q_m), jacobian(sc.slave.link_lengths_m, q_s)
    c = np.zeros((4, len(keep)))
    for block, (dev, jac) in enumerate(((variant.master, jac_m), (variant.slave, jac_s))):
        for j, jr in enumerate(dev.joints):
            c[2 * block:2 * block + 2, keep.index(jr.v)] = jac[:, j]
    return {"a": a_full[np.ix_(keep, keep)], "b": b_full[keep], "c": c, "rows": keep,
            "period_s": sc.sim.period_s, "at_rad": list(q_s), "master_rad": list(q_m),
            "jacobian_m": jac_m, "jacobian_s": jac_s,
            "fixed_point_residual": float(np.abs(S[keep, 0] - s_star[keep]).max())}


def arm_parts_at(scenario, at: Sequence[float] | None = None, step: float = STEP) -> LoopParts:
    """The arm's 4-port as :class:`LoopParts` (one block, no links) at ``at``."""
    m = port_model(scenario, at, step)
    blk = Block("arm", m["a"], m["b"], m["c"], np.zeros((4, 4)), tuple(p.force for p in PORTS),
                tuple(p.velocity for p in PORTS), tuple(m["rows"]))
    q0 = ", ".join(f"{a:.4g}" for a in m["at_rad"])
    return LoopParts((blk,), (), m["period_s"], (f"linearised at the slave's q0 = ({q0}) rad",),
                     ports=PORTS)


@register_world("arm")
def arm_parts(scenario, operating_point: str = "rest") -> LoopParts:
    """The registry's entry: the 4-port at the slave's initial angles (nothing switches on
    contact: the operating point is ignored)."""
    return arm_parts_at(scenario)


def ideal_axis(scenario, axis: int) -> np.ndarray:
    """``[[0, beta_c], [-1/alpha_c, 0]]`` of axis ``axis`` (module docstring)."""
    ctrl = scenario.controller
    return np.array([[0.0, ctrl.force_scale[axis]], [-1.0 / ctrl.position_scale[axis], 0.0]])


def wall_transmitted(h4: np.ndarray, z_e: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """``n^T Z_t n``: the impedance felt along the wall's normal, from the 2x2-block H.

    The wall ``f_e = Z_e v_s`` with ``Z_e = z_e n n^T`` (it resists motion along its normal
    only) in ``[f_h; -v_s] = H [v_m; f_e]`` gives ``f_h = Z_t v_m``::

        Z_t = H_11 - H_12 Z_e (I + H_22 Z_e)^-1 H_21          (2x2 per frequency)
    """
    nn = np.outer(normal, normal)
    z_mat = np.asarray(z_e, dtype=complex)[:, None, None] * nn
    h11, h12, h21, h22 = h4[:, :2, :2], h4[:, :2, 2:], h4[:, 2:, :2], h4[:, 2:, 2:]
    v_s = -np.linalg.solve(np.eye(2) + h22 @ z_mat, h21)
    z_t = h11 + h12 @ z_mat @ v_s
    return np.einsum("i,fij,j->f", normal, z_t, normal)


def coupling(h4: np.ndarray) -> np.ndarray:
    """Per frequency, the largest ``|off-diagonal| / |diagonal|`` over H's four 2x2 blocks."""
    out = np.zeros(h4.shape[0])
    for r in (0, 2):
        for c in (0, 2):
            blk = np.abs(h4[:, r:r + 2, c:c + 2])
            diag = np.maximum(np.maximum(blk[:, 0, 0], blk[:, 1, 1]), 1e-300)
            out = np.maximum(out, np.maximum(blk[:, 0, 1], blk[:, 1, 0]) / diag)
    return out


def check_grid_points(n) -> int:
    """``--map N``: an integer in [2, 41], else one line naming ``--map``."""
    try:
        value = int(n)
    except (TypeError, ValueError):
        value = None
    if value is None or str(n).strip() != str(value) or not 2 <= value <= 41:
        raise ConfigError("--map", f"{n!r} grid points per joint", "an integer in [2, 41]")
    return value


def workspace_grid(scenario, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` angles each over the slave's first two joints' limits (the others as the
    scenario's): the centres of ``n`` equal cells, so that no point lies on a limit (a
    configuration on a limit is refused: the limits are open)."""
    lo, hi = scenario.slave.joint_lower_limits_rad, scenario.slave.joint_upper_limits_rad
    cells = (np.arange(n) + 0.5) / n
    return lo[0] + (hi[0] - lo[0]) * cells, lo[1] + (hi[1] - lo[1]) * cells
