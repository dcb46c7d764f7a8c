"""The multilateral world's per-device and per-link steps as run-time loops (one body each).

Steps 2-5 of the sample (:mod:`bilateral.worlds.multilateral`) repeat one kernel per device
(its packet into the ring and its own view; the modal law and the actuation) and one per
link (the newest packet into the receiver's view). Unrolled at compile time, a shape of
``n`` devices inlines ``n`` copies of the first two and ``n (n - 1)`` of the third, and
numba types and lowers every copy (the world's cold compile: ``bench/compile_times.py``).
Here each is one run-time loop over the devices (or links) around one inlined copy, the
rows computed from the loop index (the layout places them evenly: one band per device in
roster order, ``Roster.place``; the views ``3 n`` rows apart; one sequence row per link).
The lane loop stays innermost with its rows loop-invariant, so it vectorises
(``bench/simd_report.py``), and each element sees the same operations in the same order
as in the unrolled form (every device and link writes only its own rows), so the same bits
(``tests/test_golden.py``).

Link ``l`` is sender ``j`` to receiver ``d`` in the order of ``Shape.link_pairs`` (by
receiver, then sender, ``j != d``)::

    d = l // (n - 1),   r = l % (n - 1),   j = r + (r >= d)
"""

from __future__ import annotations

from collections.abc import Callable

from numba import njit

from ..controllers.multilateral import modal_acceleration, modal_acceleration_referenced
from ..devices import S_F_HAT, S_I_PREV, S_V_PREV, S_X_PREV, device_actuate
from ..network.channel import channel_receive, channel_send


@njit(inline="always", cache=True)
def link_ends(link, n):
    """``(j, d)``: sender and receiver of link ``link`` among ``n`` devices (module docstring)."""
    d = link // (n - 1)
    rest = link % (n - 1)
    return (rest + 1 if rest >= d else rest), d


def _first(starts: list[int], step: int | None, what: str) -> tuple[int, int]:
    """``(first, step)`` of rows one band per device or link, in order; ValueError if uneven.

    ``step`` None: any common step (read from the first two).
    """
    if step is None:
        step = starts[1] - starts[0] if len(starts) > 1 else 0
    if any(b - a != step for a, b in zip(starts, starts[1:], strict=False)):
        raise ValueError(f"multilateral: the {what} rows {starts} are not {step} apart")
    return starts[0], step


def _rows(shape) -> dict:
    """The first row and the per-device step of every band the loops read (checked even)."""
    pairs = tuple((j, d) for d in range(shape.n) for j in range(shape.n) if j != d)
    if shape.link_pairs != pairs:
        raise ValueError(f"multilateral: link order {shape.link_pairs}; expected {pairs}")
    ds0, ds_step = _first([d.dev_s.start for d in shape.devs], None, "device state")
    dp0, dp_step = _first([d.dev_p.start for d in shape.devs], None, "device parameter")
    view0, _ = _first([v.x for v in shape.view], 3 * shape.n, "view")
    seq0, _ = _first(list(shape.seq), 1, "link sequence")
    a0, _ = _first(list(shape.a_ref), 1, "acceleration reference")
    return {"ds0": ds0, "ds_step": ds_step, "dp0": dp0, "dp_step": dp_step, "view0": view0,
            "seq0": seq0, "a0": a0}


def send_all(shape) -> Callable:
    """Every device ``d``: its estimates into its own view and packet ``k`` into ring rows ``3 d ..``."""
    r = _rows(shape)
    n, ds0, ds_step, view0 = shape.n, r["ds0"], r["ds_step"], r["view0"]

    @njit(inline="always")
    def send(p, s, work, k, lanes):
        ring = work[0]
        for d in range(n):
            ds = ds0 + d * ds_step
            x_own = view0 + d * 3 * n + d
            for i in range(lanes):
                s[x_own, i] = s[ds + S_X_PREV, i]
                s[x_own + n, i] = s[ds + S_V_PREV, i]
                s[x_own + 2 * n, i] = s[ds + S_F_HAT, i]
                channel_send(ring, 3 * d, i, k, s[ds + S_X_PREV, i])
                channel_send(ring, 3 * d + 1, i, k, s[ds + S_V_PREV, i])
                channel_send(ring, 3 * d + 2, i, k, s[ds + S_F_HAT, i])

    return send


def receive_all(shape) -> Callable:
    """Every link ``l`` (sender ``j`` -> receiver ``d``): the newest packet into ``d``'s view of ``j``."""
    r = _rows(shape)
    n, view0, seq0 = shape.n, r["view0"], r["seq0"]
    n_links = len(shape.link_pairs)

    @njit(inline="always")
    def receive(p, s, work, k, lanes):
        ring, plans, col = work[0], work[1], work[5]
        for link in range(n_links):
            j, d = link_ends(link, n)
            seq_row = seq0 + link
            x_row = view0 + d * 3 * n + j
            for i in range(lanes):
                planned = plans[link, col[i], k]
                held = s[seq_row, i]
                _, x = channel_receive(ring, 3 * j, i, planned, held, s[x_row, i])
                _, v = channel_receive(ring, 3 * j + 1, i, planned, held, s[x_row + n, i])
                seq, f = channel_receive(ring, 3 * j + 2, i, planned, held, s[x_row + 2 * n, i])
                s[x_row, i] = x
                s[x_row + n, i] = v
                s[x_row + 2 * n, i] = f
                s[seq_row, i] = seq

    return receive


def control_all(shape) -> Callable:
    """Every device ``d``: the modal law on its view, then its actuation (4-5)."""
    r = _rows(shape)
    n, ctrl0 = shape.n, shape.ctrl_p.start
    ds0, ds_step, dp0, dp_step, view0, a0 = (r["ds0"], r["ds_step"], r["dp0"], r["dp_step"],
                                             r["view0"], r["a0"])
    if shape.held:
        ref0 = shape.ref_p.start

        @njit(inline="always")
        def control_held(p, s, work, k, lanes):
            for d in range(n):
                ds, view = ds0 + d * ds_step, view0 + d * 3 * n
                for i in range(lanes):
                    s[a0 + d, i] = modal_acceleration_referenced(p, ctrl0, s, view, n, d, i, ref0)
                for i in range(lanes):
                    s[ds + S_I_PREV, i] = device_actuate(p, dp0 + d * dp_step, s, ds, i, s[a0 + d, i])

        return control_held

    @njit(inline="always")
    def control(p, s, work, k, lanes):
        for d in range(n):
            ds, view = ds0 + d * ds_step, view0 + d * 3 * n
            for i in range(lanes):
                s[a0 + d, i] = modal_acceleration(p, ctrl0, s, view, n, d, i)
            for i in range(lanes):
                s[ds + S_I_PREV, i] = device_actuate(p, dp0 + d * dp_step, s, ds, i, s[a0 + d, i])

    return control
