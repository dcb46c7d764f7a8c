"""The integrator checks across a scenario's sections: what the fixed physics sub-step can integrate.

They live in ``sim/`` (below the worlds), not in ``scenarios/``: a world's own check
(``worlds/teleop.py: check_teleop``) calls them, and no world imports the scenario layer
(``tests/test_layers.py``). They read the sections duck-typed (``sc.sim``, ``sc.master``, ...).
"""

from __future__ import annotations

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
        checks += [
            ("environment.stiffness_n_per_m", sc.environment.stiffness_n_per_m,
             sc.slave.mass_kg, "k"),
            ("environment.damping_n_s_per_m",
             sc.environment.damping_n_s_per_m + sc.slave.viscous_n_s_per_m, sc.slave.mass_kg, "d"),
        ]
    _check_substep_limits(sc, dt, checks)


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
