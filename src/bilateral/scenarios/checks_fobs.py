"""Constraints across the sections of a ``fobs``-world scenario."""

from __future__ import annotations

from ..errors import ConfigError


def check_fobs(sc) -> None:
    """Refuse what the fixed physics sub-step cannot integrate, and a run shorter than a sample.

    The viscous term must satisfy ``dt B / M <= 0.5`` (as in the bilateral world,
    :func:`~bilateral.scenarios.checks.check_bilateral_integrator`), and the
    offline window must fit in the record.
    """
    dt = sc.sim.period_s / sc.sim.substeps
    limit = 0.5 * sc.motor.mass_kg / dt
    if sc.motor.viscous_n_s_per_m > limit:
        raise ConfigError("motor.viscous_n_s_per_m",
                          f"{sc.motor.viscous_n_s_per_m:g} is too damped for the physics sub-step "
                          f"{dt:g} s (raise sim.substeps)",
                          f"<= {limit:.4g} N s/m at sim.substeps = {sc.sim.substeps}")
    n_rec = int(round(sc.sim.duration_s / sc.sim.period_s)) // sc.sim.record_every + 1
    window = sc.comparison.offline_window_samples
    if n_rec < window:
        raise ConfigError("sim.duration_s", "too short for the offline differentiator's window",
                          f">= {window * sc.sim.period_s * sc.sim.record_every:g} s")
