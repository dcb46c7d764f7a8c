"""What acts on an arm's tip in the plane: the operator's 2-D hand and a wall as a line.

* The hand (:class:`TipHand`): an isotropic spring-damper from the tip to the hand's
  intended point, ``F_op = k_h (x_int - x) + d_h (x_int' - x')`` (2-D), the intent moving on
  at its velocity within the sample, as the 1-D hand (:mod:`bilateral.plants.operator`);
  the hand's mass rides on the tip as a point mass folded into the arm's inertia
  (:func:`bilateral.plants.arm.link_coefficients`).
* The wall (:class:`TipWall`): the line through ``p_w`` with the unit normal ``n``
  pointing to the free side; with penetration ``delta = (p_w - x) . n`` and the normal
  speed ``v_n = x' . n``, it pushes only::

      F_env = max(0, k delta - d v_n) n   while delta > 0, else 0

  (for ``n = -e_x`` this is the 1-D wall of :func:`bilateral.plants.environment.wall_force`).

Plug-ins (``plugins/kinds.py``, docs/plugins.md): the wall is the 1-D wall along ``n``, so an
environment law ``law(p, c, i, penetration, velocity)`` acts on ``delta`` and the speed into
the wall ``-v_n``, push-only as the built-in, and its force is applied along ``n``
(``F_env = f n``); the hand is the 1-D spring-damper on each task axis, so an operator model
``law(p, c, i, x_int, v_int, x, v)`` runs once per axis (x, then y) with the same band. Each
load's ``laws`` (``(code_row, code, law, c)``: an element whose row ``code_row`` holds
``code`` feels ``law``) are selected per element after the built-in force (selects, not
branches); with none the built-in code is unchanged.

Each ``tip_force()`` returns the inlined ``f(p, s, i, j, dt, x, y, vx, vy) -> (fx, fy)`` the
arm's sub-step (:class:`bilateral.plants.arm_kernel.ArmPlant`) calls, which also adds
the force to its sum rows (sub-step means, recorded after the physics).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import reduce

import numpy as np
from numba import njit

from ..errors import ConfigError
from ..layout import declare
from ..parameters import Params, param

# the hand's rows: stiffness, damping (isotropic)
TIP_HAND = declare("tip hand", "stiffness", "damping")
# the wall's rows: a point of the line, its unit normal (to the free side), stiffness, damping
TIP_WALL = declare("tip wall", "px", "py", "nx", "ny", "stiffness", "damping")


@dataclass(frozen=True)
class PlanarWallParams(Params):
    """A wall in the arm's plane: a line at any angle, pushing only."""

    enabled: bool = param(True, doc="whether the wall exists")
    point_m: tuple = param((0.30, 0.30), lo=-5.0, hi=5.0, unit="m",
                           doc="a point of the wall's line (x, y)",
                           source="assumption: ahead of the slave's start")
    normal_angle_deg: float = param(-135.0, lo=-180.0, hi=180.0, unit="deg",
                                    doc="direction of the wall's normal to the free side, from +x",
                                    source="issue 24: a wall at 45 deg (its line at 45 deg to +x, "
                                           "facing the base)")
    stiffness_n_per_m: float = param(3000.0, lo=0.0, hi=1e7, unit="N/m", doc="contact stiffness",
                                     source="assumption: a stiff rubber pad")
    damping_n_s_per_m: float = param(10.0, lo=0.0, hi=1e5, unit="N s/m", doc="contact damping",
                                     source="assumption")
    # the arm world's section takes a plug-in law here too (worlds/arm.py: ArmWallParams)
    model: str = param("linear", choices=("linear",),
                       doc="'linear': k delta - d v_n along the normal",
                       source="issue 24")

    def __post_init__(self):
        super().__post_init__()
        if len(self.point_m) != 2:
            raise ConfigError("point_m", f"{len(self.point_m)} values", "2 values (x, y), m")

    @property
    def normal(self) -> np.ndarray:
        a = math.radians(self.normal_angle_deg)
        return np.array([math.cos(a), math.sin(a)])

    def rows(self) -> np.ndarray:
        """Its rows (:data:`TIP_WALL`); stiffness and damping 0 when it is absent."""
        n = self.normal
        on = 1.0 if self.enabled else 0.0
        return np.array([*self.point_m, *n, on * self.stiffness_n_per_m, on * self.damping_n_s_per_m])


@dataclass(frozen=True)
class PlanarOperatorParams(Params):
    """The operator's hand on an arm's tip: a 2-D impedance, its intended path and its clutch."""

    hand_mass_kg: float = param(0.3, lo=0.0, hi=100.0, unit="kg", doc="hand mass m_h (rides on the tip)",
                                source="assumption: a finger-and-wrist grip, as the 1-D hand")
    hand_stiffness_n_per_m: float = param(300.0, lo=0.0, hi=1e7, unit="N/m", doc="hand stiffness k_h",
                                          source="assumption: relaxed grip, a few hundred N/m")
    hand_damping_n_s_per_m: float = param(8.0, lo=0.0, hi=1e5, unit="N s/m", doc="hand damping d_h",
                                          source="assumption")
    waypoint_times_s: tuple = param((0.0, 0.5, 2.0, 3.5), lo=0.0, hi=1e6, unit="s",
                                    doc="times of the intended path's waypoints")
    waypoint_dx_m: tuple = param((0.0, 0.0, 0.03, 0.0), lo=-2.0, hi=2.0, unit="m",
                                 doc="intended tip x, from the master's initial tip (minimum jerk between)")
    waypoint_dy_m: tuple = param((0.0, 0.0, 0.03, 0.0), lo=-2.0, hi=2.0, unit="m",
                                 doc="intended tip y, from the master's initial tip")
    clutch_times_s: tuple = param((), lo=0.0, hi=1e6, unit="s",
                                  doc="release, engage, release, ... times of the clutch (engaged at t = 0)")
    # the arm world's section takes a plug-in model here too (worlds/arm.py: ArmOperatorParams)
    model: str = param("impedance", choices=("impedance",),
                       doc="'impedance': k_h (x_int - x) + d_h (v_int - v) per task axis",
                       source="issue 24")

    def __post_init__(self):
        super().__post_init__()
        n = len(self.waypoint_times_s)
        if n < 1 or len(self.waypoint_dx_m) != n or len(self.waypoint_dy_m) != n:
            raise ConfigError("waypoint_times_s", f"{n} times for {len(self.waypoint_dx_m)} x and "
                              f"{len(self.waypoint_dy_m)} y", "as many times as x and y, at least one")
        for name in ("waypoint_times_s", "clutch_times_s"):
            times = np.asarray(getattr(self, name))
            if np.any(np.diff(times) <= 0):
                raise ConfigError(name, "times must increase strictly", "strictly increasing times")


@njit(inline="always", cache=True)
def planar_wall_force(px, py, nx, ny, stiffness, damping, x, y, vx, vy):
    """The wall's force on the tip, ``(fx, fy)``, N (module docstring)."""
    delta = (px - x) * nx + (py - y) * ny
    f = stiffness * delta - damping * (vx * nx + vy * ny)
    f = f if (delta > 0.0) & (f > 0.0) else 0.0
    return f * nx, f * ny


@dataclass(frozen=True)
class TipHand:
    """The hand on a tip: its band, the intent rows ``(x, y, vx, vy)`` and the force sums' rows."""

    hand_p0: int
    intent_rows: tuple[int, int, int, int]
    sum_rows: tuple[int, int]
    laws: tuple = ()

    def tip_force(self):
        k_row, d_row = self.hand_p0, self.hand_p0 + 1
        xi, yi, vxi, vyi = self.intent_rows
        sx, sy = self.sum_rows
        if self.laws:
            return _plugin_hand(k_row, d_row, self.intent_rows, self.sum_rows, self.laws)

        @njit(inline="always")
        def force(p, s, i, j, dt, x, y, vx, vy):
            # the intent moves on at its velocity within the sample
            vxt = s[vxi, i]
            vyt = s[vyi, i]
            tau = j * dt
            k = p[k_row, i]
            d = p[d_row, i]
            fx = k * (s[xi, i] + vxt * tau - x) + d * (vxt - vx)
            fy = k * (s[yi, i] + vyt * tau - y) + d * (vyt - vy)
            s[sx, i] += fx
            s[sy, i] += fy
            return fx, fy

        return force


@dataclass(frozen=True)
class TipWall:
    """The wall on a tip: its band and the force sums' rows."""

    wall_p0: int
    sum_rows: tuple[int, int]
    laws: tuple = ()

    def tip_force(self):
        w0 = self.wall_p0
        sx, sy = self.sum_rows
        if self.laws:
            return _plugin_wall(w0, self.sum_rows, self.laws)

        @njit(inline="always")
        def force(p, s, i, j, dt, x, y, vx, vy):
            fx, fy = planar_wall_force(p[w0, i], p[w0 + 1, i], p[w0 + 2, i], p[w0 + 3, i],
                                       p[w0 + 4, i], p[w0 + 5, i], x, y, vx, vy)
            s[sx, i] += fx
            s[sy, i] += fy
            return fx, fy

        return force


@njit(inline="always")
def _builtin(p, i, f, a, b, x, v):
    return f


def _select_hand(chosen, one: tuple):
    """``chosen``, then the plug-in operator model ``one`` on one axis for the elements whose
    code selects it (every law runs for every lane; the selection is a select)."""
    code_row, code, law, c = one

    @njit(inline="always")
    def select(p, i, f, x_int, v_int, x, v):
        g = law(p, c, i, x_int, v_int, x, v)
        f = chosen(p, i, f, x_int, v_int, x, v)
        return g if p[code_row, i] == code else f

    return select


def _select_wall(chosen, one: tuple):
    """``chosen``, then the plug-in environment law ``one`` at the penetration and the speed
    into the wall, push-only as the built-in (:func:`planar_wall_force`)."""
    code_row, code, law, c = one

    @njit(inline="always")
    def select(p, i, f, depth, rate, x, v):
        g = law(p, c, i, depth, rate)
        g = g if (depth > 0.0) & (g > 0.0) else 0.0
        f = chosen(p, i, f, depth, rate, x, v)
        return g if p[code_row, i] == code else f

    return select


def _plugin_hand(k_row: int, d_row: int, intent_rows: tuple, sum_rows: tuple, laws: tuple):
    """:class:`TipHand`'s force with plug-in operator models, per task axis (module docstring):
    the built-in's arithmetic, then each axis's force selected among the laws'."""
    xi, yi, vxi, vyi = intent_rows
    sx, sy = sum_rows
    select = reduce(_select_hand, laws, _builtin)

    @njit(inline="always")
    def force(p, s, i, j, dt, x, y, vx, vy):
        vxt = s[vxi, i]
        vyt = s[vyi, i]
        tau = j * dt
        k = p[k_row, i]
        d = p[d_row, i]
        x_int = s[xi, i] + vxt * tau
        y_int = s[yi, i] + vyt * tau
        fx = select(p, i, k * (x_int - x) + d * (vxt - vx), x_int, vxt, x, vx)
        fy = select(p, i, k * (y_int - y) + d * (vyt - vy), y_int, vyt, y, vy)
        s[sx, i] += fx
        s[sy, i] += fy
        return fx, fy

    return force


def _plugin_wall(w0: int, sum_rows: tuple, laws: tuple):
    """:class:`TipWall`'s force with plug-in environment laws: the 1-D law along the normal
    ``n`` at ``delta = (p_w - x) . n`` and ``-v_n = -x' . n`` (module docstring), ``f n``."""
    sx, sy = sum_rows
    select = reduce(_select_wall, laws, _builtin)

    @njit(inline="always")
    def force(p, s, i, j, dt, x, y, vx, vy):
        nx = p[w0 + 2, i]
        ny = p[w0 + 3, i]
        # planar_wall_force's arithmetic, so that a built-in element keeps its bits
        delta = (p[w0, i] - x) * nx + (p[w0 + 1, i] - y) * ny
        v_n = vx * nx + vy * ny
        f = p[w0 + 4, i] * delta - p[w0 + 5, i] * v_n
        f = f if (delta > 0.0) & (f > 0.0) else 0.0
        f = select(p, i, f, delta, -v_n, x, vx)
        fx = f * nx
        fy = f * ny
        s[sx, i] += fx
        s[sy, i] += fy
        return fx, fy

    return force


def hand_or_wall(tip_p0: int, intent_rows: tuple[int, int, int, int], sum_s0: int, shifts: tuple[int, int],
                 hand_laws: tuple = (), wall_laws: tuple = ()):
    """The tip load of a pair of arms stepped by one body: the hand on arm 0, the wall on arm 1.

    ``force(p, s, i, j, dt, x, y, vx, vy, arm)``: arm ``arm``'s tip band starts at ``tip_p0 +
    arm * shifts[0]`` in ``P`` (the hand's :data:`TIP_HAND` rows for arm 0, the wall's
    :data:`TIP_WALL` for arm 1) and its two force-sum rows at ``sum_s0 + arm * shifts[1]`` in
    ``S``. Both forces are evaluated on every arm, each on its own arithmetic (that of
    :class:`TipHand` and :class:`TipWall`, with their plug-in ``laws``), and the arm's is
    selected, so each arm's force has the bits of its own load; the other, read from rows that
    are not its band, is discarded.
    """
    p_shift, s_shift = shifts
    hand = _hand_only(intent_rows, hand_laws)
    wall = _wall_only(wall_laws)

    @njit(inline="always")
    def force(p, s, i, j, dt, x, y, vx, vy, arm):
        t0 = tip_p0 + arm * p_shift
        hx, hy = hand(p, s, i, j, dt, x, y, vx, vy, t0)
        wx, wy = wall(p, i, x, y, vx, vy, t0)
        on_hand = arm == 0
        fx = hx if on_hand else wx
        fy = hy if on_hand else wy
        r = sum_s0 + arm * s_shift
        s[r, i] += fx
        s[r + 1, i] += fy
        return fx, fy

    return force


def _hand_only(intent_rows: tuple, laws: tuple):
    """The hand's force on band ``t0`` without its sums: :class:`TipHand`'s arithmetic.

    One body for the built-in hand and the plugged one: with no ``laws`` the select is
    :func:`_builtin`, which returns the built-in force (the same operations in the same order
    as :class:`TipHand`'s ``k (x_d + v_d tau - x) + d (v_d - v)``, so the same bits).
    """
    xi, yi, vxi, vyi = intent_rows
    select = reduce(_select_hand, laws, _builtin)

    @njit(inline="always")
    def hand(p, s, i, j, dt, x, y, vx, vy, t0):
        vxt = s[vxi, i]
        vyt = s[vyi, i]
        tau = j * dt
        k = p[t0, i]
        d = p[t0 + 1, i]
        x_int = s[xi, i] + vxt * tau
        y_int = s[yi, i] + vyt * tau
        fx = select(p, i, k * (x_int - x) + d * (vxt - vx), x_int, vxt, x, vx)
        fy = select(p, i, k * (y_int - y) + d * (vyt - vy), y_int, vyt, y, vy)
        return fx, fy

    return hand


def _wall_only(laws: tuple):
    """The wall's force on band ``t0`` without its sums: :class:`TipWall`'s arithmetic."""
    if laws:
        select = reduce(_select_wall, laws, _builtin)

        @njit(inline="always")
        def plugged(p, i, x, y, vx, vy, t0):
            nx = p[t0 + 2, i]
            ny = p[t0 + 3, i]
            delta = (p[t0, i] - x) * nx + (p[t0 + 1, i] - y) * ny
            v_n = vx * nx + vy * ny
            f = p[t0 + 4, i] * delta - p[t0 + 5, i] * v_n
            f = f if (delta > 0.0) & (f > 0.0) else 0.0
            f = select(p, i, f, delta, -v_n, x, vx)
            return f * nx, f * ny

        return plugged

    @njit(inline="always")
    def builtin(p, i, x, y, vx, vy, t0):
        return planar_wall_force(p[t0, i], p[t0 + 1, i], p[t0 + 2, i], p[t0 + 3, i], p[t0 + 4, i],
                                 p[t0 + 5, i], x, y, vx, vy)

    return builtin
