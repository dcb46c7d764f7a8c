"""Stability of position control under delay: the thesis's test and the exact one.

Two models of the closed loop of §3.1 are analysed.

**The thesis's model (eq 66).** The thesis replaces the estimate by the delayed
slave itself, ``x_hat_s(t - D_c) -> x_s(t - D_c)``, which gives the delay system
``x' = A1 x + A2 x(t - D_c)`` of eq 67 with (the gains of eqs 63 and 65 are
current gains, so every one of them carries ``b = K_n/M_n``; errata E15)::

    A1 = [[0, 1], [-b K_P, -b K_D]],   A2 = [[0, 0], [-b K_Pc, -b K_Dc]]

Its test (eq 68; errata E16): ``A1 + A2`` Hurwitz and positive definite ``P, S, R``
with ``A1' P + P A1 + P A2 S^-1 A2' P + S + R = 0``. With ``R > 0`` free this is the
strict Riccati inequality, and by a Schur complement the linear matrix inequality::

    [[A1' P + P A1 + S, P A2], [A2' P, -S]] < 0,   P > 0, S > 0

a Lyapunov-Krasovskii certificate of stability for *every* constant delay. Its
characteristic quasi-polynomial is ``s^2 + b K_D s + b K_P + b (K_Dc s + K_Pc) e^(-s D_c)``.

**The loop that is really built.** With ``x~(t) = x_s(t + D_c)`` the loop has one
delay, the round trip ``T_rt = D_m + D_c``, and five states (slave position and
velocity, the estimator's integrated model current, and the network DOB's two
corrections). For a nominal slave (ideal DOB) and exact velocities its
characteristic quasi-polynomial is ``p0(s) + p1(s) e^(-s T_rt)`` with::

    p0 = (s^2 + b K_D s + b K_P)(s^3 + g s^2 + g b k_d s + g b k_p)
    p1 = b s^3 (K_Dc s + K_Pc),     k_p = K_P + K_Pc,  k_d = K_D + K_Dc

(``g``: the network-observer cut-off). The exact tests of ``p0 + p1 e^(-s tau)``
(delay-independence, delay margin) are in :mod:`bilateral.analysis.delay_margin`;
the stability map over two parameters in :mod:`bilateral.analysis.stability_map`.

Every test is an entry of :data:`TESTS`: a function of a scenario returning a
:class:`Verdict` (its findings in ``head``, its verdict in ``stable``,
``delay_independent``, ``delay_margin_s``). Adding a test is writing
``check_NAME(scenario) -> Verdict`` and adding it to :data:`TESTS`; ``bilateral
stability`` prints and exports it unchanged. The master's local force loop through
the environment (§3.2, errata E20; :mod:`bilateral.analysis.force_loop`) is two such
tests, with the delayed force and with the estimated force.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import numpy as np

from ..controllers.network_position import b_of
from .delay_margin import (
    crossing_frequencies,
    delay_margin,
    is_hurwitz,
    is_hurwitz_poly,
    sup_ratio,
)
from .delay_verdict import Verdict  # noqa: F401 (the record of its tests, imported from here too)


# -- the two models ---------------------------------------------------------------------
def thesis_matrices(kpc: float, kdc: float, kp: float, kd: float, b: float) -> tuple[np.ndarray, np.ndarray]:
    """``A1, A2`` of eq 66 with the factor ``b`` (errata E15); pass ``b = 1`` for the printed form."""
    a1 = np.array([[0.0, 1.0], [-b * kp, -b * kd]])
    a2 = np.array([[0.0, 0.0], [-b * kpc, -b * kdc]])
    return a1, a2


def thesis_quasipolynomial(kpc, kdc, kp, kd, b) -> tuple[np.ndarray, np.ndarray]:
    """``p0, p1`` of eq 66: ``s^2 + b K_D s + b K_P`` and ``b (K_Dc s + K_Pc)``, delay ``D_c``."""
    return np.array([1.0, b * kd, b * kp]), np.array([b * kdc, b * kpc])


def real_loop_quasipolynomial(kpc, kdc, kp, kd, b, g) -> tuple[np.ndarray, np.ndarray]:
    """``p0, p1`` of the loop that is built (module docstring), delay ``T_rt = D_m + D_c``."""
    local = np.array([1.0, b * kd, b * kp])
    estimator = np.array([1.0, g, g * b * (kd + kdc), g * b * (kp + kpc)])
    p0 = np.polymul(local, estimator)
    p1 = b * np.polymul([1.0, 0.0, 0.0, 0.0], [kdc, kpc])
    return p0, p1


def real_loop_matrices(kpc, kdc, kp, kd, b, g) -> tuple[np.ndarray, np.ndarray]:
    """``A1, A2`` of the built loop, states ``[x~, v~, xi, dv, dx]``, delay ``T_rt``.

    ``x~ = x_s(t + D_c)``, ``xi = ∫ b u`` (the model velocity), ``dv' = g (xi - v_d - dv)``,
    ``dx' = dv``, ``x_hat = x~(t - T_rt) + dx``, ``v_hat = v~(t - T_rt) + dv``,
    ``i_c = -K_Pc x_hat - K_Dc v_hat`` (reference removed).
    """
    kp_t, kd_t = kp + kpc, kd + kdc
    a1 = np.zeros((5, 5))
    a2 = np.zeros((5, 5))
    a1[0, 1] = 1.0
    # v~' = b (i_c - K_P x~ - K_D v~)
    a1[1, 0], a1[1, 1], a1[1, 3], a1[1, 4] = -b * kp, -b * kd, -b * kdc, -b * kpc
    a2[1, 0], a2[1, 1] = -b * kpc, -b * kdc
    # xi' = b (i_c - K_P x_hat - K_D v_hat) = -b (k_p x_hat + k_d v_hat)
    a1[2, 3], a1[2, 4] = -b * kd_t, -b * kp_t
    a2[2, 0], a2[2, 1] = -b * kp_t, -b * kd_t
    # dv' = g (xi - v~(t - T_rt) - dv)
    a1[3, 2], a1[3, 3] = g, -g
    a2[3, 1] = -g
    a1[4, 3] = 1.0
    return a1, a2


def lmi_delay_independent(a1: np.ndarray, a2: np.ndarray) -> dict:
    """Feasibility of eq 68 as the LMI ``[[A1'P + PA1 + S, PA2], [A2'P, -S]] < 0``, ``P, S > 0``.

    The LMI is homogeneous, so strict feasibility is tested as ``P >= I``,
    ``S >= I``, ``LMI <= -I`` after scaling the matrices to unit norm
    (``cvxpy`` with the bundled Clarabel solver).

    Returns
    -------
    dict
        ``feasible``: True only for a certificate verified on the unscaled matrices,
        False if the solver proves infeasibility, None otherwise (inaccurate or
        failed solve); ``status``: the solver status.
    """
    import cvxpy as cp

    n = a1.shape[0]
    scale = max(np.abs(a1).max(), np.abs(a2).max(), 1.0)
    m1, m2 = a1 / scale, a2 / scale   # same feasibility: (P, S) for (A/c) is (P, c S) for A
    P = cp.Variable((n, n), symmetric=True)
    S = cp.Variable((n, n), symmetric=True)
    block = cp.bmat([[m1.T @ P + P @ m1 + S, P @ m2], [m2.T @ P, -S]])
    eye = np.eye(n)
    cons = [P >> eye, S >> eye, 0.5 * (block + block.T) << -np.eye(2 * n) * 1e-6]
    prob = cp.Problem(cp.Minimize(cp.trace(P) + cp.trace(S)), cons)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "solution may be inaccurate": checked below instead
            prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as err:  # pragma: no cover - solver breakdown
        return {"feasible": None, "status": f"solver error: {err}"}
    status = str(prob.status)
    if status == cp.INFEASIBLE:
        return {"feasible": False, "status": status}
    if P.value is not None and S.value is not None:
        # verify the certificate on the unscaled matrices rather than trust the status
        # (P, S) certifies (A1/c, A2/c) exactly when (P, c S) certifies (A1, A2)
        p_val, s_val = P.value, scale * S.value
        lmi = np.block([[a1.T @ p_val + p_val @ a1 + s_val, p_val @ a2], [a2.T @ p_val, -s_val]])
        ok = (np.linalg.eigvalsh(0.5 * (lmi + lmi.T)).max() < 0
              and np.linalg.eigvalsh(p_val).min() > 0 and np.linalg.eigvalsh(s_val).min() > 0)
        if ok:
            return {"feasible": True, "status": status}
    return {"feasible": None, "status": status}


# -- verdicts: the record of one test (delay_verdict.py) ------------------------------------


def gains_of(scenario) -> dict:
    """Controller gains, ``b`` and delays of a network-world scenario (worst-case delays)."""
    c = scenario.controller
    return {
        "kpc": c.position_gain_a_per_m, "kdc": c.velocity_gain_a_s_per_m,
        "kp": c.convergence_position_gain_a_per_m, "kd": c.convergence_velocity_gain_a_s_per_m,
        "b": b_of(scenario.estimators), "g": c.network_observer_cutoff_rad_s,
        "control_delay_s": scenario.control_channel.max_delay_s,
        "measurement_delay_s": scenario.measurement_channel.max_delay_s,
    }


def _exact(test, model, delay_s, p0, p1, extra=None) -> Verdict:
    p0_ok, p0_top = is_hurwitz_poly(p0)
    ratio, w_at = sup_ratio(p0, p1)
    margin = delay_margin(p0, p1)
    crossings = crossing_frequencies(p0, p1)
    independent = bool(p0_ok and crossings.size == 0
                       and abs(np.polyval(p1, 0.0)) < abs(np.polyval(p0, 0.0)))
    if independent:
        margin = math.inf
    details = {"p0": p0, "p1": p1, "p0_hurwitz": p0_ok, "p0_max_real_part": p0_top,
               "sup_abs_p1_over_p0": ratio, "sup_at_rad_s": w_at,
               "crossing_frequencies_rad_s": crossings}
    details.update(extra or {})
    head = f"p0 Hurwitz {p0_ok}, sup|p1/p0| = {ratio:.3g} at {w_at:.4g} rad/s"
    return Verdict(test, model, delay_s, bool(margin > delay_s), independent, margin, details, head)


def check_thesis_lmi(scenario) -> Verdict:
    """Eqs 66-68 as the thesis states them (with b): Hurwitz checks and the LMI."""
    g = gains_of(scenario)
    a1, a2 = thesis_matrices(g["kpc"], g["kdc"], g["kp"], g["kd"], g["b"])
    h1, t1 = is_hurwitz(a1)
    h12, t12 = is_hurwitz(a1 + a2)
    lmi = lmi_delay_independent(a1, a2)
    feasible = lmi["feasible"]
    # the LMI is sufficient only: infeasible means "no certificate", not "unstable"
    stable = True if (feasible and h12) else (False if not h12 else None)
    return Verdict("thesis_lmi", "eq 66 (x_hat replaced by x_s, gains with b), eq 68 as an LMI",
                   g["control_delay_s"], stable, True if (feasible and h12) else None, None,
                   {"A1": a1, "A2": a2, "A1_hurwitz": h1, "A1_max_real_part": t1,
                    "A1_plus_A2_hurwitz": h12, "A1_plus_A2_max_real_part": t12,
                    "lmi_feasible": feasible, "lmi_status": lmi["status"]},
                   f"A1 Hurwitz {h1}, A1+A2 Hurwitz {h12}, LMI of eq 68 "
                   + {True: "feasible (certificate)", False: "infeasible (no certificate)",
                      None: f"not solved ({lmi['status']})"}[feasible])


def check_thesis_exact(scenario) -> Verdict:
    """The exact delay margin of the eq-66 model (gains with b), at delay D_c."""
    g = gains_of(scenario)
    p0, p1 = thesis_quasipolynomial(g["kpc"], g["kdc"], g["kp"], g["kd"], g["b"])
    return _exact("thesis_exact", "eq 66 (x_hat replaced by x_s, gains with b), exact", g["control_delay_s"],
                  p0, p1)


def check_thesis_printed_exact(scenario) -> Verdict:
    """The exact delay margin of eq 66 exactly as printed (gains without b), at delay D_c."""
    g = gains_of(scenario)
    p0, p1 = thesis_quasipolynomial(g["kpc"], g["kdc"], g["kp"], g["kd"], 1.0)
    return _exact("thesis_printed_exact", "eq 66 as printed (no factor b), exact", g["control_delay_s"],
                  p0, p1)


def check_real_loop(scenario) -> Verdict:
    """The exact test of the built loop (nominal slave, exact velocities), at T_rt = D_m + D_c."""
    g = gains_of(scenario)
    p0, p1 = real_loop_quasipolynomial(g["kpc"], g["kdc"], g["kp"], g["kd"], g["b"], g["g"])
    a1, a2 = real_loop_matrices(g["kpc"], g["kdc"], g["kp"], g["kd"], g["b"], g["g"])
    lmi = lmi_delay_independent(a1, a2)
    return _exact("real_loop", "the built loop: slave + network DOB + PD, one round-trip delay",
                  g["control_delay_s"] + g["measurement_delay_s"], p0, p1,
                  {"lmi_feasible_on_built_loop": lmi["feasible"], "lmi_status_on_built_loop": lmi["status"]})


def check_discrete_loop(scenario) -> Verdict:
    """The exact discrete-time test of the loop as it runs (filters, DOBs, sampling), at T_rt."""
    from .discrete_loop import discrete_margin

    g = gains_of(scenario)
    r = discrete_margin(scenario)
    margin = math.inf if r["delay_independent"] else r["margin_s"]
    delay = g["control_delay_s"] + g["measurement_delay_s"]
    return Verdict("discrete_loop", "the loop as it runs at the sample rate, linear part of the plants "
                   "(velocity filter, DOBs, true mass and force constant)", delay,
                   bool(margin > delay), r["delay_independent"], margin,
                   {k: v for k, v in r.items() if k not in ("margin_s",)},
                   f"slave alone stable {r['slave_schur']}, master alone stable {r['master_schur']}, "
                   f"stable without delay {r['stable_without_delay']}, sup|L0| = {r['sup_loop_gain']:.3g}")


def _wall_slope(scenario) -> float:
    """The stiffness the force loop's model used (a measured table's local slope, 1 cm deep)."""
    from .local_wall import local_wall

    return local_wall(scenario, "the force loop's delay margin")[0]


def check_force_loop_delayed(scenario) -> Verdict:
    """The master's local force loop through the environment with the delayed force (E20), at T_rt."""
    from .force_loop import scenario_force_loop

    qp = scenario_force_loop(scenario, "delayed")
    return _exact("force_loop_delayed", "local force loop (eqs 77-78): hand, master, round trip, "
                  "environment, delayed slave force (E20)", qp.delay_s, qp.p0, qp.p1,
                  {"environment_stiffness_n_per_m": _wall_slope(scenario)})


def check_force_loop_estimated(scenario) -> Verdict:
    """The same loop with the estimated force K̂ x̂_e (eq 79, converged K̂ = K_e): no delay in it."""
    from .force_loop import scenario_force_loop

    qp = scenario_force_loop(scenario, "estimated")
    delay = scenario.control_channel.max_delay_s + scenario.measurement_channel.max_delay_s
    return _exact("force_loop_estimated", "force loop with the estimated force K̂ x̂_e (eq 79): "
                  "the round trip is not in it", delay, qp.p0, np.zeros(1),
                  {"environment_stiffness_n_per_m": _wall_slope(scenario)})


TESTS: dict[str, Callable] = {
    "thesis_lmi": check_thesis_lmi,
    "thesis_exact": check_thesis_exact,
    "thesis_printed_exact": check_thesis_printed_exact,
    "real_loop": check_real_loop,
    "discrete_loop": check_discrete_loop,
    # force under delay (thesis §3.2)
    "force_loop_delayed": check_force_loop_delayed,
    "force_loop_estimated": check_force_loop_estimated,
}


FORCE_TESTS = ("force_loop_delayed", "force_loop_estimated")


def check_compiled_free(scenario) -> Verdict:
    """The exact discrete test of the loop as compiled (plug-ins included), in free motion."""
    from .network_loop import compiled_verdict

    return compiled_verdict(scenario, contact=False)


def check_compiled_contact(scenario) -> Verdict:
    """The same, in contact with the scenario's wall 1 cm deep (its law's local slope)."""
    from .network_loop import compiled_verdict

    return compiled_verdict(scenario, contact=True)


# the tests of a scenario that names a plug-in (its blocks are not the ones TESTS model)
COMPILED_TESTS: dict[str, Callable] = {
    "compiled_loop_free": check_compiled_free,
    "compiled_loop_contact": check_compiled_contact,
}


def _plugin_reasons(scenario) -> dict[str, str]:
    """Every test of :data:`TESTS` for a scenario that names a plug-in, with the reason."""
    from ..plugins.kinds import references

    named = references(scenario)
    if not named:
        return {}
    which = ", ".join(f"{key} = {ref!r}" for key, ref in named)
    why = (f"models the built-in blocks (eqs 59-68, 77-79, or their kernels by name), not the "
           f"plug-in ({which}); compiled_loop_* linearise the compiled loop instead")
    out = dict.fromkeys(TESTS, why)
    if not scenario.environment.enabled:
        out["compiled_loop_contact"] = "environment.enabled = false: the scenario has no wall"
    return out


def not_applicable(scenario) -> dict[str, str]:
    """The tests of :data:`TESTS` that say nothing about this scenario, each with the reason.

    A scenario that names a plug-in (``controller.law``, ``environment.model``,
    ``operator.model``) is analysed by :data:`COMPILED_TESTS` (:mod:`.network_loop`: the
    Jacobians of the compiled sample of the variant that runs it); every test of
    :data:`TESTS` models the built-in blocks and is not applicable to it, and so is the
    contact test without a wall.

    The force-loop tests analyse the master's force loop through the hand (§3.2): a
    master driven by a position reference (``master_drive.mode = 'reference'``) or one
    without force feedback closes no such loop, so their verdicts would describe a loop
    the run does not have.
    """
    plugged = _plugin_reasons(scenario)
    if plugged:
        return plugged
    mode = scenario.master_drive.mode
    if mode != "hand":
        why = (f"master_drive.mode = {mode!r}: the master follows a position reference, no "
               "force loop closes through the hand")
    elif scenario.force.feedback == "none":
        why = "force.feedback = 'none': no force is fed back to the master"
    else:
        return {}
    return dict.fromkeys(FORCE_TESTS, why)


def stability_report(scenario, tests: list[str] | None = None) -> list[Verdict]:
    """Run the named tests on a network-world scenario.

    Parameters
    ----------
    scenario : Scenario
        Of world ``network``.
    tests : list of str, optional
        Names of :data:`TESTS` or :data:`COMPILED_TESTS`; default every test that applies
        (:func:`not_applicable`): :data:`TESTS` for the built-in blocks,
        :data:`COMPILED_TESTS` for a scenario that names a plug-in.

    Returns
    -------
    list of Verdict
    """
    from ..errors import ConfigError
    from ..plugins.kinds import references

    skip = not_applicable(scenario)
    if tests is None:
        pool = COMPILED_TESTS if references(scenario) else TESTS
        tests = [n for n in pool if n not in skip]
    every = {**TESTS, **COMPILED_TESTS}
    for name in tests:
        if name not in every:
            raise ConfigError("tests", f"{name!r} is no stability test", ", ".join(every))
        if name in skip and references(scenario):
            # a closed-form model of the built-in blocks would be a verdict on another loop
            raise ConfigError("tests", f"{name!r}: {skip[name]}", ", ".join(
                n for n in every if n not in skip))
    return [every[name](scenario) for name in tests]
