"""The ``multilateral`` world: k masters and p slaves under control by modes (thesis §1 eq 9).

Each of the ``n = k + p`` devices (1 <= k, p; n <= 6) is the thesis's device
(motor, friction, encoder, DOB, RFOB: :mod:`bilateral.devices`); master ``i`` is held
by its own operator (hand model and intended motion, section ``[operator.i]``),
slave ``j`` meets its own environment (a wall or free space, ``[environment.j]``; a hand's or
a wall's law may be a plug-in's, ``operator.i.model``, ``environment.j.model``: a variant of
this module is built for them, :mod:`bilateral.plugins.multilateral_world`), or
slaves 1 and 2 hold one object between them (``devices.held_object``, ``[object]``; its
physics: :mod:`bilateral.worlds.multilateral_held`). Every ordered pair of devices is a
link with its own delay channel (the network world's channel models,
:mod:`bilateral.network.channel`; the model of ``[channel]``, or of the ``[link.g]`` that
names the link: :mod:`bilateral.worlds.multilateral_links`; each link its own draws).
The controller is the modal law of :mod:`bilateral.controllers.multilateral`: each
device evaluates every mode on its own view (its own estimates of this sample, the
others' as they arrived) and applies its own row of ``Q^-1``.

The roster is a compile-time shape: :func:`shape` builds, per ``(k, p)``, the
layouts, the phases and the compiled chunk (every device's rows constants, so the
lane loops vectorise). The shapes of the presets (``(1, 1)``, ``(2, 1)``,
``(1, 2)``, and ``(1, 2)`` holding an object) have their compiled entries written out
below, so numba finds them in its cache again; other shapes compile in each process
(``cache`` needs a module's top-level function).

Sample ``k`` (time ``t_k = k T``), the update map ``x[k+1] = f(k, x[k], u[k])``
with ``x`` the columns of ``S`` and the ring buffer, ``u`` the intents and the
links' delivery plans::

    1. operators  each master's intended motion x_int[k], v_int[k]
    2. sensing    every device: encoder, velocity, DOB, RFOB (SENSE, sim/phases.py);
                  each device's own estimates into its view
    3. channels   every device sends (x_enc, v_hat, f_hat) as packet k; every link's
                  receiver takes the newest packet arrived by t_k into its view
    4. controller every device: a_ref = its row of Q^-1 times the modal references
                  of its view (modal_acceleration)
    5. actuation  every device: DOB compensation, saturation -> i
    6. record     the signals at t_k
    7. physics    n_sub sub-steps: hands on the masters, walls on the slaves
    8. health     stop if a state is non-finite or runs away

It is longer than the house's ~400 lines because the world's shape is built, not written:
one class (:class:`Shape`) holds what the other worlds spread over module constants (rows,
phases, signals, packing, for any ``(k, p)``), and numba's cache needs the preset shapes'
entries written out at the top level (eight three-line functions); the held object's
physics and the link channels live in their own modules.

Why this order: as the network world's, every packet of sample ``k`` is sent before
any is received, so with zero delay each view is every device's estimate of the
same instant ``t_k`` and the law is the centralised one (for ``k = p = 1`` and the
default modes: the ``bilateral`` world's Table 2.1, to rounding; a test).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, reduce

import numpy as np
from numba import njit

from ..controllers import multilateral as law
from ..controllers.multilateral import (
    MultilateralParams,
    mode_references,
    pack_multilateral,
)
from ..errors import ConfigError
from ..layout import Layout, declare, span
from ..parameters import Params, param
from ..plants.grasped_object import HeldObjectParams
from ..plants.motor import MotorParams
from ..plants.operator import intended_motion, intent_seed
from ..plugins import kinds as plugin_kinds
from ..plugins import multilateral_building as plugged
from ..plugins.multilateral_building import DeviceOperatorParams, DeviceWallParams
from ..sim import assembly
from ..sim._shared import FINITE, LANES, POSITION, VELOCITY, chunk_columns, chunk_copy_3d
from ..sim.blocks import OPERATOR, WALL
from ..sim.checks import _check_substep_limits
from ..sim.loop import LoopSpec, linear_walls_only, run_loop
from ..sim.params import STRUCTURAL, TWO_DEVICE_SECTIONS

# the held object couples two devices: its physics chains the masters' hand sub-steps with it
from ..sim.phases import Hand, Wall, physics_phase, sense_phase, uses_functional_observer
from ..sim.recording import RunEstimate, check_memory, record_counts, sample_times, select_signals
from ..sim.roster import Device, Link, Roster, init_devices, pack_devices
from ..sim.sample import chunk_runner, ring_back
from ..sim.trajectory import Trajectory
from .multilateral_held import held_physics
from .multilateral_links import LINK_GROUPS, LinkDelayParams, LinkGroupParams, link_channels
from .multilateral_loops import control_all, receive_all, send_all

MAX_DEVICES = law.MAX_DEVICES
MAX_PER_ROLE = MAX_DEVICES - 1
# a batch must agree on these as on the loop's time base: they shape the compiled loop
SHAPE_KEYS = ("devices.masters", "devices.slaves", "devices.held_object")
# the delivery plans of link l are drawn from the child (sim.seed, LINK_STREAM + l) of the seed
LINK_STREAM = 100


@dataclass(frozen=True)
class DevicesParams(Params):
    """How many masters and slaves (the roster's shape)."""

    masters: int = param(2, lo=1, hi=MAX_PER_ROLE, doc="k: masters, each held by its operator "
                         "(sections [master.i], [operator.i])", source="issue 23: 1 <= k, k + p <= 6")
    slaves: int = param(1, lo=1, hi=MAX_PER_ROLE, doc="p: slaves, each at its environment "
                        "(sections [slave.j], [environment.j])", source="issue 23: 1 <= p, k + p <= 6")
    held_object: bool = param(False, doc="true: slave.1 (from -x) and slave.2 (from +x) hold one "
                              "object between them (section [object]; needs slaves = 2, and the "
                              "[environment.j] sections are unused)",
                              source="issue 23: a shared grasped object between two slaves")


SECTIONS: dict[str, type] = {
    "sim": TWO_DEVICE_SECTIONS["sim"],
    "devices": DevicesParams,
    **{f"master.{i}": MotorParams for i in range(1, MAX_PER_ROLE + 1)},
    **{f"slave.{j}": MotorParams for j in range(1, MAX_PER_ROLE + 1)},
    "encoder": TWO_DEVICE_SECTIONS["encoder"],
    "estimators": TWO_DEVICE_SECTIONS["estimators"],
    "controller": MultilateralParams,
    # each hand's and each wall's force law: built in or a plug-in's (plugins/multilateral_building.py)
    **{f"operator.{i}": DeviceOperatorParams for i in range(1, MAX_PER_ROLE + 1)},
    **{f"environment.{j}": DeviceWallParams for j in range(1, MAX_PER_ROLE + 1)},
    "object": HeldObjectParams,
    "channel": LinkDelayParams,
    **{f"link.{g}": LinkGroupParams for g in range(1, LINK_GROUPS + 1)},
}
# a loaded environment law's or operator model's own section (plugins/kinds.py)
plugin_kinds.attach_sections(SECTIONS)
# the plug-in hands and walls this module is built for: none here; a variant's set
# (plugins/multilateral_world.py), kept for the shapes built after its import
PLUGINS = plugged.BUILDING
# sections every axis of a scenario shares (one number per key)
SHARED_SECTIONS = ("sim", "devices", "channel", "controller",
                   *(f"link.{g}" for g in range(1, LINK_GROUPS + 1)))


def _chain(first, second):
    """``first(p, s, work, k, lanes)`` then ``second(...)`` (inlined)."""

    @njit(inline="always")
    def both(p, s, work, k, lanes):
        first(p, s, work, k, lanes)
        second(p, s, work, k, lanes)

    return both


class Shape:
    """The world for ``masters`` masters and ``slaves`` slaves: roster, rows, phases, chunk.

    Attributes
    ----------
    roster : Roster
        ``master.1 .. master.k`` (hand), ``slave.1 .. slave.p`` (wall), a link for every
        ordered pair, in the order ``(receiver, sender)``.
    devs : tuple of DeviceRows
    signals, record_rows, health_signals, health_kinds
        As every world's ``SIGNALS``, ``RECORD_ROWS``, ... (sub-step means last).
    run_chunk : numba function
        The chunk built by :func:`bilateral.sim.sample.chunk_runner`.
    """

    def __init__(self, masters: int, slaves: int, held: bool = False):
        self.masters, self.slaves, self.held = masters, slaves, held
        n = self.n = masters + slaves
        slave_load = "none" if held else "wall"
        devices = ([Device("master", i + 1, "hand") for i in range(masters)]
                   + [Device("slave", j + 1, slave_load) for j in range(slaves)])
        # link (sender j -> receiver d) for every ordered pair, by receiver
        self.link_pairs = tuple((j, d) for d in range(n) for j in range(n) if j != d)
        links = tuple(Link(devices[j].name, devices[d].name, f"link_{devices[j].tag}_{devices[d].tag}")
                      for j, d in self.link_pairs)
        self.roster = Roster(*devices, links=links)
        P = self.P_LAYOUT = Layout(f"multilateral {masters}m{slaves}s parameters")
        S = self.S_LAYOUT = Layout(f"multilateral {masters}m{slaves}s state")
        devs = self.devs = self.roster.place(P, S)
        self.ctrl_p = P.add("ctrl", law.declare_params(n))
        self.oper_p = tuple(P.add(f"oper_{d.tag}", OPERATOR) for d in devices[:masters])
        self.wall_p = () if held else tuple(P.add(f"wall_{d.tag}", WALL) for d in devices[masters:])
        if held:
            # the held object (1/m_o, K_o, D_o) and each mode's force reference (grasp modes)
            self.obj_p = P.add("obj", declare("held object", "inv_mass", "stiffness", "damping"))
            self.ref_p = P.add("mode_ref", declare("mode references", ("f_ref", n)))
        # plug-in hands and walls: a selection band and a band each, only in a variant of this
        # module built for them (plugins/multilateral_world.py); none here, the laws empty
        self.plugins = plugged.parameter_bands(P, masters, PLUGINS)
        hand_laws, wall_laws = plugged.hooks(self.plugins, masters, self.wall_p)
        self.n_p = P.size
        self.intent = tuple(S.rows(f"intent_{d.tag}", "x_int", "v_int") for d in devices[:masters])
        # each device's view of every device: positions, velocities, forces (its own, the received)
        self.view = tuple(S.rows(f"view_{d.tag}", ("x", n), ("v", n), ("f", n)) for d in devices)
        self.seq = S.scalars("links", *(f"seq_{devices[j].tag}_{devices[d].tag}" for j, d in self.link_pairs))
        self.a_ref = S.scalars("a_ref", *(f"a_{d.tag}_ref" for d in devices))
        if held:
            self.x_o, self.v_o = S.scalars("object", "x_o", "v_o")
        # the sub-step sums, one band (recorded last, as means): hands, then walls
        self.sums = S.scalars("sums", *(f"f_op_{d.tag}" for d in devices[:masters]),
                              *(f"f_env_{d.tag}" for d in devices[masters:]))
        self.n_s = S.size
        self._signals(devices)
        self.uses_fobs = uses_functional_observer(devs)
        hands = [Hand(o.start, it.x_int, it.v_int, f, laws) for o, it, f, laws in
                 zip(self.oper_p, self.intent, self.sums[:masters], hand_laws, strict=True)]
        walls = []
        if held:
            self.physics = self._held_physics(hands)
        else:
            walls = [Wall(w.start, f, laws) for w, f, laws in
                     zip(self.wall_p, self.sums[masters:], wall_laws, strict=True)]
            # no measured curves here: their body would lengthen every compile of this world's
            # one loop; a 'table' wall is refused when packed
            self.physics = physics_phase(devs, hands + walls, curves=False)
        # each device's load (the stability analysis runs a plugged one's sub-step)
        self.loads = tuple(hands) + (() if held else tuple(walls))
        head = self._head()
        self.run_chunk = chunk_runner(self._prepare(), head, self.physics, (), self.sums,
                                      self.health_rows, self.health_kinds, ring_back)
        # the chunk of batches whose walls are all linear (sim.loop.linear_walls_only): without the
        # contact models' body, which such a chunk never runs (the same bits, a shorter compile);
        # the held object's physics has no walls; a batch with a plug-in wall is not all-linear
        # to loop_for (a plug-in law is not known to be linear), so a plugged shape has none
        plain = not held and not any(w.laws for w in walls)
        self.run_chunk_linear = None if not plain else chunk_runner(
            self._prepare(), head, physics_phase(devs, hands + walls, contact_models=False), (),
            self.sums, self.health_rows, self.health_kinds, ring_back)

    # -- signals ---------------------------------------------------------------------------
    def _signals(self, devices) -> None:
        names, rows, health, kinds = [], [], [], []
        for d, rows_d, a_ref in zip(devices, self.devs, self.a_ref, strict=True):
            t, ds = d.tag, rows_d.dev_s
            names += [f"x_{t}", f"v_{t}", f"x_{t}_enc", f"v_{t}_hat", f"f_{t}_hat", f"d_{t}_hat",
                      f"i_{t}", f"a_{t}_ref"]
            rows += [rows_d.x, rows_d.v, ds.x_prev, ds.v_prev, ds.f_hat, ds.d_hat, ds.i_prev, a_ref]
            health += [f"x_{t}", f"v_{t}", f"d_{t}_hat", f"f_{t}_hat"]
            kinds += [POSITION, VELOCITY, FINITE, FINITE]
        for d, it in zip(devices, self.intent, strict=False):
            names.append(f"x_int_{d.tag}")
            rows.append(it.x_int)
        if self.held:
            names += ["x_o", "v_o"]
            rows += [self.x_o, self.v_o]
            health += ["x_o", "v_o"]
            kinds += [POSITION, VELOCITY]
        names += [f"f_op_{d.tag}" for d in devices[:self.masters]]
        names += [f"f_env_{d.tag}" for d in devices[self.masters:]]
        rows += list(self.sums)
        self.signals = tuple(names)
        self.record_rows = np.array(rows, dtype=np.int64)
        self.health_signals = tuple(health)
        by_name = dict(zip(names, rows, strict=True))
        self.health_rows = tuple(int(by_name[h]) for h in health)
        self.health_kinds = tuple(kinds)

    # -- the sample's phases (closures over this shape's rows: constants when compiled) ------
    def _prepare(self):
        uses_fobs, k_masters = self.uses_fobs, self.masters

        @njit(inline="always")
        def prepare(p, inputs, lo, width, lanes):
            ring, plans, intent_x, intent_v, intent_rows = inputs
            src = np.empty((k_masters, lanes), dtype=np.int64)
            for m in range(k_masters):
                for i in range(lanes):
                    src[m, i] = intent_rows[m, lo + (i if i < width else width - 1)]
            return (chunk_copy_3d(ring, lo, width, lanes), plans, intent_x, intent_v, src,
                    chunk_columns(lo, width, lanes), uses_fobs(p, lanes))

        return prepare

    def _intent_one(self, m: int):
        x_row, v_row = self.intent[m].x_int, self.intent[m].v_int

        @njit(inline="always")
        def one(p, s, work, k, lanes):
            intent_x, intent_v, src = work[2], work[3], work[4]
            for i in range(lanes):
                s[x_row, i] = intent_x[src[m, i], k]
                s[v_row, i] = intent_v[src[m, i], k]

        return one

    def _held_physics(self, hands):
        """7 with the held object (:func:`bilateral.worlds.multilateral_held.held_physics`)."""
        return held_physics(self, hands)

    def _head(self):
        sums = self.sums
        # every device's sensing, sends, law and actuation, and every link's receive, as one
        # run-time loop each around one inlined kernel (multilateral_loops.py: the cold compile)
        sense = sense_phase(self.devs, looped=True)
        intents = reduce(_chain, [self._intent_one(m) for m in range(self.masters)])
        rest = reduce(_chain, [send_all(self), receive_all(self), control_all(self)])
        first_sum, n_sums = sums[0], len(sums)

        @njit(inline="always")
        def head(p, s, work, k, lanes, period_s):
            # 1: operators; 2: sensing; 2-5: views, channels, the law and actuation per device
            intents(p, s, work, k, lanes)
            sense(p, s, lanes, work[6])
            rest(p, s, work, k, lanes)
            for i in range(lanes):
                for r in range(n_sums):
                    s[first_sum + r, i] = 0.0

        return head

    # -- packing ---------------------------------------------------------------------------
    def param_column(self, sc) -> np.ndarray:
        """All kernel parameters of one scenario, in this shape's parameter layout."""
        col = np.zeros(self.n_p)
        # the hand's mass moves with the master it holds: each master's own operator's
        for d, rows in enumerate(self.devs):
            one = np.zeros(self.n_p)
            hand = sc.sections[f"operator.{d + 1}"].hand_mass_kg if d < self.masters else 0.0
            pack_devices(one, sc, (rows,), hand)
            for joint in rows.joints:
                col[span(joint.motor)] = one[span(joint.motor)]
                col[span(joint.dev_p)] = one[span(joint.dev_p)]
        col[span(self.ctrl_p)] = pack_multilateral(sc.controller, self.masters, self.slaves,
                                                   sc.estimators.nominal_mass_kg)
        for m, band in enumerate(self.oper_p):
            op = sc.sections[f"operator.{m + 1}"]
            col[span(band)] = (op.hand_mass_kg, op.hand_stiffness_n_per_m, op.hand_damping_n_s_per_m)
        for j, band in enumerate(self.wall_p):
            env = sc.sections[f"environment.{j + 1}"]
            if env.model == "table":
                raise ConfigError(f"environment.{j + 1}.model", "'table' is not available in world "
                                  "'multilateral'", "'linear', 'hunt-crossley' or 'layered'")
            col[span(band)] = assembly.wall_rows(plugged.builtin_wall(env))
        if self.held:
            obj = sc.sections["object"]
            col[span(self.obj_p)] = (1.0 / obj.mass_kg, obj.stiffness_n_per_m, obj.damping_n_s_per_m)
            col[span(self.ref_p)] = mode_references(sc.controller, self.n)
        # the plug-in hands' and walls' codes and bands (none in this world)
        plugged.pack(col, sc, self.plugins, self.wall_p)
        return col

    def assemble(self, scenarios: list) -> dict:
        """``P``, ``S``, the links' delivery plans and ring, the intents of a batch."""
        assembly.check_structural(scenarios, STRUCTURAL + SHAPE_KEYS)
        t = sample_times(scenarios[0].sim)
        P = assembly.shared_columns(scenarios, self.param_column)
        S = np.zeros((self.n_s, len(scenarios)))
        init_devices(S, P, scenarios, self.devs)
        for view in self.view:
            # before a device's first packet arrives its peers hold their initial state
            for j, rows in enumerate(self.devs):
                S[view.x + j] = S[rows.dev_s.x_prev]
                S[view.x + self.n + j] = S[rows.dev_s.v_prev]
                S[view.x + 2 * self.n + j] = S[rows.dev_s.f_hat]
        S[list(self.seq)] = -1.0
        if self.held:
            # the object starts at rest midway between its two contacts
            S[self.x_o] = 0.5 * (S[self.devs[self.masters].x] + S[self.devs[self.masters + 1].x])
        return {"P": P, "S": S, "t": t, **self._links(scenarios, t.shape[0]),
                **_intents(scenarios, t, self.masters)}

    def _links(self, scenarios: list, n_samples: int) -> dict:
        from ..network.channel import delivery_plan

        period = scenarios[0].sim.period_s
        plans, longest = [], 1
        channels = [link_channels(sc, self) for sc in scenarios]
        for link in range(len(self.link_pairs)):
            plan, length = delivery_plan([ch[link] for ch in channels], n_samples, period,
                                         [(sc.sim.seed, LINK_STREAM + link) for sc in scenarios])
            plans.append(plan)
            longest = max(longest, length)
        return {"plans": np.ascontiguousarray(np.stack(plans)),
                "ring": np.zeros((3 * self.n, longest, len(scenarios)))}


def link_channel(sc, sender: str, receiver: str):
    """The delay model of link ``sender -> receiver`` (:func:`link_channels`)."""
    sh = shape_of(sc)
    names = sh.roster.names
    return link_channels(sc, sh)[sh.link_pairs.index((names.index(sender), names.index(receiver)))]


def _operator_seed(sim, m: int):
    """Seed of master ``m``'s random intent: the run's for master 1, ``(seed, axis, m)`` after it."""
    base = intent_seed(sim)
    return base if m == 1 else (*np.atleast_1d(base).tolist(), 1000 + m)


def _intents(scenarios: list, t: np.ndarray, masters: int) -> dict:
    """The distinct intended motions ``(R, T)`` and each master's row per element ``(k, B)``."""
    rows_x, rows_v, found = [], [], {}
    index = np.zeros((masters, len(scenarios)), dtype=np.int64)
    for b, sc in enumerate(scenarios):
        for m in range(masters):
            op = sc.sections[f"operator.{m + 1}"]
            seed = _operator_seed(sc.sim, m + 1)
            key = (op, str(seed) if op.intent == "random" else None)
            if key not in found:
                found[key] = len(rows_x)
                xi, vi = intended_motion(op, t, seed)
                rows_x.append(xi)
                rows_v.append(vi)
            index[m, b] = found[key]
    return {"intent_x": np.ascontiguousarray(np.stack(rows_x)),
            "intent_v": np.ascontiguousarray(np.stack(rows_v)), "intent_rows": index}


@cache
def shape(masters: int, slaves: int, held: bool = False) -> Shape:
    """The world of ``masters`` masters and ``slaves`` slaves (built once per process).

    ``held``: slave 1 and slave 2 hold one object between them (``devices.held_object``).
    """
    if masters < 1 or slaves < 1 or masters + slaves > MAX_DEVICES:
        raise ConfigError("devices", f"{masters} masters and {slaves} slaves",
                          f"1 <= masters, 1 <= slaves, masters + slaves <= {MAX_DEVICES}")
    if held and slaves != 2:
        raise ConfigError("devices.held_object", f"true with {slaves} slaves",
                          "devices.slaves = 2 (slave.1 and slave.2 hold the object)")
    return Shape(masters, slaves, bool(held))


# -- the compiled entries of the presets' shapes (cached), and of any other (compiled per process)

# cold compile of one path (single-run or batched) of a three-device shape, s (bench/README.md,
# "Side compiles gone": 5.4 / 5.8 / 7.0 s CPU single / batched / B = 1000, the best of three
# rounds on the quiet 2-core machine; 12.2 / 15.2 / 17.0 loaded before issue 22's cut)
COMPILE_S = 7

_RUN_11 = shape(1, 1).run_chunk
_RUN_21 = shape(2, 1).run_chunk
_RUN_12 = shape(1, 2).run_chunk
_RUN_12H = shape(1, 2, True).run_chunk
# the module's chunk (tests/test_sample_tail.py: every world's is chunk_runner's): two masters, a slave
_run_chunk = _RUN_21


@njit(cache=True, error_model="numpy", nogil=True)
def _vector_chunk_11(P, S, inputs, cfg, status, first, end):
    for task in range(first, end):
        lo = task * LANES
        _RUN_11(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo), LANES)


@njit(cache=True, error_model="numpy", nogil=True)
def _one_lane_11(P, S, inputs, cfg, status, first, end):
    for b in range(first, end):
        _RUN_11(P, S, inputs, cfg, status, b, 1, 1)


@njit(cache=True, error_model="numpy", nogil=True)
def _vector_chunk(P, S, inputs, cfg, status, first, end):
    for task in range(first, end):
        lo = task * LANES
        _RUN_21(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo), LANES)


@njit(cache=True, error_model="numpy", nogil=True)
def _one_lane(P, S, inputs, cfg, status, first, end):
    for b in range(first, end):
        _RUN_21(P, S, inputs, cfg, status, b, 1, 1)


@njit(cache=True, error_model="numpy", nogil=True)
def _vector_chunk_12(P, S, inputs, cfg, status, first, end):
    for task in range(first, end):
        lo = task * LANES
        _RUN_12(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo), LANES)


@njit(cache=True, error_model="numpy", nogil=True)
def _one_lane_12(P, S, inputs, cfg, status, first, end):
    for b in range(first, end):
        _RUN_12(P, S, inputs, cfg, status, b, 1, 1)


@njit(cache=True, error_model="numpy", nogil=True)
def _vector_chunk_12h(P, S, inputs, cfg, status, first, end):
    for task in range(first, end):
        lo = task * LANES
        _RUN_12H(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo), LANES)


@njit(cache=True, error_model="numpy", nogil=True)
def _one_lane_12h(P, S, inputs, cfg, status, first, end):
    for b in range(first, end):
        _RUN_12H(P, S, inputs, cfg, status, b, 1, 1)


_CACHED = {(1, 1, False): (_vector_chunk_11, _one_lane_11), (2, 1, False): (_vector_chunk, _one_lane),
           (1, 2, False): (_vector_chunk_12, _one_lane_12), (1, 2, True): (_vector_chunk_12h, _one_lane_12h)}

# the same shapes for batches of linear walls (Shape.run_chunk_linear)
_RUN_11L = shape(1, 1).run_chunk_linear
_RUN_21L = shape(2, 1).run_chunk_linear
_RUN_12L = shape(1, 2).run_chunk_linear


@njit(cache=True, error_model="numpy", nogil=True)
def _vector_chunk_11_linear(P, S, inputs, cfg, status, first, end):
    for task in range(first, end):
        lo = task * LANES
        _RUN_11L(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo), LANES)


@njit(cache=True, error_model="numpy", nogil=True)
def _one_lane_11_linear(P, S, inputs, cfg, status, first, end):
    for b in range(first, end):
        _RUN_11L(P, S, inputs, cfg, status, b, 1, 1)


@njit(cache=True, error_model="numpy", nogil=True)
def _vector_chunk_linear(P, S, inputs, cfg, status, first, end):
    for task in range(first, end):
        lo = task * LANES
        _RUN_21L(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo), LANES)


@njit(cache=True, error_model="numpy", nogil=True)
def _one_lane_linear(P, S, inputs, cfg, status, first, end):
    for b in range(first, end):
        _RUN_21L(P, S, inputs, cfg, status, b, 1, 1)


@njit(cache=True, error_model="numpy", nogil=True)
def _vector_chunk_12_linear(P, S, inputs, cfg, status, first, end):
    for task in range(first, end):
        lo = task * LANES
        _RUN_12L(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo), LANES)


@njit(cache=True, error_model="numpy", nogil=True)
def _one_lane_12_linear(P, S, inputs, cfg, status, first, end):
    for b in range(first, end):
        _RUN_12L(P, S, inputs, cfg, status, b, 1, 1)


_CACHED_LINEAR = {(1, 1): (_vector_chunk_11_linear, _one_lane_11_linear),
                  (2, 1): (_vector_chunk_linear, _one_lane_linear),
                  (1, 2): (_vector_chunk_12_linear, _one_lane_12_linear)}


def _uncached_entries(run):
    """The two entries of a shape without written-out entries (compiled in each process)."""

    @njit(error_model="numpy", nogil=True)
    def vector(P, S, inputs, cfg, status, first, end):
        for task in range(first, end):
            lo = task * LANES
            run(P, S, inputs, cfg, status, lo, min(LANES, S.shape[1] - lo), LANES)

    @njit(error_model="numpy", nogil=True)
    def one_lane(P, S, inputs, cfg, status, first, end):
        for b in range(first, end):
            run(P, S, inputs, cfg, status, b, 1, 1)

    return vector, one_lane


@cache
def loop(masters: int, slaves: int, held: bool = False, linear: bool = False) -> LoopSpec:
    """The :class:`~bilateral.sim.loop.LoopSpec` of a shape; ``linear``: its loop for batches whose
    walls are all linear (``variant = 'linear walls'``; a held object has no walls: its one loop)."""
    sh = shape(masters, slaves, held)
    if linear and sh.run_chunk_linear is not None:
        vector, one_lane = (_CACHED_LINEAR.get((masters, slaves))
                            or _uncached_entries(sh.run_chunk_linear))
        return LoopSpec(sh.signals, sh.record_rows, sh.health_signals, sh.health_kinds, vector,
                        one_lane, world="multilateral", compile_s=COMPILE_S, variant="linear walls")
    vector, one_lane = _CACHED.get((masters, slaves, bool(held))) or _uncached_entries(sh.run_chunk)
    return LoopSpec(sh.signals, sh.record_rows, sh.health_signals, sh.health_kinds, vector, one_lane,
                    world="multilateral", compile_s=COMPILE_S)


def loop_for(scenarios) -> LoopSpec:
    """The loop a batch runs: its shape's, without the contact models if every wall is linear."""
    sh = shape_of(scenarios[0])
    return loop(sh.masters, sh.slaves, sh.held, linear_walls_only(scenarios))


# the default shape's loop for batches of linear walls (bench/simd_report.py counts both)
LOOP_LINEAR = loop(2, 1, False, True)


def shape_of(sc) -> Shape:
    """The shape of a scenario's ``[devices]``."""
    return shape(sc.devices.masters, sc.devices.slaves, sc.devices.held_object)


def check_multilateral(sc) -> None:
    """The roster's bound, the mode matrix and its functions, and the integrator limits per device."""
    k, p = sc.devices.masters, sc.devices.slaves
    if k + p > MAX_DEVICES:
        raise ConfigError("devices.slaves", f"{k} masters and {p} slaves",
                          f"masters + slaves <= {MAX_DEVICES}")
    held = sc.devices.held_object
    shape(k, p, held)
    link_channels(sc, shape_of(sc))
    law.mode_matrix(sc.controller, k, p)
    functions = law.mode_functions(sc.controller, k + p)
    if "grasp" in functions and not held:
        raise ConfigError("controller.mode_functions", "a 'grasp' mode without a held object",
                          "'force' or 'position' unless devices.held_object = true")
    dt = sc.sim.period_s / sc.sim.substeps
    checks = []
    for i in range(1, k + 1):
        motor, op = sc.sections[f"master.{i}"], sc.sections[f"operator.{i}"]
        mass = motor.mass_kg + op.hand_mass_kg
        checks += [(f"operator.{i}.hand_stiffness_n_per_m", op.hand_stiffness_n_per_m, mass, "k"),
                   (f"operator.{i}.hand_damping_n_s_per_m",
                    op.hand_damping_n_s_per_m + motor.viscous_n_s_per_m, mass, "d"),
                   (f"master.{i}.viscous_n_s_per_m", motor.viscous_n_s_per_m, mass, "d")]
    obj = sc.sections["object"]
    for j in range(1, p + 1):
        motor, env = sc.sections[f"slave.{j}"], sc.sections[f"environment.{j}"]
        checks.append((f"slave.{j}.viscous_n_s_per_m", motor.viscous_n_s_per_m, motor.mass_kg, "d"))
        if held:
            checks += [("object.stiffness_n_per_m", obj.stiffness_n_per_m, motor.mass_kg, "k"),
                       ("object.damping_n_s_per_m", obj.damping_n_s_per_m + motor.viscous_n_s_per_m,
                        motor.mass_kg, "d")]
        elif env.enabled:
            checks += [(f"environment.{j}.stiffness_n_per_m", env.stiffness_n_per_m, motor.mass_kg, "k"),
                       (f"environment.{j}.damping_n_s_per_m",
                        env.damping_n_s_per_m + motor.viscous_n_s_per_m, motor.mass_kg, "d")]
    if held:
        # the object between two contacts: stiffness 2 K_o on m_o, i.e. K_o on m_o / 2
        checks += [("object.stiffness_n_per_m", obj.stiffness_n_per_m, 0.5 * obj.mass_kg, "k"),
                   ("object.damping_n_s_per_m", obj.damping_n_s_per_m, 0.5 * obj.mass_kg, "d")]
    _check_substep_limits(sc, dt, checks)


def simulate_multilateral(scenarios: list, progress: bool = False, signals=None) -> Trajectory:
    """Run a batch of ``multilateral``-world scenarios (one shape per batch)."""
    assembly.check_structural(scenarios, STRUCTURAL + SHAPE_KEYS)
    sh = shape_of(scenarios[0])
    spec = loop_for(scenarios)
    names, rows = select_signals(sh.signals, sh.record_rows, signals)
    n_samples, n_rec = record_counts(scenarios[0].sim)
    batch = len(scenarios)
    links = len(sh.link_pairs)
    check_memory(RunEstimate(len(rows), n_rec, batch, 8 * (
        (sh.n_p + sh.n_s + 8) * batch + links * n_samples * batch // 2
        + (2 * sh.masters * batch + 1) * n_samples)))
    a = sh.assemble(scenarios)
    inputs = (a["ring"], a["plans"], a["intent_x"], a["intent_v"], a["intent_rows"])
    return run_loop(spec, a["P"], a["S"], inputs, a["t"], scenarios, progress, record=(names, rows))
