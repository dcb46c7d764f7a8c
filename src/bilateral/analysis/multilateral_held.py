"""The held object in the multilateral loop: linearised about the grasp, while both contacts press.

The held-object roster (``devices.held_object``: slave 1 grips one object from -x, slave 2
from +x; :mod:`bilateral.worlds.multilateral_held`) couples two devices through the object's
mass and its two contacts, each the push-only Kelvin-Voigt law (thesis eq 26)

    F_i = max(0, K_o delta_i + D_o delta_i')  while delta_i > 0, else 0,
    delta_1 = x_s1 - x_o,  delta_2 = x_o - x_s2,   m_o x_o'' = F_1 - F_2.

So the two slaves and the object are **one block** (``"grasp"``): per sample both slaves'
sensing, their views, the referenced modal law
(:func:`~bilateral.controllers.multilateral.modal_acceleration_referenced`, as the world
runs for a held object), their actuation, and the world's sub-steps in its order
(:func:`~bilateral.plants.grasped_object.held_object_forces` from the state at the
sub-step's start, each slave's :func:`~bilateral.sim._shared.motor_substep_rows`, then the
object's semi-implicit Euler step), with the object's ``x_o``, ``v_o`` as extra loop state.
Each master is its own block, as in :mod:`bilateral.analysis.multilateral_parts`; the
links between the slaves are links of the grasp block to itself.

The law is piecewise only through the contacts; where both press (``delta_i > 0`` and
``K_o delta_i + D_o delta_i' > 0`` at every sub-step) the sample is affine. Its Jacobian is
taken there, about the **operating point** of the grasp: the fixed point of the
delay-free loop with the hands holding still (:func:`grasp_operating_point`), both
contacts pressed at the grasping force the law holds (``F_1 = F_2 = (K/K_n) F_ref``
for the preset: the RFOB's force-constant mismatch). Perturbations are a fraction of the
squeeze (:data:`PERTURBATION_OF_SQUEEZE`) and every perturbed sample is checked to stay
pressed, so the difference quotients are exact to rounding (an affine map). An
operating point with a contact open (no grasp mode, ``grasp_force_n = 0``, ``K_o = 0``)
is refused in one line: there the push-only law has no linearisation.

Ports (``"rest"``, the n-port): the master's operator (``f_h``, ``v_m1``) and the held
object as the environment port: ``f_e_o`` is the force the object applies on an
environment (``+x``), which pushes the object with ``-f_e_o``; velocity ``v_o``. The
slaves meet no hand and no wall, so they are no ports; for the modes' impedance each
slave gets a probe force ``f_p_<tag>`` acting on it (an input, not a port).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..controllers.multilateral import modal_acceleration_referenced, mode_functions
from ..devices import device_actuate
from ..errors import ConfigError
from ..plants.grasped_object import held_object_forces
from ..sim._shared import motor_substep_rows
from .loop_parts import Block, Link, LoopParts, Port, register_world, roster_ports
from .multilateral_parts import (
    _loaded_physics,
    _port_physics,
    linear_scenario,
    link_samples,
    multilateral_parts,
)
from .two_port_worlds import _sense

# the Jacobian's perturbation, as a fraction of the smaller contact squeeze at the operating
# point: small enough that every perturbed sample stays pressed (checked), large enough that
# the rounding of the difference quotient, eps |x*| / h, stays near eps
PERTURBATION_OF_SQUEEZE = 0.25
# a contact force below this at the operating point counts as open: the fixed point of a grasp
# without a squeeze is 0 only to the rounding of its solve (eps times the states, far below 1 nN)
OPEN_BELOW_N = 1e-9
# the environment port of the held object (the object's velocity is the port's output)
OBJECT_PORT = Port("object", "wall", "f_e_o", "v_o")


class ContactOpen(Exception):
    """A sample of the grasp block met an open contact (the push-only law's other branch)."""


@dataclass(frozen=True)
class GraspPoint:
    """The grasp's operating point: the full state column and the contacts there."""

    state: np.ndarray          # (n_s,) the world's state rows at the fixed point
    squeeze_m: tuple           # (delta_1, delta_2), m
    force_n: tuple             # (F_1, F_2), N
    residual: float            # max |F(x*) - x*| of the world's sample at x*


def _device_step(sh, P, d, others, physics):
    """Device ``d``'s sample on ``S``: sensing, its view, the referenced law, actuation, ``physics``."""
    rows, view = sh.devs[d], sh.view[d]
    ds = rows.dev_s

    def sense(S):
        _sense(P, S, rows.dev_p.start, ds.start, S[rows.x, 0], S[rows.v, 0])
        return [S[ds.x_prev, 0], S[ds.v_prev, 0], S[ds.f_hat, 0], S[rows.x, 0], S[rows.v, 0]]

    def actuate(S, y, u):
        S[view.x + d, 0], S[view.v + d, 0], S[view.f + d, 0] = y[0], y[1], y[2]
        for m, j in enumerate(others):
            S[view.x + j, 0], S[view.v + j, 0], S[view.f + j, 0] = u[3 * m], u[3 * m + 1], u[3 * m + 2]
        a = modal_acceleration_referenced(P, sh.ctrl_p.start, S, view.start, sh.n, d, 0,
                                          sh.ref_p.start)
        return device_actuate(P, rows.dev_p.start, S, ds.start, 0, a)

    def step(S, u):
        y = sense(S)
        physics(S, actuate(S, y, u), u)
        return y

    return sense, actuate, step


def _grasp_step(sh, P, period, n_sub, ports: bool):
    """The two slaves and the object, one sample (module doc); ``ports``: ``f_e_o`` and the probes."""
    s1, s2 = sh.masters, sh.masters + 1
    others = [[j for j in range(sh.n) if j != d] for d in (s1, s2)]
    halves = [_device_step(sh, P, d, others[i], None) for i, d in enumerate((s1, s2))]
    r1, r2 = sh.devs[s1], sh.devs[s2]
    k_o, d_o, inv_m = P[sh.obj_p.stiffness, 0], P[sh.obj_p.damping, 0], P[sh.obj_p.inv_mass, 0]
    width = 3 * (sh.n - 1)
    dt = period / n_sub

    def step(S, u):
        y1, y2 = halves[0][0](S), halves[1][0](S)
        i1 = halves[0][1](S, y1, u[:width])
        i2 = halves[1][1](S, y2, u[width:2 * width])
        f_obj, p1, p2 = (u[2 * width], u[2 * width + 1], u[2 * width + 2]) if ports else (0.0, 0.0, 0.0)
        x1, v1, x2, v2, xo, vo = (S[r1.x, 0], S[r1.v, 0], S[r2.x, 0], S[r2.v, 0],
                                  S[sh.x_o, 0], S[sh.v_o, 0])
        y = y1 + y2 + [xo, vo]
        for _ in range(n_sub):
            # the world's sub-step (worlds/multilateral_held.py), the contacts from its start
            f1, f2 = held_object_forces(k_o, d_o, x1, v1, xo, vo, x2, v2)
            if not (x1 - xo > 0.0 and x2 < xo and k_o * (x1 - xo) + d_o * (v1 - vo) > 0.0
                    and k_o * (xo - x2) + d_o * (vo - v2) > 0.0):
                raise ContactOpen
            x1, v1, _ = motor_substep_rows(P, r1.motor.start, 0, i1, -f1 + p1, x1, v1, dt)
            x2, v2, _ = motor_substep_rows(P, r2.motor.start, 0, i2, f2 + p2, x2, v2, dt)
            vo = vo + (f1 - f2 - f_obj) * inv_m * dt
            xo = xo + vo * dt
        S[r1.x, 0], S[r1.v, 0], S[r2.x, 0], S[r2.v, 0], S[sh.x_o, 0], S[sh.v_o, 0] = x1, v1, x2, v2, xo, vo
        return y

    return step


@dataclass(frozen=True)
class _Side:
    """A block's sample on the world's full state rows, before its Jacobian is taken."""

    name: str
    step: object
    rows: np.ndarray
    inputs: tuple
    outputs: tuple

    def flat(self, n_s, state, u):
        S = np.zeros((n_s, 1))
        S[self.rows, 0] = state
        y = self.step(S, np.asarray(u, dtype=float))
        return S[self.rows, 0].copy(), np.asarray(y, dtype=float)


def _block(side: _Side, n_s: int, x0: np.ndarray, h: float) -> Block:
    """The Jacobian of ``side`` about its rows' values ``x0`` (inputs 0), steps ``h`` (module doc)."""
    n_x, n_u = side.rows.size, len(side.inputs)
    u0 = np.zeros(n_u)
    f0, y0 = side.flat(n_s, x0, u0)
    a, c = np.zeros((n_x, n_x)), np.zeros((y0.size, n_x))
    for j in range(n_x):
        f, y = side.flat(n_s, x0 + h * np.eye(n_x)[j], u0)
        a[:, j], c[:, j] = (f - f0) / h, (y - y0) / h
    b, d = np.zeros((n_x, n_u)), np.zeros((y0.size, n_u))
    for j in range(n_u):
        f, y = side.flat(n_s, x0, h * np.eye(n_u)[j])
        b[:, j], d[:, j] = (f - f0) / h, (y - y0) / h
    # rows the loop never touches (the functional observer's when unused), as block_from_step
    eye = np.eye(n_x)
    idle = np.array([np.array_equal(a[:, j], eye[:, j]) and np.array_equal(a[j], eye[j])
                     and not b[j].any() and not c[:, j].any() for j in range(n_x)])
    keep = ~idle
    return Block(side.name, a[np.ix_(keep, keep)], b[keep], c[:, keep], d, side.inputs, side.outputs,
                 tuple(int(r) for r in side.rows[keep]))


def _outputs(tag: str) -> tuple[str, ...]:
    """What a device sends (encoder, velocity, RFOB force) and its true motion, as the other rosters."""
    return (f"x_{tag}_enc", f"v_{tag}_hat", f"f_{tag}_hat", f"x_{tag}", f"v_{tag}")


def _sides(sh, P, period, n_sub, loaded: bool) -> list[_Side]:
    """The masters' sides and the grasp side of a held-object shape ``sh``."""
    tags = [dv.tag for dv in sh.roster.devices]
    sides = []
    for d in range(sh.masters):
        rows = sh.devs[d]
        others = [j for j in range(sh.n) if j != d]
        inputs = tuple(f"{q}_{tags[j]}@{tags[d]}" for j in others for q in ("x", "v", "f"))
        inputs += () if loaded else (f"f_h_{tags[d]}",)
        physics = (_loaded_physics(sh, P, d, period, n_sub) if loaded
                   else _port_physics(rows, P, 1.0, period, n_sub))
        sides.append(_Side(tags[d], _device_step(sh, P, d, others, physics)[2],
                           np.array([rows.x, rows.v, *range(rows.dev_s.start, rows.dev_s.stop)]),
                           inputs, _outputs(tags[d])))
    inputs, outputs, rows = (), (), []
    for d in (sh.masters, sh.masters + 1):
        r = sh.devs[d]
        inputs += tuple(f"{q}_{tags[j]}@{tags[d]}" for j in range(sh.n) if j != d for q in ("x", "v", "f"))
        outputs += _outputs(tags[d])
        rows += [r.x, r.v, *range(r.dev_s.start, r.dev_s.stop)]
    if not loaded:
        inputs += (OBJECT_PORT.force, *(f"f_p_{tags[d]}" for d in (sh.masters, sh.masters + 1)))
    sides.append(_Side("grasp", _grasp_step(sh, P, period, n_sub, not loaded),
                       np.array(rows + [sh.x_o, sh.v_o]), inputs, outputs + ("x_o", "v_o")))
    return sides


def _jacobians(sides, n_s, state: np.ndarray, squeeze: float) -> tuple[Block, ...]:
    """Each side's block: the masters by unit steps about 0 (linear), the grasp about ``state``."""
    blocks = []
    for side in sides:
        if side.name != "grasp":
            blocks.append(_block(side, n_s, np.zeros(side.rows.size), 1.0))
            continue
        h = PERTURBATION_OF_SQUEEZE * squeeze
        for _ in range(30):
            try:
                blocks.append(_block(side, n_s, state[side.rows], h))
                break
            except ContactOpen:
                h *= 0.5
        else:
            raise ConfigError("devices.held_object", "a contact opens under every perturbation of "
                              "the operating point", "an operating point with both contacts pressed")
    return tuple(blocks)


def _links(sh, delay_samples: int) -> tuple[Link, ...]:
    tags = [dv.tag for dv in sh.roster.devices]
    return tuple(Link(f"{q}_{tags[j]}{suffix}", f"{q}_{tags[j]}@{tags[d]}", delay_samples)
                 for j, d in sh.link_pairs for q, suffix in (("x", "_enc"), ("v", "_hat"), ("f", "_hat")))


def closed_sample(sh, sides, state: np.ndarray) -> np.ndarray:
    """One sample of the delay-free loop on the world's full state column (nonlinear: the
    world's contact law), the hands holding; raises :class:`ContactOpen` if a contact opens."""
    outputs = {}
    for side in sides:
        # a side's outputs are taken before it reads its inputs (its sensing)
        _, y = side.flat(sh.n_s, state[side.rows], np.zeros(len(side.inputs)))
        outputs.update(zip(side.outputs, y, strict=True))
    nxt = state.copy()
    for side in sides:
        u = [outputs[_source(name)] if "@" in name else 0.0 for name in side.inputs]
        nxt[side.rows] = side.flat(sh.n_s, state[side.rows], u)[0]
    return nxt


def _closed_jacobian(sh, sides, state, index, h) -> np.ndarray:
    """The delay-free loop's Jacobian on the state rows ``index`` about ``state``, steps ``h``
    (halved until every perturbed sample stays pressed: the sample is affine there)."""
    for _ in range(30):
        try:
            f0 = closed_sample(sh, sides, state)[index]
            a = np.zeros((index.size, index.size))
            for j, row in enumerate(index):
                moved = state.copy()
                moved[row] += h
                a[:, j] = (closed_sample(sh, sides, moved)[index] - f0) / h
            return a
        except ContactOpen:
            h *= 0.5
    raise ConfigError("devices.held_object", "a contact opens under every perturbation of the grasp",
                      "an operating point with both contacts pressed")


def _source(target: str) -> str:
    """The output a link carries into input ``target`` (``x_s2@s1`` <- ``x_s2_enc``)."""
    q, rest = target.split("_", 1)
    return f"{q}_{rest.split('@')[0]}" + {"x": "_enc", "v": "_hat", "f": "_hat"}[q]


# the operating points found, by the scenario's sections (the margin, its report and the
# n-port of one command ask for the same one)
_POINTS: dict[str, GraspPoint] = {}


def grasp_operating_point(scenario) -> GraspPoint:
    """The fixed point of the delay-free loop with the hands holding (module doc), checked pressed.

    Raises
    ------
    ConfigError
        A contact open at the operating point (one line naming the key that leaves it open).
    """
    key = repr(sorted(scenario.sections.items()))
    if key not in _POINTS:
        if len(_POINTS) > 16:
            _POINTS.clear()
        _POINTS[key] = _operating_point(scenario)
    return _POINTS[key]


def _operating_point(scenario) -> GraspPoint:
    # the variant for the scenario's plug-in hands (the world's own without): the masters'
    # held hands run its sub-steps (multilateral_parts._loaded_physics)
    from ..plugins.multilateral_world import shape_of

    sh = shape_of(scenario)
    lin = linear_scenario(scenario, loaded=True)
    P = sh.param_column(lin)[:, None].copy()
    obj, ctrl = lin.sections["object"], lin.controller
    functions = mode_functions(ctrl, sh.n)
    if obj.stiffness_n_per_m <= 0.0:
        raise ConfigError("object.stiffness_n_per_m", "0 N/m: the contacts hold no squeeze at rest, "
                          "so no pressed operating point exists", "> 0 N/m for the loop analysis")
    sides = _sides(sh, P, lin.sim.period_s, lin.sim.substeps, loaded=True)
    # a pressed guess: the squeeze the reference would hold (or 1 mm per N/mm without one);
    # the sample is affine while pressed, so one solve from it is the fixed point, and a
    # second from there (its Jacobian about the point itself) only confirms it
    state = np.zeros(sh.n_s)
    s = max(ctrl.grasp_force_n, 1.0) / obj.stiffness_n_per_m
    for d, x in ((sh.masters, s), (sh.masters + 1, -s)):
        # at rest there: the encoder's last reading too (else the velocity filter sees a jump)
        state[sh.devs[d].x] = state[sh.devs[d].dev_s.x_prev] = x
    index = np.array([r for side in sides for r in side.rows], dtype=np.int64)
    for _ in range(2):
        a = _closed_jacobian(sh, sides, state, index, PERTURBATION_OF_SQUEEZE * _squeeze(sh, state))
        # rows the loop never touches (the functional observer's when unused): left at 0
        live = np.array([not (np.array_equal(a[:, j], np.eye(index.size)[j])
                              and np.array_equal(a[j], np.eye(index.size)[j])) for j in range(index.size)])
        a, rows = a[np.ix_(live, live)], index[live]
        offset = closed_sample(sh, sides, state)[rows] - a @ state[rows]
        state = np.zeros(sh.n_s)
        state[rows] = np.linalg.solve(np.eye(rows.size) - a, offset)
        squeeze, force = _contacts(sh, P, state)
        if min(squeeze) <= 0.0 or min(force) <= OPEN_BELOW_N:
            _refuse_open(ctrl, functions, squeeze, force)
    residual = float(np.abs(closed_sample(sh, sides, state) - state).max())
    return GraspPoint(state, squeeze, force, residual)


def _squeeze(sh, state) -> float:
    x1, x2, xo = state[sh.devs[sh.masters].x], state[sh.devs[sh.masters + 1].x], state[sh.x_o]
    return float(min(x1 - xo, xo - x2))


def _contacts(sh, P, state):
    x1, v1 = state[sh.devs[sh.masters].x], state[sh.devs[sh.masters].v]
    x2, v2 = state[sh.devs[sh.masters + 1].x], state[sh.devs[sh.masters + 1].v]
    xo, vo = state[sh.x_o], state[sh.v_o]
    f1, f2 = held_object_forces(P[sh.obj_p.stiffness, 0], P[sh.obj_p.damping, 0], x1, v1, xo, vo, x2, v2)
    return (float(x1 - xo), float(xo - x2)), (float(f1), float(f2))


def _refuse_open(ctrl, functions, squeeze, force):
    where = (f"contact squeezes {squeeze[0]:.3g} m, {squeeze[1]:.3g} m, forces {force[0]:.3g} N, "
             f"{force[1]:.3g} N at the operating point: a contact open, where the push-only law "
             "has no linearisation")
    if "grasp" not in functions:
        raise ConfigError("controller.mode_functions", f"no 'grasp' mode ({where})",
                          "a 'grasp' mode with controller.grasp_force_n > 0 (both contacts pressed)")
    if ctrl.grasp_force_n <= 0.0:
        raise ConfigError("controller.grasp_force_n", f"{ctrl.grasp_force_n:g} N ({where})",
                          "> 0 N (both contacts pressed)")
    raise ConfigError("devices.held_object", where, "an operating point with both contacts pressed")


def held_parts(scenario, operating_point: str = "rest", delay_samples: int | None = None) -> LoopParts:
    """The held-object roster's loop (module doc) about its grasp's operating point.

    ``"loaded"``: the hands holding still, no inputs (the margin); ``"rest"``: the masters'
    operators and the object's environment as ports, the slaves' probe forces as further
    inputs (no ports). Every link ``delay_samples`` long (default the ``[channel]``'s,
    :func:`~bilateral.analysis.multilateral_parts.link_samples`).
    """
    from ..plugins.multilateral_world import shape_of

    sh = shape_of(scenario)
    point = grasp_operating_point(scenario)
    loaded = operating_point == "loaded"
    lin = linear_scenario(scenario, loaded)
    P = sh.param_column(lin)[:, None].copy()
    sides = _sides(sh, P, lin.sim.period_s, lin.sim.substeps, loaded)
    blocks = _jacobians(sides, sh.n_s, point.state, min(point.squeeze_m))
    n_link = link_samples(scenario.channel, lin.sim.period_s) if delay_samples is None else delay_samples
    # the masters' operators (roster_ports: the slaves meet no hand or wall), then the object
    ports = () if loaded else (*roster_ports(sh.roster), OBJECT_PORT)
    note = (f"about the grasp: both contacts pressed at {point.force_n[0]:.4g} N and "
            f"{point.force_n[1]:.4g} N (linear while both press)")
    return LoopParts(blocks, _links(sh, n_link), lin.sim.period_s,
                     (f"every link {n_link} samples", operating_point, note), ports=ports)


@register_world("multilateral")
def roster_parts(scenario, operating_point: str = "rest", delay_samples: int | None = None) -> LoopParts:
    """The multilateral world's loop for any roster: :func:`held_parts` for a held object,
    else :func:`~bilateral.analysis.multilateral_parts.multilateral_parts`."""
    from ..worlds.multilateral import shape_of

    held = shape_of(scenario).held
    build = held_parts if held else multilateral_parts
    return build(scenario, operating_point, delay_samples)
