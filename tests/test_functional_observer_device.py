"""The functional observer as the velocity and disturbance source of the bilateral devices."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FREE_OFFSET

import bilateral as bl
from bilateral.analysis import decay_rate
from bilateral.cli import main
from bilateral.devices import Device, EstimatorParams
from bilateral.errors import ConfigError
from bilateral.observers import functional as fo


def _eps(traj, sc):
    c = sc.controller
    return (c.velocity_weight_s * (traj["v_m"][0] - c.position_scale * traj["v_s"][0])
            + c.position_weight * (traj["x_m"][0] - c.position_scale * traj["x_s"][0]))


def _rate(base, changes):
    sc = base.with_changes({**FREE_OFFSET, **changes})
    traj = bl.simulate(sc)
    return decay_rate(traj.t, _eps(traj, sc), 2e-3, 0.03, window_s=0.02)


@pytest.mark.parametrize("disturbance_source", ["dob", "functional_observer"])
def test_table_2_1_error_decays_at_kx_with_functional_observer_velocity(base, disturbance_source):
    # the functional observer has no lag for current-driven motion, so the differential mode
    # recovers the designed decay rate K_x = 40 rad/s that the 200 rad/s pseudo-derivative slows
    rate = _rate(base, {"estimators.velocity_source": "functional_observer",
                        "estimators.disturbance_source": disturbance_source})
    assert rate == pytest.approx(base.controller.decay_rate_rad_s, rel=0.10)
    slowed = _rate(base, {"estimators.velocity_source": "pseudo_derivative",
                          "estimators.disturbance_source": disturbance_source})
    assert slowed < 0.8 * rate


def test_cli_runs_bilateral_with_functional_observer_velocity(tmp_path):
    out = tmp_path / "run"
    code = main(["run", "bilateral-free-contact", "--set", "estimators.velocity_source=functional_observer",
                 "--set", "sim.duration_s=1.0", "--out", str(out), "--no-figures"])
    assert code == 0 and (out / "metrics.json").is_file()


def test_device_velocity_is_the_functional_observer_kernel():
    est = EstimatorParams(velocity_source="functional_observer", disturbance_source="functional_observer")
    dev = Device(est, 12.0, 1e-6, 1e-3, initial_position_m=0.01)
    coeffs_v = fo.pack_functional_observer("velocity", 200.0, est.nominal_force_constant_n_per_a,
                                           est.nominal_mass_kg, 1e-3)
    coeffs_d = fo.pack_functional_observer("disturbance", 1000.0, est.nominal_force_constant_n_per_a,
                                           est.nominal_mass_kg, 1e-3)
    x_prev = 0.01
    yv = fo.initial_filter_state(coeffs_v, x_prev)
    yd = fo.initial_filter_state(coeffs_d, x_prev)
    i_prev = 0.0
    rng = np.random.default_rng(3)
    x = 0.01
    for _ in range(50):
        x += rng.normal(0, 2e-5)
        x_enc, v, d_hat, _ = dev.sense(x)
        v_ref, *yv = fo.functional_observer_step(coeffs_v, *yv, x_enc, x_prev, i_prev)
        d_ref, *yd = fo.functional_observer_step(coeffs_d, *yd, x_enc, x_prev, i_prev)
        assert v == v_ref and d_hat == d_ref
        i_prev = dev.actuate(rng.normal(0, 2.0))
        x_prev = x_enc


def test_unknown_sources_are_config_errors(base):
    with pytest.raises(ConfigError, match="estimators.velocity_source"):
        base.with_changes({"estimators.velocity_source": "functional"})
    with pytest.raises(ConfigError, match="estimators.disturbance_source"):
        base.with_changes({"estimators.disturbance_source": "rfob"})
    with pytest.raises(ConfigError, match="estimators.functional_observer_velocity_cutoff_rad_s"):
        base.with_changes({"estimators.functional_observer_velocity_cutoff_rad_s": 0.0})
