"""Constraints that span sections of a scenario, one function per world."""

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
    for key, value, mass, kind in checks:
        if kind == "k":
            limit = mass * (0.2 / dt) ** 2
            unit = "N/m"
        else:
            limit = 0.5 * mass / dt
            unit = "N s/m"
        if value > limit:
            raise ConfigError(
                key, f"{value:g} is too {'stiff' if kind == 'k' else 'damped'} for the physics "
                f"sub-step {dt:g} s (raise sim.substeps)",
                f"<= {limit:.4g} {unit} at sim.substeps = {sc.sim.substeps}")
    if sc.sim.duration_s < sc.sim.period_s:
        raise ConfigError("sim.duration_s", "shorter than one control period",
                          f">= sim.period_s = {sc.sim.period_s:g} s")
