"""The analysis as an n-port over a roster: closed forms, reciprocity, the two-device worlds.

The loops here are linear mechanical networks built from the analysis's own pieces
(:func:`~bilateral.analysis.two_port_worlds.block_from_step` on the plant's
:func:`~bilateral.plants.motor.motor_substep`, :class:`~bilateral.analysis.loop_parts.Link`
with delays, ports from a :class:`~bilateral.sim.roster.Roster`) and compared with their
admittance derived on paper:

Semi-implicit Euler over ``n`` sub-steps ``dt = T/n`` (``motor_substep``: the forces from
the sub-step's start, ``v' = v + dt M^-1 (F - D v - K x)``, ``x' = x + dt v'``) gives, in
the sub-step's ``zeta``, ``(zeta - 1) V = dt M^-1 (F - D V - K X)`` and
``X = dt zeta V / (zeta - 1)``, so the sub-step admittance is

    Y_s(zeta) = [ (zeta - 1) M / dt + D + dt zeta K / (zeta - 1) ]^-1

A force held over the sample is ``F_s(zeta) = F(zeta^n) P(zeta)``, ``P = sum_{i<n} zeta^-i``,
and reading the velocity at ``t_k`` keeps every n-th sub-step, whose transform is the mean
over the n n-th roots ``zeta_r = z^(1/n) e^(j 2 pi r / n)``:

    Y_v(z) = (1/n) sum_r Y_s(zeta_r) P(zeta_r)
    Y_x(z) = (1/n) sum_r dt zeta_r / (zeta_r - 1) Y_s(zeta_r) P(zeta_r)

None of this passes through the Jacobians, the block responses or the link closure that
the analysis uses, so a swapped port, sign, transpose or delay in either shows.
"""

from __future__ import annotations

import numpy as np
import pytest

from bilateral.analysis import two_port as tp
from bilateral.analysis.loop_parts import Link, LoopParts, Port, roster_ports
from bilateral.analysis.two_port_worlds import block_from_step
from bilateral.errors import ConfigError
from bilateral.plants.motor import motor_substep
from bilateral.scenarios import load_scenario
from bilateral.sim.roster import Device, Roster

PERIOD_S, N_SUB = 1e-3, 10
MASS_KG = np.array([0.5, 0.8, 1.3])
VISCOUS_N_S_PER_M = np.array([2.0, 3.0, 5.0])
FREQ_HZ = np.array([0.3, 2.0, 17.0, 90.0, 310.0])
# two masters at hands, one slave at a wall: ports f_h_m1/v_m1, f_h_m2/v_m2, f_e/v_s
TRIO = Roster(Device("master", 1, "hand"), Device("master", 2, "hand"), Device("slave", load="wall"))
PORTS = roster_ports(TRIO)
SIGNS = np.array([p.sign for p in PORTS])  # the force on device k is sign_k f_k


def _substeps(x, v, force_on_device, stiffness, damping):
    """``N_SUB`` sub-steps of the plant kernel for masses coupled by ``K``, ``D`` (evaluated at
    each sub-step's start) under held forces; viscous friction to ground in the kernel."""
    dt = PERIOD_S / N_SUB
    for _ in range(N_SUB):
        coupling = -stiffness @ x - damping @ v
        out = [motor_substep(1.0 / MASS_KG[i], 1.0, VISCOUS_N_S_PER_M[i], 0.0, 0.0, 0.0, 0.0,
                             0.0, force_on_device[i] + coupling[i], x[i], v[i], dt) for i in range(3)]
        x = np.array([o[0] for o in out])
        v = np.array([o[1] for o in out])
    return x, v


def _held_response(stiffness, damping, z):
    """``(Y_v, Y_x)`` of the module docstring at each ``z``: sampled velocity and position per
    force on the devices held over the sample, shape (F, 3, 3) each."""
    n, dt = N_SUB, PERIOD_S / N_SUB
    d_full = damping + np.diag(VISCOUS_N_S_PER_M)
    m = np.diag(MASS_KG)
    yv = np.zeros((z.size, 3, 3), dtype=complex)
    yx = np.zeros_like(yv)
    for f, zz in enumerate(z):
        for r in range(n):
            zeta = np.exp((np.log(zz) + 2j * np.pi * r) / n)
            ys = np.linalg.inv((zeta - 1) * m / dt + d_full + dt * zeta / (zeta - 1) * stiffness)
            hold = sum(zeta ** -i for i in range(n))
            yv[f] += ys * hold / n
            yx[f] += dt * zeta / (zeta - 1) * ys * hold / n
    return yv, yx


def _chain(k12, d12, k23=0.0, d23=0.0):
    """Stiffness and damping matrices (N/m, N s/m) of springs-dampers 1-2 and 2-3."""
    k = np.array([[k12, -k12, 0.0], [-k12, k12 + k23, -k23], [0.0, -k23, k23]])
    d = np.array([[d12, -d12, 0.0], [-d12, d12 + d23, -d23], [0.0, -d23, d23]])
    return k, d


# -- a reciprocal three-port: one block, three masses in a chain ----------------------------
K_CHAIN, D_CHAIN = _chain(400.0, 4.0, 900.0, 1.5)


def _chain_parts() -> LoopParts:
    def step(S, u):
        f = np.asarray(u) * SIGNS
        y = [S[1, 0], S[3, 0], S[5, 0]]
        x, v = _substeps(S[[0, 2, 4], 0], S[[1, 3, 5], 0], f, K_CHAIN, D_CHAIN)
        S[[0, 2, 4], 0], S[[1, 3, 5], 0] = x, v
        return y

    blk = block_from_step("chain", step, range(6), 6, tuple(p.force for p in PORTS),
                          tuple(p.velocity for p in PORTS))
    return LoopParts((blk,), (), PERIOD_S, ports=PORTS)


def test_reciprocal_three_port_equals_its_closed_form_and_is_symmetric():
    """Springs and dampers only: ``Y_p = Y diag(sign)`` (velocity per force on the device) is
    ``Y_v`` of the closed form and symmetric (reciprocity); in the ports' own convention the
    hand-wall entries change sign (``f_e`` is the slave's force on the environment)."""
    nport = tp.port_admittance(_chain_parts(), FREQ_HZ)
    assert nport.ports == PORTS and nport.devices == ("master.1", "master.2", "slave")
    yv, _ = _held_response(K_CHAIN, D_CHAIN, np.exp(2j * np.pi * FREQ_HZ * PERIOD_S))
    scale = np.abs(yv).max(axis=(1, 2))[:, None, None]
    assert np.all(np.abs(nport.power_admittance - yv) <= 1e-9 * scale)
    y_p = nport.power_admittance
    assert np.all(np.abs(y_p - np.swapaxes(y_p, 1, 2)) <= 1e-12 * scale)
    y = nport.admittance
    assert np.allclose(y[:, 2, :2], -y[:, :2, 2], rtol=1e-12, atol=1e-12 * scale.max())
    # not trivially symmetric: the chain's ends differ (1-3 is through mass 2 only)
    assert np.abs(y_p[:, 0, 2] - y_p[:, 0, 1]).min() > 1e-3 * np.abs(y_p[:, 0, 1]).min()


# -- a three-port with delays: two blocks joined by position links ---------------------------
K_PAIR, D_PAIR = _chain(400.0, 4.0)      # masses 1 and 2 within the first block
K_PAIR[0, 0] += 150.0                    # and mass 1 to ground: no rigid mode at z = 1
K_C = 300.0                              # N/m: the coupling force k_c (x_received - x_own)
N_TO_PAIR, N_TO_FAR = 3, 5               # samples: x_3 -> the pair, x_2 -> the far mass


def _linked_parts() -> LoopParts:
    zero = np.zeros((3, 3))

    def pair(S, u):
        f1, f2, x3_rx = u
        y = [S[1, 0], S[3, 0], S[2, 0]]
        # a held coupling force from the sampled own position and the received one
        f = np.array([f1, f2, 0.0]) * SIGNS + np.array([0.0, K_C * (x3_rx - S[2, 0]), 0.0])
        x, v = _substeps(np.array([S[0, 0], S[2, 0], 0.0]), np.array([S[1, 0], S[3, 0], 0.0]), f,
                         K_PAIR, D_PAIR)
        S[[0, 2], 0], S[[1, 3], 0] = x[:2], v[:2]
        return y

    def far(S, u):
        f3, x2_rx = u
        y = [S[1, 0], S[0, 0]]
        f = np.array([0.0, 0.0, SIGNS[2] * f3 + K_C * (x2_rx - S[0, 0])])
        x, v = _substeps(np.array([0.0, 0.0, S[0, 0]]), np.array([0.0, 0.0, S[1, 0]]), f, zero, zero)
        S[0, 0], S[1, 0] = x[2], v[2]
        return y

    b_pair = block_from_step("pair", pair, range(4), 4, ("f_h_m1", "f_h_m2", "x3_rx"),
                             ("v_m1", "v_m2", "x2"))
    b_far = block_from_step("far", far, range(2), 2, ("f_e", "x2_rx"), ("v_s", "x3"))
    links = (Link("x3", "x3_rx", N_TO_PAIR), Link("x2", "x2_rx", N_TO_FAR))
    return LoopParts((b_pair, b_far), links, PERIOD_S, ports=PORTS)


def _linked_closed_form(z, n_to_pair=N_TO_PAIR, n_to_far=N_TO_FAR, signs=SIGNS):
    """``Y = Y_v (I - K_c Y_x)^-1 diag(sign)``: device forces ``F = S f + K_c(z) X``,
    ``X = Y_x F``, ``V = Y_v F``, with ``u_2 = k_c (z^-N x_3 - x_2)``, ``u_3 = k_c (z^-N' x_2 - x_3)``."""
    k_sub, d_sub = K_PAIR.copy(), D_PAIR.copy()     # mass 3 alone at the sub-step level
    yv, yx = _held_response(k_sub, d_sub, z)
    out = np.empty_like(yv)
    for f, zz in enumerate(z):
        k_c = K_C * np.array([[0, 0, 0], [0, -1, zz ** -n_to_pair], [0, zz ** -n_to_far, -1]])
        out[f] = yv[f] @ np.linalg.solve(np.eye(3) - k_c @ yx[f], np.diag(signs))
    return out


def test_three_port_with_delays_equals_its_closed_form():
    """Two blocks, two delayed links (3 and 5 samples), three ports of a roster: the n-port
    admittance equals the closed form at five frequencies (0.3-310 Hz) to 1e-9; the closed
    form with the delays exchanged, the wall's sign flipped, transposed or with two ports
    exchanged does not (so the comparison sees each of them)."""
    parts = _linked_parts()
    nport = tp.port_admittance(parts, FREQ_HZ)
    z = np.exp(2j * np.pi * FREQ_HZ * PERIOD_S)
    ref = _linked_closed_form(z)
    scale = np.abs(ref).max(axis=(1, 2))[:, None, None]
    err = np.abs(nport.admittance - ref) / scale
    assert err.max() < 1e-9
    wrong = {"delays exchanged": _linked_closed_form(z, N_TO_FAR, N_TO_PAIR),
             "wall sign": _linked_closed_form(z, signs=np.ones(3)),
             "transposed": np.swapaxes(ref, 1, 2),
             "ports 1, 2 exchanged": ref[:, [1, 0, 2]][:, :, [1, 0, 2]]}
    for what, y in wrong.items():
        assert (np.abs(nport.admittance - y) / scale).max() > 1e-3, what
    # the delays make it non-reciprocal: Y_13 carries z^-5 (x_2 to the far mass), Y_31 z^-3
    y_p = nport.power_admittance
    assert np.abs(y_p[:, 0, 2] - y_p[:, 2, 0]).max() > 1e-3 * np.abs(y_p[:, 0, 2]).max()


def test_n_port_hybrid_relations_and_selection():
    """``[f_o; -v_e] = H [v_o; f_e]`` for random port forces; ``select`` of two ports is the
    two-port with the third free, and its H is the 2x2 closed form."""
    nport = tp.port_admittance(_linked_parts(), FREQ_HZ)
    assert [p.device for p in nport.hybrid_ports] == ["master.1", "master.2", "slave"]
    h = nport.hybrid()
    rng = np.random.default_rng(3)
    f = rng.normal(size=(FREQ_HZ.size, 3)) + 1j * rng.normal(size=(FREQ_HZ.size, 3))
    v = np.einsum("fij,fj->fi", nport.admittance, f)
    lhs = np.concatenate([f[:, :2], -v[:, 2:]], axis=1)
    rhs = np.einsum("fij,fj->fi", h, np.concatenate([v[:, :2], f[:, 2:]], axis=1))
    assert np.allclose(lhs, rhs, rtol=1e-10, atol=1e-10 * np.abs(lhs).max())
    two = nport.select("master.1", "slave")
    assert two.devices == ("master.1", "slave")
    assert np.array_equal(two.admittance, nport.admittance[:, [0, 2]][:, :, [0, 2]])
    assert np.allclose(two.hybrid(), tp.hybrid_from_admittance(two.admittance), rtol=1e-13)
    # an environment port first: the hybrid puts the operators first all the same
    rev = nport.select("slave", "master.2")
    assert [p.device for p in rev.hybrid_ports] == ["master.2", "slave"]
    assert np.allclose(rev.hybrid(), nport.select("master.2", "slave").hybrid(), rtol=1e-13)


def test_two_port_notions_refuse_n_ports_in_one_line():
    nport = tp.port_admittance(_linked_parts(), FREQ_HZ[:2])
    h = nport.hybrid()
    for call in (lambda: tp.z_width(h), lambda: tp.transmitted_impedance(h, 1.0),
                 lambda: tp.hybrid_from_admittance(nport.admittance),
                 lambda: tp.ohnishi_terms(h, FREQ_HZ[:2], 1.0, np.ones(2))):
        with pytest.raises(ConfigError) as err:
            call()
        assert "\n" not in str(err.value) and "3x3" in str(err.value)
    with pytest.raises(ConfigError, match="port"):
        nport.select("master.3")


def test_ports_of_a_roster():
    """Ports follow the roster: hands and walls only, in order; the pair keeps f_h, f_e."""
    assert tp.PAIR_PORTS == (Port("master", "hand", "f_h", "v_m"), Port("slave", "wall", "f_e", "v_s"))
    assert (tp.PORT_INPUTS, tp.PORT_OUTPUTS) == (("f_h", "f_e"), ("v_m", "v_s"))
    four = roster_ports(Roster(Device("master", 1, "hand"), Device("master", 2), Device("slave", 1, "wall"),
                               Device("slave", 2, "wall")))
    assert [(p.device, p.force, p.velocity, p.sign) for p in four] == [
        ("master.1", "f_h_m1", "v_m1", 1.0), ("slave.1", "f_e_s1", "v_s1", -1.0),
        ("slave.2", "f_e_s2", "v_s2", -1.0)]


@pytest.mark.parametrize("name", ["bilateral-free-contact", "delay-force-local", "teleop-4ch"])
def test_two_device_worlds_n_port_path_equals_the_two_port(name):
    """The shipped worlds' ports are their roster's pair; the n-port H is today's H bit for
    bit, and the general block formula meets the 2x2 closed form to 1e-12."""
    sc = load_scenario(name)
    parts = tp.loop_parts(sc)
    assert parts.ports == tp.PAIR_PORTS
    f = tp.default_grid(sc.sim.period_s, 40)
    y = tp.admittance(parts, f)
    h_two = tp.hybrid_from_admittance(y)
    assert np.array_equal(tp.hybrid_model(sc, f), h_two)
    h_blocks = tp.hybrid_blocks(y, [0], [1])
    # h22 = y21 y12 / y11 - y22 is a difference of large terms (1e-6 of them when the slave
    # is held stiffly): its rounding is that of the terms
    scale = np.abs(h_two)
    scale[:, 1, 1] = np.abs(y[:, 1, 0] * y[:, 0, 1] / y[:, 0, 0]) + np.abs(y[:, 1, 1])
    assert np.all(np.abs(h_blocks - h_two) <= 1e-12 * scale)


# -- the exact discrete margin for any roster ------------------------------------------------
def test_link_margin_of_a_three_device_loop_is_where_it_loses_stability():
    """The three-port with delays: ``det(I - e^{-jN*θ*} L(e^{jθ*})) = 0`` at the margin, the
    loop (every channel ``N`` samples, shift registers) is stable below it and not above it."""
    from bilateral.analysis.loop_margin import cut_loop_gain, link_margin, spectral_radius_at

    parts = _linked_parts()
    m = link_margin(parts)
    assert m["links"] == ["x3 -> x3_rx", "x2 -> x2_rx"]
    assert m["stable_without_delay"] and not m["delay_independent"]
    n_star = m["margin_samples"]
    assert 0 < n_star < 1e3
    theta = [2 * np.pi * f * PERIOD_S for f in m["crossing_hz"]]
    dets = [abs(np.linalg.det(np.eye(2) - np.exp(-1j * n_star * th) * cut_loop_gain(parts, [th])[0]))
            for th in theta]
    assert min(dets) < 1e-6
    assert spectral_radius_at(parts, int(np.floor(n_star))) < 1.0
    assert spectral_radius_at(parts, int(np.ceil(n_star)) + 1) > 1.0


def test_link_margin_of_the_compiled_teleop_sample_is_half_its_round_trip_margin():
    """On the Jacobians of the compiled ``teleop`` sample (``teleop_loop.loop_model``), the
    general margin over the two channels is half the two-sided round-trip margin:
    ``det(I - z^-N [[0, G_bf], [G_fb, 0]]) = det(I - z^-2N G_fb G_bf)``."""
    from bilateral.analysis.loop_margin import link_margin
    from bilateral.analysis.loop_parts import Block
    from bilateral.analysis.teleop_loop import N_PAY, loop_model, teleop_margin

    sc = load_scenario("teleop-pf")
    a, b, c, d = loop_model(sc, contact=True)
    pay = ("x", "v", "a", "f", "wave")
    rx = tuple(f"rx_b_{n}" for n in pay) + tuple(f"rx_f_{n}" for n in pay)
    tx = tuple(f"tx_b_{n}" for n in pay) + tuple(f"tx_f_{n}" for n in pay)
    assert len(rx) == 2 * N_PAY
    links = tuple(Link(t, r, 1) for t, r in zip(tx, rx, strict=True))
    parts = LoopParts((Block("loop", a, b, c, d, rx, tx),), links, sc.sim.period_s)
    general = link_margin(parts)
    two_sided = teleop_margin(sc, contact=True)
    assert not general["delay_independent"] and np.isfinite(two_sided["margin_samples"])
    assert np.isclose(2 * general["margin_samples"], two_sided["margin_samples"], rtol=1e-6)
