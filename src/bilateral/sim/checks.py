"""The integrator checks across a scenario's sections: what the fixed physics sub-step can integrate.

They live in ``sim/`` (below the worlds), not in ``scenarios/``: a world's own check
(``worlds/teleop.py: check_teleop``) calls them, and no world imports the scenario layer
(``tests/test_layers.py``). They read the sections duck-typed (``sc.sim``, ``sc.master``, ...).
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError


def check_bilateral_integrator(sc) -> None:
    """Refuse stiffness/damping that the fixed physics sub-step cannot integrate stably.

    Semi-implicit Euler on ``m x'' = -k x - d x'`` is accurate for ``dt sqrt(k/m) << 1``
    and stable for ``dt d / m < 2``; we demand ``dt sqrt(k/m) <= 0.2`` and
    ``dt d / m <= 0.5`` so the simulated contact is faithful, not just bounded.
    """
    dt = sc.sim.period_s / sc.sim.substeps
    m_master = sc.master.mass_kg + sc.operator.hand_mass_kg
    checks = [
        ("operator.hand_stiffness_n_per_m", sc.operator.hand_stiffness_n_per_m, m_master, "k"),
        ("operator.hand_damping_n_s_per_m",
         sc.operator.hand_damping_n_s_per_m + sc.master.viscous_n_s_per_m, m_master, "d"),
        ("master.viscous_n_s_per_m", sc.master.viscous_n_s_per_m, m_master, "d"),
        ("slave.viscous_n_s_per_m", sc.slave.viscous_n_s_per_m, sc.slave.mass_kg, "d"),
    ]
    if sc.environment.enabled:
        checks += environment_checks(sc.environment, sc.slave, dt, sc.sim.substeps)
    _check_substep_limits(sc, dt, checks)


def environment_checks(env, slave, dt: float, substeps: int) -> list[tuple]:
    """The environment's slope and damping as ``_check_substep_limits`` reads them, per model.

    Linear: ``k`` and ``d``. Layered: the steeper slope ``k_2`` and ``d``. Hunt-Crossley
    (checked here): the slope ``dF/dp = n k_n p^(n-1)`` and the damping ``λ p^n`` grow
    with the depth, so they are taken at the depth ``p* = (F_max / k_n)^(1/n)`` where the
    elastic force alone equals the slave's drive limit ``F_max`` (the slave cannot press
    deeper at rest): the slope there is ``n F_max^(1-1/n) k_n^(1/n)``, which the limit
    ``m (0.2/dt)²`` bounds as ``k_n <= (m (0.2/dt)² / (n F_max^(1-1/n)))^n``, and the
    damping ``λ F_max / k_n + B <= 0.5 m / dt``.
    """
    viscous, mass = slave.viscous_n_s_per_m, slave.mass_kg
    if env.model == "table":
        # the curve's steepest segment is its stiffest point (piecewise-linear)
        from ..plants.environment import table_segments

        steepest = float(np.max(table_segments(env)[1]))
        return [("environment.curve_file", steepest, mass, "k"),
                ("environment.damping_n_s_per_m", env.damping_n_s_per_m + viscous, mass, "d")]
    if env.model != "hunt-crossley":
        slope = (("environment.substrate_stiffness_n_per_m", env.substrate_stiffness_n_per_m)
                 if env.model == "layered" else
                 ("environment.stiffness_n_per_m", env.stiffness_n_per_m))
        return [(*slope, mass, "k"),
                ("environment.damping_n_s_per_m", env.damping_n_s_per_m + viscous, mass, "d")]
    k_n, n, f_max = env.hc_stiffness_n_per_m_n, env.hc_exponent, slave.max_force_n
    k_limit = (mass * (0.2 / dt) ** 2 / (n * f_max ** (1.0 - 1.0 / n))) ** n
    if k_n > k_limit:
        raise ConfigError("environment.hc_stiffness_n_per_m_n",
                          f"{k_n:g} is too stiff at the slave's drive limit for the physics "
                          f"sub-step {dt:g} s (raise sim.substeps)",
                          f"<= {k_limit:.4g} N/m^n at sim.substeps = {substeps}")
    if k_n > 0.0:
        d_limit = (0.5 * mass / dt - viscous) * k_n / f_max
        if env.hc_damping_n_s_per_m_n1 > d_limit:
            raise ConfigError("environment.hc_damping_n_s_per_m_n1",
                              f"{env.hc_damping_n_s_per_m_n1:g} is too damped at the slave's "
                              f"drive limit for the physics sub-step {dt:g} s (raise sim.substeps)",
                              f"<= {d_limit:.4g} N s/m^(n+1) at sim.substeps = {substeps}")
    return []


def check_grasp_integrator(sc) -> None:
    """Refuse an object (or motor friction) that the fixed physics sub-step cannot integrate.

    The object couples the two motors through their relative motion, whose mass is
    the reduced mass ``m_m m_s / (m_m + m_s)``; the same limits as for the wall apply
    to it: ``dt sqrt(K_o/m_red) <= 0.2`` and ``dt (D_o + B) / m_red <= 0.5``.
    """
    dt = sc.sim.period_s / sc.sim.substeps
    m_red = sc.master.mass_kg * sc.slave.mass_kg / (sc.master.mass_kg + sc.slave.mass_kg)
    viscous = max(sc.master.viscous_n_s_per_m, sc.slave.viscous_n_s_per_m)
    checks = [
        ("object.stiffness_n_per_m", sc.object.stiffness_n_per_m, m_red, "k"),
        ("object.damping_n_s_per_m", sc.object.damping_n_s_per_m + viscous, m_red, "d"),
        ("master.viscous_n_s_per_m", sc.master.viscous_n_s_per_m, sc.master.mass_kg, "d"),
        ("slave.viscous_n_s_per_m", sc.slave.viscous_n_s_per_m, sc.slave.mass_kg, "d"),
    ]
    _check_substep_limits(sc, dt, checks)


def _check_substep_limits(sc, dt: float, checks) -> None:
    """Each ``(key, value, mass, kind)``: a stiffness (``"k"``) within ``dt sqrt(k/m) <= 0.2``,
    a damping (``"d"``) within ``dt d / m <= 0.5``; and a run of at least one period."""
    for key, value, mass, kind in checks:
        stiff = kind == "k"
        limit = mass * (0.2 / dt) ** 2 if stiff else 0.5 * mass / dt
        if value > limit:
            raise ConfigError(
                key, f"{value:g} is too {'stiff' if stiff else 'damped'} for the physics "
                f"sub-step {dt:g} s (raise sim.substeps)",
                f"<= {limit:.4g} {'N/m' if stiff else 'N s/m'} at sim.substeps = {sc.sim.substeps}")
    if sc.sim.duration_s < sc.sim.period_s:
        raise ConfigError("sim.duration_s", "shorter than one control period",
                          f">= sim.period_s = {sc.sim.period_s:g} s")
