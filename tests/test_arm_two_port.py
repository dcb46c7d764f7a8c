"""The arm's task-space hybrid matrix (:mod:`bilateral.analysis.arm_two_port`) against the mathematics.

* Where the arm's task-space loop *is* two independent axes, it equals the bilateral world's
  two-port. Derivation: linearised at rest, the arm's loop in task space is a 2-D motor with
  the inertia ``Lambda = J^-T M J^-1``, the nominal ``Lambda_n = J^-T M_n J^-1``, the damping
  ``J^-T B J^-1``, the drive ``J^-T N K_t`` and the joints' own filters (the same cut-off on
  every joint, so a scalar operator that commutes with the constant ``J``), plus the
  model-based RFOB's ``-Q_r (M - M_n) q''_ref``. It splits into the two 1-D loops of the
  bilateral world iff ``J(q0)`` and ``M(q0)`` are diagonal and ``M_n = M(q0)`` (the bilateral
  world's RFOB has no model term). For a two-link arm, ``J`` is diagonal at
  ``theta_2 = q_0 + q_1 = pi`` with ``cos q_1 = -l_1/l_0`` (joint 1 moves the tip along y,
  joint 0 along x), and ``M_01 = mu_11 + mu_01 cos q_1 = 0`` there iff
  ``mu_11 / mu_01 = l_1 / l_0``, i.e. ``I_1 = m_1 c_1 (l_1 - c_1)`` (two point masses at the
  link's ends); a tip mass keeps the ratio. Axis ``c`` of joint ``a`` is then the motor of mass
  ``M_aa / J_ca^2``, force constant ``N K_t / |J_ca|``, viscous ``b_a / J_ca^2``, and Table 2.1's
  ``K3 = -K_f / M_task`` is the bilateral world's ``-K_f' / M_n`` with ``K_f' = K_f M_n / M_task``.
  The tolerance is the differencing's own error, estimated per frequency by the same
  linearisation at a tenfold step (measured: 5e-6 of the largest entry at 20 Hz with the
  1e-6 step, 5e-5 with 1e-7: rounding, ~ 1/h), and below 1e-4 in any case.
* At low frequency, at a generic (coupled) configuration, Table 2.1's modes give per axis
  ``h12 -> beta_c``, ``h21 -> -1/alpha_c`` and vanishing cross-axis entries (the common mode's
  force servo and the differential mode's PD, exact at rest); the deviations are of order
  ``(w / w_loop)^2`` for ``h21`` (the DOB's residual ``(1 - Q) d`` with ``d`` a velocity term)
  and ``w / w_loop`` elsewhere, so from 0.01 Hz to 0.001 Hz they shrink at least 5x.
* The workspace map's values are the pointwise calls; bad ``--map`` / ``--at`` are one line.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import bilateral
from bilateral.analysis import arm_transparency
from bilateral.analysis import arm_two_port as atp
from bilateral.analysis import two_port as tp
from bilateral.cli import main
from bilateral.plants.arm import jacobian, mass_matrix

LENGTHS = (0.25, 0.15)
MASSES = (0.8, 0.5)
COMS = (0.125, 0.075)
# I_1 = m_1 c_1 (l_1 - c_1): M(q) diagonal where J is (module docstring)
INERTIAS = (0.0042, MASSES[1] * COMS[1] * (LENGTHS[1] - COMS[1]))
Q1 = math.acos(-LENGTHS[1] / LENGTHS[0])
Q_DIAGONAL = (math.pi - Q1, Q1)
FREQ_HZ = np.array([0.2, 2.0, 20.0, 200.0])


def _arm_fields(nominal):
    return {"link_lengths_m": list(LENGTHS), "link_masses_kg": list(MASSES),
            "com_distances_m": list(COMS), "link_inertias_kg_m2": list(INERTIAS),
            "gear_ratios": [20.0, 20.0], "rotor_inertias_kg_m2": [3e-6, 3e-6],
            "torque_constants_n_m_per_a": [0.025, 0.025], "viscous_n_m_s_per_rad": [0.02, 0.03],
            "nominal_inertias_kg_m2": list(nominal), "initial_angles_rad": list(Q_DIAGONAL)}


@pytest.fixture(scope="module")
def decoupled():
    """Identical arms at the diagonal configuration, M_n = M(q0); alpha, beta not 1."""
    base = bilateral.load_scenario("arm-free-contact")
    probe = base.with_changes({f"slave.{k}": v for k, v in _arm_fields((1.0, 1.0)).items()})
    m = mass_matrix(probe.slave, Q_DIAGONAL)
    changes = {f"{arm}.{k}": v for arm in ("master", "slave")
               for k, v in _arm_fields(np.diag(m)).items()}
    changes.update({"controller.position_scale": [1.5, 1.0], "controller.force_scale": [1.0, 2.0]})
    sc = base.with_changes(changes)
    return sc, m, tp.port_admittance(atp.arm_parts_at(sc), FREQ_HZ), \
        tp.port_admittance(atp.arm_parts_at(sc, step=10 * atp.STEP), FREQ_HZ)


def test_the_configuration_is_diagonal(decoupled):
    sc, m, _, _ = decoupled
    jac = jacobian(sc.slave.link_lengths_m, Q_DIAGONAL)
    assert abs(m[0, 1]) < 1e-15 * m[0, 0]
    assert abs(jac[0, 1]) < 1e-15 and abs(jac[1, 0]) < 1e-15


def _bilateral_axis(sc, m, axis: int):
    """The bilateral world's scenario of task axis ``axis`` (joint ``axis``, module docstring)."""
    jac = jacobian(sc.slave.link_lengths_m, Q_DIAGONAL)[axis, axis]
    arm, ctrl, est = sc.slave, sc.controller, sc.estimators
    mass = m[axis, axis] / jac ** 2
    force_constant = arm.joint_torque_constants[axis] / abs(jac)
    viscous = arm.viscous_n_m_s_per_rad[axis] / jac ** 2
    changes = {f"{dev}.{k}": v for dev in ("master", "slave") for k, v in (
        ("mass_kg", mass), ("force_constant_n_per_a", force_constant), ("viscous_n_s_per_m", viscous))}
    changes.update({
        "estimators.nominal_mass_kg": mass, "estimators.nominal_force_constant_n_per_a": force_constant,
        "estimators.known_viscous_n_s_per_m": viscous, "estimators.velocity_source": est.velocity_source,
        "estimators.velocity_cutoff_rad_s": est.velocity_cutoff_rad_s,
        "estimators.dob_cutoff_rad_s": est.dob_cutoff_rad_s,
        "estimators.rfob_cutoff_rad_s": est.rfob_cutoff_rad_s,
        "controller.decay_rate_rad_s": ctrl.decay_rate_rad_s, "controller.velocity_weight_s": 1.0,
        "controller.position_weight": ctrl.position_weight,
        "controller.force_gain": ctrl.force_gain * mass / ctrl.task_nominal_mass_kg,
        "controller.position_scale": ctrl.position_scale[axis],
        "controller.force_scale": ctrl.force_scale[axis],
        "sim.period_s": sc.sim.period_s, "sim.substeps": sc.sim.substeps})
    return bilateral.load_scenario("bilateral-free-contact").with_changes(changes)


@pytest.mark.parametrize("axis", [0, 1], ids=["x", "y"])
def test_decoupled_arm_is_the_bilateral_two_port(decoupled, axis):
    sc, m, nport, nport_coarse = decoupled
    name = atp.AXES[axis]
    h_arm = nport.select(f"master.{name}", f"slave.{name}").hybrid()
    h_coarse = nport_coarse.select(f"master.{name}", f"slave.{name}").hybrid()
    h_bil = tp.hybrid_model(_bilateral_axis(sc, m, axis), FREQ_HZ)
    # per frequency, relative to the largest entry: the arm's H is the bilateral world's up to
    # the differencing's own error, estimated by a tenfold step (rounding ~ 1/h, truncation ~ h^2)
    size = np.abs(h_bil).max(axis=(1, 2))
    model_gap = np.abs(h_arm - h_bil).max(axis=(1, 2)) / size
    differencing = np.abs(h_arm - h_coarse).max(axis=(1, 2)) / size
    assert np.all(model_gap <= 4.0 * differencing + 1e-12)
    assert model_gap.max() < 1e-4


def test_decoupled_arm_has_no_cross_axis_entries(decoupled):
    _, _, nport, _ = decoupled
    assert atp.coupling(nport.hybrid()).max() < 1e-6


@pytest.fixture(scope="module")
def coupled_low():
    """The preset at its own (coupled) q0 with alpha, beta per axis, at 0.1, 0.01, 0.001 Hz."""
    sc = bilateral.load_scenario("arm-free-contact").with_changes(
        {"controller.position_scale": [2.0, 0.5], "controller.force_scale": [0.5, 3.0]})
    return sc, tp.port_admittance(atp.arm_parts_at(sc), LOW_HZ).hybrid()


LOW_HZ = np.array([1e-1, 1e-2, 1e-3])


def test_low_frequency_hybrid_is_table_2_1s(coupled_low):
    sc, h4 = coupled_low
    ctrl = sc.controller
    alpha, beta = np.asarray(ctrl.position_scale), np.asarray(ctrl.force_scale)
    dev12 = np.abs(h4[:, :2, 2:] - np.diag(beta)).max(axis=(1, 2)) / beta.max()
    dev21 = np.abs(h4[:, 2:, :2] + np.diag(1.0 / alpha)).max(axis=(1, 2)) / (1.0 / alpha).max()
    h11 = np.abs(h4[:, :2, :2]).max(axis=(1, 2))
    h22 = np.abs(h4[:, 2:, 2:]).max(axis=(1, 2))
    # at 0.01 Hz, at most first order in w / K_x (K_x: the slowest designed pole, the modes')
    bound = 2 * math.pi * LOW_HZ[1] / ctrl.decay_rate_rad_s
    assert dev12[1] < bound and dev21[1] < bound
    # the force servo's residual, h11 (~ j w m) and h22 (~ j w / stiffness) vanish with w
    assert dev12[1] > 5 * dev12[2] and h11[1] > 5 * h11[2] and h22[0] > 5 * h22[1]


def test_map_is_the_pointwise_merit(decoupled):
    sc = bilateral.load_scenario("arm-free-contact")
    q1, q2 = np.array([0.5]), np.array([1.2, 2.9])  # 2.9 rad: beyond the elbow's limit
    grid = arm_transparency.merit_map(sc, q1, q2)
    point = arm_transparency.merit_at(sc, [0.5, 1.2])
    assert grid["reproducibility"][0, 0] == point["reproducibility"]
    assert grid["coupling"][0, 0] == point["coupling"]
    assert np.isnan(grid["reproducibility"][1, 0])


def test_cli_transparency_at_q0(capsys, tmp_path):
    assert main(["transparency", "arm-free-contact", "--at", "0.5,1.2", "--json", "--freq", "0.5:50:5",
                 "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["at_rad"] == [0.5, 1.2] and (tmp_path / "arm_hybrid_bode.png").is_file()
    rep = atp.arm_parts_at(bilateral.load_scenario("arm-free-contact"), [0.5, 1.2])
    h = tp.port_admittance(rep, np.logspace(np.log10(0.5), np.log10(50), 5)).select(
        "master.x", "slave.x").hybrid()
    got = np.array(out["axes"]["x"]["h"]["re"]) + 1j * np.array(out["axes"]["x"]["h"]["im"])
    np.testing.assert_allclose(got, h, rtol=1e-12)


def test_cli_transparency_map_writes_the_grid(capsys, tmp_path):
    assert main(["transparency", "arm-free-contact", "--map", "2", "--json", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert np.array(out["reproducibility"]).shape == (2, 2)
    assert (tmp_path / "arm_transparency_map.png").is_file()
    assert (tmp_path / "arm_transparency_map.json").is_file()


@pytest.mark.parametrize("argv,key", [
    (["transparency", "arm-free-contact", "--at", "2.9,1.0"], "--at"),  # beyond the joint limit
    (["transparency", "arm-free-contact", "--at", "0.5"], "--at"),
    (["transparency", "bilateral-free-contact", "--at", "0.5,1.2"], "--at"),
    (["transparency", "arm-free-contact", "--map", "1"], "--map"),
    (["transparency", "arm-free-contact", "--map", "five"], "--map"),
    (["transparency", "arm-free-contact", "--map", "3", "--at", "0.5,1.2"], "--at"),
    (["stability", "arm-free-contact", "--map", "100"], "--map"),
    (["stability", "arm-free-contact", "--map", "2.5"], "--map"),
    (["stability", "arm-free-contact", "--map", "3", "4"], "--map"),
])
def test_cli_bad_map_or_at_is_one_line(capsys, argv, key):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0]


def test_cli_stability_map_writes_the_margin_grid(capsys, tmp_path, monkeypatch):
    # the margin per configuration is tests/test_arm_loop.py's (arm_margin_map against
    # arm_margin); here the command's grid, JSON and figure, with the margins replaced by a
    # known function of the configuration (each margin costs ~16 linearisations)
    from bilateral.analysis import arm_loop

    def fake_map(scenario, q1, q2, bisections=12, progress=False):
        return np.add.outer(np.asarray(q2), 10.0 * np.asarray(q1))

    monkeypatch.setattr(arm_loop, "arm_margin_map", fake_map)
    assert main(["stability", "arm-free-contact", "--map", "3", "--json", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    sc = bilateral.load_scenario("arm-free-contact")
    q1, q2 = atp.workspace_grid(sc, 3)
    # cell centres: strictly inside the joint limits, which refuse a configuration on them
    assert q1.min() > sc.slave.joint_lower_limits_rad[0] and q2.max() < sc.slave.joint_upper_limits_rad[1]
    np.testing.assert_allclose(out["q1_rad"], q1)
    np.testing.assert_allclose(out["force_gain_margin"], fake_map(sc, q1, q2))
    assert (tmp_path / "arm_margin_map.png").is_file() and (tmp_path / "arm_margin_map.json").is_file()
