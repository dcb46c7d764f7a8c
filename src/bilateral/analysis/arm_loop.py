"""The arm world linearised at a configuration ``q0``: its exact discrete force-gain margin.

As :mod:`bilateral.analysis.two_port_worlds` and :mod:`~bilateral.analysis.multilateral_loop`
do for the other worlds, the loop is not modelled a second time: the map linearised is one
sample of the arm world's own compiled chunk (:mod:`bilateral.worlds.arm`: sensing, both
arms' kinematics, Table 2.1 per task axis, the joint actuation by ``J⁻¹`` and the joint
DOBs, the coupled physics over its sub-steps), on the scenario's linear part: no Coulomb
or static friction, no stick band (viscous friction at every speed, no joint ever held),
no encoder quantum, the wall left out, the hand's intent held at the
master's tip, the clutch engaged. At rest at ``q0`` (the slave's joint angles; the master
at its initial angles) every state is an equilibrium of Table 2.1 (``x_m - x_m,0 = x_s -
x_s,0 = 0``), and the sample map ``s[k+1] = F(s[k])`` has the Jacobian

    A(K_f) = ∂F/∂s (s*),

taken by central differences of the compiled sample (each perturbed state one single run
of one sample, the engine's own arithmetic; truncation error
``O(h²)`` of the arm's trigonometry, below 1e-9 of an entry at ``h = 1e-6``). Rows the
sample never changes (the clutch's engage offsets and flags: constants of a run, each row
``e_r`` of ``A`` and so an eigenvalue 1 that is an offset of the equilibrium, not a motion)
are removed first.

The margin: the loop is Schur stable iff ``ρ(A) < 1``; the force gain ``K_f`` of Table 2.1
is the gain that destabilises it (the RFOB's estimate fed back through the task inertia,
docs/arms.md), so the exact discrete margin is the smallest ``K_f* > 0`` with
``ρ(A(K_f*)) = 1``, found by bisection on ``ρ`` (the loop is linear in ``K_f`` through
``K3 = -K_f / M_task``, and ``ρ`` is continuous in it): upwards from the scenario's ``K_f``
where the loop is stable there, downwards where it is not, reported with the gain ratio
``K_f* / K_f``. Without force feedback (``K_f = 0``) the common mode is only held by the
hand, and one eigenvalue sits at 1 (neutral): the search never starts from 0. The margin
depends on ``q0`` through ``J(q0)`` and ``M(q0)`` (:func:`arm_margin_map`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import ConfigError

STEP = 1e-6            # central-difference step, relative to max(1, |s_r|)
K_F_CEILING = 1000.0   # the schema's upper bound of controller.force_gain


def linear_arm_scenario(scenario, at: Sequence[float] | None = None):
    """``scenario`` reduced to its linear part at rest, the slave at ``at`` (rad) if given."""
    changes: dict = {"environment.enabled": False, "operator.clutch_times_s": [],
                     "sim.duration_s": 10 * scenario.sim.period_s}
    for arm in ("master", "slave"):
        n = scenario.sections[arm].joints
        changes.update({f"{arm}.coulomb_n_m": [0.0] * n, f"{arm}.static_n_m": [0.0] * n,
                        f"{arm}.encoder_resolution_rad": 0.0})
    n_points = len(scenario.operator.waypoint_times_s)
    changes.update({"operator.waypoint_dx_m": [0.0] * n_points,
                    "operator.waypoint_dy_m": [0.0] * n_points})
    n_ref = len(scenario.reference.times_s)
    changes.update({f"reference.joint{j}_rad": [0.0] * n_ref for j in range(3)})
    if at is not None:
        at = [float(a) for a in at]
        if len(at) != scenario.slave.joints:
            raise ConfigError("--at", f"{len(at)} angles for a slave of {scenario.slave.joints} "
                              "joints", f"{scenario.slave.joints} comma-separated angles in rad")
        lower, upper = scenario.slave.joint_lower_limits_rad, scenario.slave.joint_upper_limits_rad
        if any(not lo <= a <= hi for a, lo, hi in zip(at, lower, upper, strict=True)):
            raise ConfigError("--at", f"{at} is beyond the slave's joint limits",
                              "within " + ", ".join(f"[{lo:g}, {hi:g}]" for lo, hi in
                                                    zip(lower, upper, strict=True)) + " rad")
        changes["slave.initial_angles_rad"] = at
    return scenario.with_changes(changes)


def _rest_state(scenario):
    """``(spec, P, S*, inputs)``: the arrays of one element after its first sample at rest."""
    from ..plugins.arm_world import world_for
    from ..sim.loop import allocate_record, run_tasks

    # the compiled sample of the world built for the scenario's plug-in hand and wall (the
    # package's own without): a plug-in's law is linearised as the built-in's is
    world = world_for([scenario])
    a = world.assemble_arm([scenario])
    spec = world.LOOPS[a["variant"].ns]
    # no stick band (the schema's stick velocity is > 0): at exact rest a joint whose drive is
    # exactly 0 counts as stuck and is held (Karnopp), which erased the perturbed velocity of
    # such a joint (e.g. the last joint's, whose drive is its own Coriolis term, 0 there) and
    # the coupling through M(q); the linear part keeps the viscous term at every speed and
    # never sticks, as the 1-D worlds' two-port
    for band in ("arm_m", "arm_s"):
        a["P"][a["variant"].rows[band].stick_v] = 0.0
    S = a["S"].copy()
    inputs = (np.ascontiguousarray(a["profiles"][:, :, :1]), a["profile_row"])
    _step(spec, a["P"], S, inputs, scenario.sim, allocate_record, run_tasks)  # the clutch engages
    return spec, a["P"], S[:, 0].copy(), inputs


def _step(spec, P, S, inputs, sim, allocate_record, run_tasks) -> None:
    """One sample (k = 0) of every column of ``S``, in place, each as a single run.

    Column by column through the single-run path (the loop a one-element ``simulate``
    runs): the same arithmetic as a batch (the engine's construction), without compiling
    the batched path for an analysis (its cold compile is the arm world's longest).
    ``inputs``: the profiles every column reads, or a list of them, one per column.
    """
    cfg = (sim.period_s, sim.substeps, 1, sim.runaway_position_m, sim.runaway_velocity_m_s, 0, 1)
    for b in range(S.shape[1]):
        column = np.ascontiguousarray(S[:, b:b + 1])
        status = (allocate_record(len(spec.record_rows), 1, 1), spec.record_rows,
                  np.zeros(1, dtype=np.int64), np.full(1, -1, dtype=np.int64), np.zeros(1),
                  np.zeros(1, dtype=np.int64))
        column_inputs = inputs[b] if isinstance(inputs, list) else inputs
        run_tasks(spec, np.ascontiguousarray(P[:, b:b + 1]), column, column_inputs, cfg, status)
        if status[2].any():
            raise RuntimeError("arm_loop: a perturbed sample failed its health check")
        S[:, b] = column[:, 0]


def sample_jacobian(scenario, at: Sequence[float] | None = None) -> dict:
    """The Jacobian of one sample of the arm world at rest at ``at`` (module docstring).

    Returns
    -------
    dict
        ``a`` (n, n) over the dynamic rows, ``rows`` (their indices in the world's state),
        ``fixed_point_residual`` (max |F(s*) - s*| over them: 0 up to rounding at rest),
        ``spectral_radius``.
    """
    from ..sim.loop import allocate_record, run_tasks

    sc = linear_arm_scenario(scenario, at)
    spec, P, s_star, inputs = _rest_state(sc)
    n = s_star.size
    h = STEP * np.maximum(1.0, np.abs(s_star))
    cols = np.repeat(s_star[:, None], 2 * n + 1, axis=1)
    idx = np.arange(n)
    cols[idx, 1 + idx] += h
    cols[idx, 1 + n + idx] -= h
    S = np.ascontiguousarray(cols)
    P_batch = np.repeat(P, 2 * n + 1, axis=1)
    _step(spec, P_batch, S, inputs, sc.sim, allocate_record, run_tasks)
    a_full = (S[:, 1:1 + n] - S[:, 1 + n:]) / (2.0 * h)
    # constants of the run: rows whose next value is their value whatever the state (row r
    # of A is e_r: a left eigenvector of eigenvalue 1, an offset and not a motion)
    eye = np.eye(n)
    keep = [r for r in range(n) if np.abs(a_full[r] - eye[r]).max() > 1e-9]
    a = a_full[np.ix_(keep, keep)]
    residual = float(np.abs(S[keep, 0] - s_star[keep]).max())
    rho = float(np.abs(np.linalg.eigvals(a)).max())
    return {"a": a, "rows": keep, "fixed_point_residual": residual, "spectral_radius": rho}


def arm_margin(scenario, at: Sequence[float] | None = None, bisections: int = 40) -> dict:
    """The exact discrete force-gain margin of the arm world at ``at`` (module docstring).

    Returns
    -------
    dict
        ``at_rad`` (the slave's angles), ``force_gain`` (K_f of the scenario),
        ``spectral_radius`` at it, ``stable``, ``force_gain_margin`` (K_f*: the loop is Schur
        below it, down to the scenario's K_f; ``inf`` if it stays Schur up to the schema's
        bound :data:`K_F_CEILING`, 0 if no gain above 1e-6 K_f is), ``gain_ratio`` (K_f*/K_f).
    """
    at = list(scenario.slave.initial_angles_rad if at is None else at)
    k_f = scenario.controller.force_gain

    def rho(gain: float) -> float:
        return sample_jacobian(scenario.with_changes({"controller.force_gain": gain}), at)[
            "spectral_radius"]

    rho_now = rho(k_f)
    out = {"at_rad": at, "force_gain": k_f, "spectral_radius": rho_now, "stable": rho_now < 1.0}
    if rho_now < 1.0:  # stable at K_f: double until unstable (or the schema's bound)
        lo, hi = k_f, max(2.0 * k_f, 1e-3)
        while rho(hi) < 1.0:
            if hi >= K_F_CEILING:
                out.update(force_gain_margin=math.inf, gain_ratio=math.inf)
                return out
            lo, hi = hi, min(2.0 * hi, K_F_CEILING)
    else:  # unstable at K_f: halve until stable (none above 1e-6 K_f: no margin)
        lo, hi = 0.5 * k_f, k_f
        while rho(lo) >= 1.0:
            if lo < 1e-6 * max(k_f, 1e-3):
                out.update(force_gain_margin=0.0, gain_ratio=0.0)
                return out
            lo, hi = 0.5 * lo, lo
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if rho(mid) < 1.0 else (lo, mid)
    margin = 0.5 * (lo + hi)
    out.update(force_gain_margin=margin, gain_ratio=margin / k_f if k_f > 0 else math.inf)
    return out


def arm_margin_map(scenario, q1: np.ndarray, q2: np.ndarray, bisections: int = 12,
                   progress: bool = False) -> np.ndarray:
    """``K_f*`` over a grid of the slave's first two joint angles (other joints as the scenario's).

    Shape ``(len(q2), len(q1))``; NaN where the configuration is refused (a joint limit);
    ``progress``: a bar on a terminal (:class:`bilateral.progress.Progress`).
    """
    from ..progress import Progress

    rest = list(scenario.slave.initial_angles_rad[2:])
    grid = np.full((len(q2), len(q1)), np.nan)
    with Progress(len(q1) * len(q2), lambda d, _t: f"{d:.0f} configurations", "margin map",
                  enabled=progress) as bar:
        for i, b in enumerate(q2):
            for j, a in enumerate(q1):
                try:
                    grid[i, j] = arm_margin(scenario, [a, b, *rest], bisections)["force_gain_margin"]
                except (ConfigError, RuntimeError):
                    pass
                bar.update(i * len(q1) + j + 1)
    return grid


def parse_at(text: str) -> list[float]:
    """``--at "0.5,1.2"`` as angles in rad; one line naming ``--at`` if it is not numbers."""
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError("--at", f"{text!r} is not comma-separated numbers",
                          "the slave's joint angles in rad, e.g. 0.5,1.2") from None
    if not values or not all(math.isfinite(v) and abs(v) <= math.pi for v in values):
        raise ConfigError("--at", f"{text!r}", "angles in [-3.14159, 3.14159] rad, e.g. 0.5,1.2")
    return values


def print_arm_stability(scenario, at: Sequence[float] | None, as_json: bool) -> int:
    """What ``bilateral stability NAME --at q0`` prints for an arm scenario."""
    import json

    m = arm_margin(scenario, at)
    if as_json:
        print(json.dumps({"scenario": scenario.name, "world": scenario.world, "analysis":
                          "exact discrete force-gain margin, linearised at q0",
                          **{k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                             for k, v in m.items()}}, indent=2))
        return 0
    q0 = ", ".join(f"{a:.4g}" for a in m["at_rad"])
    print(f"{scenario.name}: linearised at the slave's q0 = ({q0}) rad, the master at its "
          "initial angles, at rest (no friction, quantum or wall)")
    print(f"  spectral radius of one sample at K_f = {m['force_gain']:g}: "
          f"{m['spectral_radius']:.6f} ({'stable' if m['stable'] else 'UNSTABLE'})")
    margin = m["force_gain_margin"]
    print("  force-gain margin: " + ("none below the schema's bound (stable up to K_f = "
                                     f"{K_F_CEILING:g})" if math.isinf(margin) else
                                     f"K_f* = {margin:.4g} ({m['gain_ratio']:.3g} x K_f)"))
    return 0
