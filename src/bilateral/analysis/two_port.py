"""The teleoperator as a two-port: hybrid matrix, transmitted impedance, Z-width.

Port conventions (used everywhere in ``bilateral``: model, measurement, command, docs)
-------------------------------------------------------------------------------------
All quantities point in the common positive direction ``+x`` of master and slave.

``f_h``  force the operator applies on the master handle (N), ``+x``;
``v_m``  master velocity (m/s);
``f_e``  force the slave applies on the environment (N), ``+x``; the environment
         pushes the slave with ``-f_e``. For the wall of the simulation ``f_e`` is the
         recorded ``f_env`` (a wall ahead of the slave gives ``f_e >= 0``);
``v_s``  slave velocity (m/s).

The hybrid matrix (Hannaford 1989, Lawrence 1993) maps the *imposed* port variables
(the master's velocity and the environment's force) to the *responses*::

    [ f_h ]   [ h11  h12 ] [ v_m ]          ideal:  [ 0  1 ]
    [-v_s ] = [ h21  h22 ] [ f_e ]                  [-1  0 ]

``h11`` is the impedance the operator feels in free motion (``f_e = 0``), ``h12`` the
force tracking, ``-h21`` the velocity tracking, ``h22`` the admittance of the slave
with the master clamped (``v_m = 0``). The thesis's eq 3 writes the same matrix for
``[F_m; V_m]`` against ``[V_s; -F_s]`` with the ideal ``[[0, 1], [1, 0]]``: the rows
and columns exchanged and the reaction-force sign of its eq 2; both say
``f_h = f_e`` and ``v_s = v_m``.

An environment of impedance ``Z_e`` (``f_e = Z_e v_s``) is felt at the handle as::

    Z_t = f_h / v_m = h11 - h12 h21 Z_e / (1 + h22 Z_e)       (ideal: Z_t = Z_e)

and the range of impedances the device renders at one frequency (Colgate and
Brown's Z-width) runs from free space ``Z_t(0) = h11`` to a rigid environment
``Z_t(inf) = h11 - h12 h21 / h22``.

Discrete time. The loops run at the sample period ``T``: forces are held over a
sample (the physics sub-steps see one value; the simulation records the sample
mean of the true force), velocities are the true ones at the sample instants
``t_k``. All transfer functions are those of these sequences, evaluated at
``z = exp(j w T)``, ``0 < w < pi / T``.

The model
---------
A world provides its linearised loop as :class:`Block` s (linear one-sample maps
``x[k+1] = A x + B u``, ``y = C x + D u`` with named inputs and outputs) joined by
:class:`Link` s (an output of one block feeds an input of another ``N`` samples
later: a network channel; ``N = 0`` within a sample). The inputs no link feeds are
the two-port's external inputs ``f_h`` and ``f_e``. :data:`WORLDS` maps a world's
name to the function building its :class:`LoopParts` (``build(scenario, *,
operating_point)``); adding a world or a scheme is one entry there
(:func:`register_world`). The blocks, links and that registry live in
:mod:`bilateral.analysis.loop_parts`, which the builders of the shipped worlds
(:mod:`.two_port_worlds`, :mod:`.two_port_teleop`) import; this module imports them to
fill the registry, so no import runs back up. :func:`hybrid_model` evaluates the
blocks' frequency responses and closes the links per frequency (delays as ``z^-N``),
which stays fast for long delays; :func:`state_space` builds the same loop as one state-space system with the
delays as shift registers (for :func:`bilateral.analysis.linear_system`).

The n-port
----------
The loop's external ports are its roster's devices that meet a hand or an environment
(:class:`~bilateral.analysis.loop_parts.Port`, :attr:`LoopParts.ports`; for the shipped
worlds the pair ``master`` (``f_h``, ``v_m``) and ``slave`` (``f_e``, ``v_s``)).
:func:`port_admittance` returns the ``n x n`` admittance of all of them, with its port
list (:class:`NPort`)::

    v = Y(z) f,    v = [v_1 .. v_n],  f = [f_1 .. f_n]   (each port's own sign convention)

and :meth:`NPort.hybrid` the hybrid matrix of the operator ports ``o`` against the
environment ports ``e`` (the blocks of ``Y`` partitioned by ``(o, e)``)::

    [ f_o ]   [ Y_oo^-1              -Y_oo^-1 Y_oe          ] [ v_o ]
    [-v_e ] = [ -Y_eo Y_oo^-1   Y_eo Y_oo^-1 Y_oe - Y_ee    ] [ f_e ]

which for one operator and one environment port is the 2x2 H above
(:func:`hybrid_from_admittance`). Z-width, the transmitted impedance and the Ohnishi
terms are two-port notions: they take a 2x2 H and refuse any other in one line
(:meth:`NPort.select` picks two ports, the others left free, ``f = 0``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from .loop_parts import (  # noqa: F401  (re-exported)
    PAIR_PORTS,
    WORLDS,
    Block,
    Link,
    LoopParts,
    Port,
    register_world,
    roster_ports,
)

# the two-device worlds' port forces and velocities (master at the hand, slave at the wall)
PORT_INPUTS = tuple(p.force for p in PAIR_PORTS)
PORT_OUTPUTS = tuple(p.velocity for p in PAIR_PORTS)
IDEAL_H = np.array([[0.0, 1.0], [-1.0, 0.0]])


OPERATING_POINTS = ("rest", "contact")


def loop_parts(scenario, operating_point: str = "rest") -> LoopParts:
    """The linearised loop of a scenario, or a :class:`ConfigError` naming the world.

    ``operating_point``: ``"rest"`` (every scheme, the default) or ``"contact"``: where a
    scheme switches on contact (the estimated force of eq 79), linearise in contact; a
    world's builder takes it as a keyword and ignores it where nothing switches.
    """
    # the shipped worlds' builders register themselves in loop_parts.WORLDS when imported;
    # they import loop_parts, not this module, so the arrows run one way
    from . import arm_two_port, multilateral_held, two_port_teleop, two_port_worlds  # noqa: F401

    build = WORLDS.get(scenario.world)
    if build is None:
        raise ConfigError("world", f"{scenario.world!r} has no two-port model",
                          ", ".join(sorted(WORLDS)))
    if operating_point not in OPERATING_POINTS:
        raise ConfigError("operating_point", f"{operating_point!r}", ", ".join(OPERATING_POINTS))
    return build(scenario, operating_point=operating_point)


def ideal_hybrid(scenario) -> np.ndarray:
    """The ideal H of the scenario: ``[[0, beta], [-1/alpha, 0]]`` with the scaling of eq 7
    (``x_m = alpha x_s``, ``f_h = beta f_e``; thesis eq 8) where the world has it, else
    :data:`IDEAL_H`."""
    ctrl = scenario.sections.get("controller")
    alpha = getattr(ctrl, "position_scale", 1.0)
    beta = getattr(ctrl, "force_scale", 1.0)
    return np.array([[0.0, beta], [-1.0 / alpha, 0.0]])


def check_frequencies(freq_hz, period_s: float) -> np.ndarray:
    """The grid as a 1-D float array, each value inside ``(0, Nyquist)``."""
    f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    nyquist = 0.5 / period_s
    if f.ndim != 1 or f.size == 0 or not np.all(np.isfinite(f)) or f.min() <= 0 or f.max() >= nyquist:
        raise ConfigError("frequencies_hz", f"grid spans [{np.nanmin(f):g}, {np.nanmax(f):g}] Hz",
                          f"values in (0, {nyquist:g}) Hz, the open interval up to Nyquist")
    return f


def _index(names: tuple[str, ...], name: str, what: str) -> int:
    try:
        return names.index(name)
    except ValueError:
        raise ConfigError(what, f"{name!r} is not one of {names}", ", ".join(names)) from None


def _stacked(parts: LoopParts):
    """Block-diagonal stacking: offsets of each block's inputs, outputs and states."""
    u_names = tuple(n for blk in parts.blocks for n in blk.inputs)
    y_names = parts.outputs
    return u_names, y_names


def _link_matrix(parts: LoopParts, zinv: np.ndarray) -> np.ndarray:
    """``M(z)`` with ``u_all = M y_all + E w``: ``z^-N`` at (target, source), shape (F, nu, ny)."""
    u_names, y_names = _stacked(parts)
    m = np.zeros((zinv.size, len(u_names), len(y_names)), dtype=complex)
    for ln in parts.links:
        row, col = _index(u_names, ln.target, "link"), _index(y_names, ln.source, "link")
        m[:, row, col] = zinv ** ln.delay_samples
    return m


def _external_matrix(parts: LoopParts) -> np.ndarray:
    u_names, _ = _stacked(parts)
    ext = parts.inputs
    e = np.zeros((len(u_names), len(ext)))
    for j, name in enumerate(ext):
        e[u_names.index(name), j] = 1.0
    return e


def block_response(blk: Block, z: np.ndarray) -> np.ndarray:
    """``C (zI - A)^-1 B + D`` of one block at each ``z``, shape (F, p, m)."""
    from .discrete_loop import _frequency_response

    if blk.a.shape[0] == 0:
        return np.broadcast_to(blk.d.astype(complex), (z.size, *blk.d.shape)).copy()
    return _frequency_response(blk.a, blk.b, blk.c, blk.d, z)


def loop_response(parts: LoopParts, freq_hz) -> np.ndarray:
    """Frequency response from the external inputs to every output, shape (F, ny, n_ext)."""
    f = check_frequencies(freq_hz, parts.period_s)
    z = np.exp(2j * np.pi * f * parts.period_s)
    g_blocks = [block_response(blk, z) for blk in parts.blocks]
    ny = sum(g.shape[1] for g in g_blocks)
    nu = sum(g.shape[2] for g in g_blocks)
    g = np.zeros((z.size, ny, nu), dtype=complex)
    r = c = 0
    for gb in g_blocks:
        g[:, r:r + gb.shape[1], c:c + gb.shape[2]] = gb
        r, c = r + gb.shape[1], c + gb.shape[2]
    m = _link_matrix(parts, 1.0 / z)
    e = _external_matrix(parts)
    # y = G (M y + E w)  ->  (I - G M) y = G E w
    lhs = np.eye(ny) - g @ m
    return np.linalg.solve(lhs, g @ e)


def state_space(parts: LoopParts) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The loop as one discrete state-space system ``(A, B, C, D)``, delays as shift registers.

    State: the blocks' states, then one register of ``N`` samples per link with
    ``N >= 1`` (newest first). Inputs: :attr:`LoopParts.inputs`; outputs:
    :attr:`LoopParts.outputs`. Links without delay are closed algebraically
    (``(I - D M0)`` must be invertible: no algebraic loop through the same sample).
    """
    a_blk = [blk.a for blk in parts.blocks]
    nx = sum(a.shape[0] for a in a_blk)
    u_names, y_names = _stacked(parts)
    nu, ny = len(u_names), len(y_names)
    a = np.zeros((nx, nx))
    b = np.zeros((nx, nu))
    c = np.zeros((ny, nx))
    d = np.zeros((ny, nu))
    ix = iu = iy = 0
    for blk in parts.blocks:
        n, m, p = blk.a.shape[0], blk.b.shape[1], blk.c.shape[0]
        a[ix:ix + n, ix:ix + n], b[ix:ix + n, iu:iu + m] = blk.a, blk.b
        c[iy:iy + p, ix:ix + n], d[iy:iy + p, iu:iu + m] = blk.c, blk.d
        ix, iu, iy = ix + n, iu + m, iy + p
    delayed = [ln for ln in parts.links if ln.delay_samples > 0]
    nr = sum(ln.delay_samples for ln in delayed)
    n_all = nx + nr
    m0 = np.zeros((nu, ny))
    for ln in parts.links:
        if ln.delay_samples == 0:
            m0[u_names.index(ln.target), y_names.index(ln.source)] = 1.0
    r_sel = np.zeros((nu, n_all))          # u_target[k] = oldest register entry
    head = np.zeros((n_all, ny))           # newest register entry <- y_source[k]
    shift = np.zeros((n_all, n_all))
    r0 = nx
    for ln in delayed:
        n = ln.delay_samples
        r_sel[u_names.index(ln.target), r0 + n - 1] = 1.0
        head[r0, y_names.index(ln.source)] = 1.0
        shift[r0 + 1:r0 + n, r0:r0 + n - 1] = np.eye(n - 1)
        r0 += n
    e = _external_matrix(parts)
    c_full = np.hstack([c, np.zeros((ny, nr))])
    gi = np.linalg.inv(np.eye(ny) - d @ m0)
    cy = gi @ (c_full + d @ r_sel)           # y = cy X + dy w
    dy = gi @ d @ e
    cu = m0 @ cy + r_sel                     # u = cu X + du w
    du = m0 @ dy + e
    a_full = np.zeros((n_all, n_all))
    a_full[:nx, :nx] = a
    a_full += shift
    b_full = np.zeros((n_all, nu))
    b_full[:nx] = b
    a_cl = a_full + b_full @ cu + head @ cy
    b_cl = b_full @ du + head @ dy
    return a_cl, b_cl, cy, dy


def _require_two_port(h: np.ndarray, what: str) -> None:
    """One line where a two-port notion meets an n-port."""
    shape = np.shape(h)[-2:]
    if shape != (2, 2):
        raise ConfigError(what, f"a two-port notion, given a {shape[0]}x{shape[-1]} matrix",
                          "the 2x2 H of one operator and one environment port: "
                          "NPort.select(operator, environment).hybrid()")


def hybrid_from_admittance(y: np.ndarray) -> np.ndarray:
    """H from the admittance ``[v_m; v_s] = Y [f_h; f_e]`` (the module's conventions), (..., 2, 2).

    The closed form of :func:`hybrid_blocks` for one operator and one environment port::

        h11 = 1/y11,  h12 = -y12/y11,  h21 = -y21/y11,  h22 = y21 y12 / y11 - y22
    """
    _require_two_port(y, "hybrid_from_admittance")
    y11, y12, y21, y22 = y[..., 0, 0], y[..., 0, 1], y[..., 1, 0], y[..., 1, 1]
    h = np.empty(y.shape, dtype=complex)
    h[..., 0, 0] = 1.0 / y11
    h[..., 0, 1] = -y12 / y11
    h[..., 1, 0] = -y21 / y11
    h[..., 1, 1] = y21 * y12 / y11 - y22
    return h


def hybrid_blocks(y: np.ndarray, operators, environments) -> np.ndarray:
    """The n-port hybrid matrix from the admittance ``v = Y f``, shape (..., n, n).

    Parameters
    ----------
    y : ndarray, shape (..., n, n)
        Port admittance (m/s per N), rows velocities, columns forces, in port order.
    operators, environments : sequence of int
        The indices of the operator ports ``o`` and environment ports ``e`` (together
        every port once).

    Returns
    -------
    ndarray, shape (..., n, n)
        ``H`` with ``[f_o; -v_e] = H [v_o; f_e]``, operator ports first (in the order
        given), then environment ports: solving ``v_o = Y_oo f_o + Y_oe f_e`` for ``f_o``
        and substituting into ``v_e = Y_eo f_o + Y_ee f_e``::

            H = [[ Y_oo^-1,          -Y_oo^-1 Y_oe              ],
                 [ -Y_eo Y_oo^-1,     Y_eo Y_oo^-1 Y_oe - Y_ee  ]]

        Without operator ports ``H = -Y_ee``; without environment ports ``H = Y_oo^-1``
        (the impedance).
    """
    o, e = list(operators), list(environments)
    n = y.shape[-1]
    if sorted(o + e) != list(range(n)):
        raise ValueError(f"ports {o} + {e} must name each of the {n} ports once")
    y = np.asarray(y, dtype=complex)
    y_oo, y_oe = y[..., o, :][..., :, o], y[..., o, :][..., :, e]
    y_eo, y_ee = y[..., e, :][..., :, o], y[..., e, :][..., :, e]
    h = np.empty(y.shape, dtype=complex)
    no = len(o)
    if no:
        # one LU per frequency for Y_oo^-1 [I, Y_oe]; Y_eo Y_oo^-1 = (Y_oo^-T Y_eo^T)^T
        eye = np.broadcast_to(np.eye(no, dtype=complex), y_oo.shape)
        sol = np.linalg.solve(y_oo, np.concatenate([eye, y_oe], axis=-1))
        z_oo, g_oe = sol[..., :, :no], sol[..., :, no:]
        h[..., :no, :no] = z_oo
        h[..., :no, no:] = -g_oe
        h[..., no:, :no] = -y_eo @ z_oo
        h[..., no:, no:] = y_eo @ g_oe - y_ee
    else:
        h[...] = -y_ee
    return h


@dataclass(frozen=True)
class NPort:
    """A loop's port admittance on a grid, with its ports.

    Attributes
    ----------
    freq_hz : ndarray, shape (F,)
    ports : tuple of Port
        The ports in the order of the matrix's rows and columns (roster order): each
        names its device, its load, its force input and its velocity output.
    admittance : ndarray, shape (F, n, n)
        ``v = Y f`` at ``z = e^{jwT}`` (m/s per N): ``Y[:, i, j]`` is the velocity of port
        ``i`` per force of port ``j``, each force in its port's sign convention
        (:class:`~bilateral.analysis.loop_parts.Port`).
    """

    freq_hz: np.ndarray
    ports: tuple[Port, ...]
    admittance: np.ndarray

    @property
    def devices(self) -> tuple[str, ...]:
        """The ports' device names, in order."""
        return tuple(p.device for p in self.ports)

    @property
    def power_admittance(self) -> np.ndarray:
        """``Y diag(sign)``: velocity against the force acting *on* each device, so that
        ``Re(f^H Y_p f)`` is the power into the loop; symmetric for a reciprocal loop."""
        signs = np.array([p.sign for p in self.ports])
        return self.admittance * signs[None, None, :]

    def impedance(self) -> np.ndarray:
        """``Z = Y^-1`` (N per m/s): the port forces that hold the velocities ``v``."""
        return np.linalg.inv(self.admittance)

    def select(self, *devices: str) -> NPort:
        """The n-port of the named ports alone, in the order given; every other port left
        free (its force 0), so the sub-matrix of ``Y`` is exact."""
        idx = [_index(self.devices, d, "port") for d in devices]
        return NPort(self.freq_hz, tuple(self.ports[i] for i in idx),
                     self.admittance[:, idx][:, :, idx])

    @property
    def hybrid_ports(self) -> tuple[Port, ...]:
        """The ports in the order of :meth:`hybrid`'s rows: the operators, then the environments."""
        return tuple(p for p in self.ports if p.kind == "operator") + tuple(
            p for p in self.ports if p.kind == "environment")

    def hybrid(self) -> np.ndarray:
        """``H`` with ``[f_o; -v_e] = H [v_o; f_e]`` (:func:`hybrid_blocks`), ports in
        :attr:`hybrid_ports` order; for one master at a hand and one slave at a wall,
        today's 2x2 H (:func:`hybrid_from_admittance`, the same floating-point operations)."""
        o = [i for i, p in enumerate(self.ports) if p.kind == "operator"]
        e = [i for i, p in enumerate(self.ports) if p.kind == "environment"]
        if o == [0] and e == [1]:
            return hybrid_from_admittance(self.admittance)
        return hybrid_blocks(self.admittance, o, e)


def port_admittance(parts: LoopParts, freq_hz) -> NPort:
    """The loop's n-port: ``v = Y f`` over :attr:`LoopParts.ports`, shape (F, n, n)."""
    resp = loop_response(parts, freq_hz)
    rows = [_index(parts.outputs, p.velocity, f"port {p.device} velocity") for p in parts.ports]
    cols = [_index(parts.inputs, p.force, f"port {p.device} force") for p in parts.ports]
    return NPort(check_frequencies(freq_hz, parts.period_s), parts.ports, resp[:, rows][:, :, cols])


def admittance(parts: LoopParts, freq_hz) -> np.ndarray:
    """``Y(e^jwT)`` of the loop's ports (:func:`port_admittance`); for the two-device worlds
    ``[v_m; v_s]`` against ``[f_h; f_e]``, shape (F, 2, 2)."""
    return port_admittance(parts, freq_hz).admittance


def hybrid_model(scenario, freq_hz, operating_point: str = "rest") -> np.ndarray:
    """The model hybrid matrix of a scenario on a grid (Hz), shape (F, n, n) (2x2 for a pair)."""
    return port_admittance(loop_parts(scenario, operating_point), freq_hz).hybrid()


# -- derived measures ---------------------------------------------------------------------
def environment_impedance(freq_hz, period_s: float, stiffness_n_per_m: float = 0.0,
                          damping_n_s_per_m: float = 0.0, mass_kg: float = 0.0,
                          substeps: int = 10) -> np.ndarray:
    """``Z_e`` of a spring-damper-mass in the port conventions (sample-mean force over sampled velocity).

    The simulation evaluates the wall's force ``k x + d v`` at the start of each of the
    ``n`` physics sub-steps (``dt = T / n``) of semi-implicit Euler, whose positions
    obey ``x_{j+1} = x_j + dt v_{j+1}``, so ``x = v dt / (1 - e^{-jw dt})`` (the
    continuous ``v / (jw)`` leads by ``w dt / 2``), and records the sample mean, the
    mean of ``e^{jw t_j}`` against ``t_k`` being ``(e^{jwT} - 1) / (n (e^{jw dt} - 1))``::

        Z_e = (k dt / (1 - e^{-jw dt}) + d + jw m) (e^{jwT} - 1) / (n (e^{jw dt} - 1))

    exact for a sinusoid, and ``k / (jw) + d + jw m`` as ``T -> 0``.
    """
    w = 2.0 * np.pi * np.asarray(freq_hz, dtype=float)
    dt = period_s / substeps
    z_sub = np.exp(1j * w * dt)
    spring = stiffness_n_per_m * dt / (1.0 - 1.0 / z_sub)
    mean = (np.exp(1j * w * period_s) - 1.0) / (substeps * (z_sub - 1.0))
    return (spring + damping_n_s_per_m + 1j * w * mass_kg) * mean


# environments of the Z_t figure and table: name -> (k N/m, d N s/m); "rigid" is Z_e = inf
ENVIRONMENTS = {"free": (0.0, 0.0), "spring": (1000.0, 0.0), "spring_damper": (1000.0, 20.0),
                "rigid": (math.inf, 0.0)}


def environment_z(name_or_kd, freq_hz, period_s: float, substeps: int = 10) -> np.ndarray:
    """``Z_e`` on the grid for an entry of :data:`ENVIRONMENTS` or a ``(k, d)`` pair."""
    k, d = ENVIRONMENTS[name_or_kd] if isinstance(name_or_kd, str) else name_or_kd
    if math.isinf(k):
        return np.full(np.shape(freq_hz), np.inf, dtype=complex)
    return environment_impedance(freq_hz, period_s, k, d, substeps=substeps)


def transmitted_impedance(h: np.ndarray, z_e) -> np.ndarray:
    """``Z_t = h11 - h12 h21 Z_e / (1 + h22 Z_e)``; ``Z_e = inf`` gives the rigid limit (2x2 H only)."""
    _require_two_port(h, "transmitted_impedance")
    h11, h12, h21, h22 = h[..., 0, 0], h[..., 0, 1], h[..., 1, 0], h[..., 1, 1]
    z_e = np.asarray(z_e, dtype=complex)
    if np.all(np.isinf(z_e)):
        return h11 - h12 * h21 / h22
    return h11 - h12 * h21 * z_e / (1.0 + h22 * z_e)


def z_width(h: np.ndarray) -> dict[str, np.ndarray]:
    """Free-space and rigid-environment impedances and their ratio (the Z-width), per frequency.

    A two-port notion (one operator, one environment): any H but 2x2 is refused in one line.
    """
    _require_two_port(h, "z_width")
    z_free = h[..., 0, 0]
    z_rigid = transmitted_impedance(h, np.inf)
    return {"z_free": z_free, "z_rigid": z_rigid,
            "z_width_db": 20.0 * np.log10(np.abs(z_rigid) / np.abs(z_free))}


def perceived_parameters(freq_hz: np.ndarray, z_t: np.ndarray,
                         device_mass_kg: float | None = None) -> dict:
    """Stiffness, damping and mass of ``Z_t(jw) ≈ k/(jw) + d + jw m``, least squares on the grid.

    ``jw Z_t = k + jw d - w^2 m`` is linear in ``(k, d, m)``: real part
    ``k - w^2 m``, imaginary part ``w d``. Pass a low-frequency grid (well below the
    loop's bandwidth) for the parameters the operator perceives in slow motion.

    Returns
    -------
    dict
        ``stiffness_n_per_m``, ``damping_n_s_per_m``, ``mass_kg``; ``fit_r2``, the share
        of ``jw Z_t``'s variation the three parameters explain, ``1 - |r|^2 / |q - mean q|^2``
        over real and imaginary parts (1: ``Z_t`` is a spring-damper-mass on the grid; a
        low value: the parameters describe it poorly); and ``implausible``, the reasons
        not to read them as a feel (empty when plausible): a negative stiffness, damping or
        mass (an active port), a mass over :data:`MASS_LIMIT_FACTOR` times
        ``device_mass_kg`` (the devices' own), a fit with ``fit_r2`` < :data:`FIT_R2_MIN`.
    """
    w = 2.0 * np.pi * np.asarray(freq_hz, dtype=float)
    q = 1j * w * np.asarray(z_t)
    rows = np.concatenate([np.stack([np.ones_like(w), np.zeros_like(w), -w**2], axis=1),
                           np.stack([np.zeros_like(w), w, np.zeros_like(w)], axis=1)])
    rhs = np.concatenate([q.real, q.imag])
    scale = np.abs(rows).max(axis=0)
    sol, *_ = np.linalg.lstsq(rows / scale, rhs, rcond=None)
    k, d, m = sol / scale
    resid = rhs - rows @ (sol / scale)
    spread = float(np.sum((rhs - rhs.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / spread if spread > 0 else 1.0
    flags = [f"negative {name} ({value:.3g} {unit})"
             for name, value, unit in (("stiffness", k, "N/m"), ("damping", d, "N s/m"),
                                       ("mass", m, "kg")) if value < 0]
    if device_mass_kg is not None and m > MASS_LIMIT_FACTOR * device_mass_kg:
        flags.append(f"mass {m:.3g} kg over {MASS_LIMIT_FACTOR:g} x the devices' {device_mass_kg:.3g} kg")
    if r2 < FIT_R2_MIN:
        flags.append(f"poor fit (R² {r2:.2f} < {FIT_R2_MIN:g})")
    return {"stiffness_n_per_m": float(k), "damping_n_s_per_m": float(d), "mass_kg": float(m),
            "fit_r2": r2, "implausible": flags}


# a perceived mass above this many times the devices' own is no feel of the devices: the fit
# absorbs a resonance or a delay's phase into -w^2 m (the thesis's devices: 0.5 kg each)
MASS_LIMIT_FACTOR = 10.0
# below this share of variance explained, (k, d, m) do not describe Z_t on the band
FIT_R2_MIN = 0.9


def ohnishi_terms(h: np.ndarray, freq_hz: np.ndarray, nominal_mass_kg: float,
                  z_e: np.ndarray) -> dict[str, np.ndarray]:
    """The DOB school's two figures of merit, per frequency (0 is ideal for both).

    After Iida and Ohnishi (2004), who judge *operationality* by the force it takes
    to move the master in free motion and *reproducibility* by how closely the
    operator feels the environment; here in these normalised forms:

    * ``operationality = |h11| / (w M_n)``: the free-motion impedance in nominal
      masses. The thesis's common mode (errata E4: ``F_m + F_s = -(M_n/K_f) x_com''``
      with both devices moving together) gives ``2 / K_f`` at low frequency;
    * ``reproducibility = |Z_t - Z_e| / |Z_e|``: the relative error of the impedance
      felt against the environment ``Z_e`` (values of ``Z_e`` on the grid);
    * ``force_reproduction = |h12 - 1|``: the force tracking alone.
    """
    _require_two_port(h, "ohnishi_terms")
    w = 2.0 * np.pi * np.asarray(freq_hz, dtype=float)
    z_e = np.asarray(z_e, dtype=complex)
    return {"operationality": np.abs(h[..., 0, 0]) / (w * nominal_mass_kg),
            "reproducibility": np.abs(transmitted_impedance(h, z_e) - z_e) / np.abs(z_e),
            "force_reproduction": np.abs(h[..., 0, 1] - 1.0)}


def default_grid(period_s: float, n: int = 500, lo_hz: float = 0.1) -> np.ndarray:
    """Log-spaced grid from ``lo_hz`` to 0.9 Nyquist."""
    return np.logspace(math.log10(lo_hz), math.log10(0.45 / period_s), n)
