"""The multilateral world's loop, linearised from its own kernels: the exact delay margin and its mode.

As :mod:`bilateral.analysis.two_port_worlds` does for the pair worlds, the loop is not
modelled a second time: each device of :mod:`bilateral.worlds.multilateral` is one block,
the Jacobian of one sample of the world's own kernels in the engine's order (sensing;
its view of the others as inputs; :func:`~bilateral.controllers.multilateral.modal_acceleration`;
actuation; physics sub-steps), on the scenario's linear part (no Coulomb or static friction,
gravity, quantisation or drive limit, no stick band, the hands' mass left to the operators).
Its inputs are the other devices' encoder position, velocity and RFOB force as received, and
its port force (the operator's on a master, the device's on the environment for a slave:
:mod:`bilateral.analysis.loop_parts`); its outputs what it sends and its true motion. Every
ordered pair of devices is joined by three links (position, velocity, force) through its
channel.

:func:`multilateral_margin` gives the exact discrete margin on a common delay of every link,
``det(I - z^-N L(z)) = 0`` (:func:`bilateral.analysis.loop_margin.link_margin`), and which
mode goes unstable there: the closed loop with every link ``N* + 1`` samples long has an
eigenvalue outside the unit circle, and the device positions of its eigenvector, mapped by
``Q``, say how much of it lies in each mode (normalised to sum 1).
"""

from __future__ import annotations

import math

import numpy as np

from ..controllers.multilateral import mode_functions, mode_matrix
from .loop_margin import link_margin
from .loop_parts import Link, LoopParts
from .multilateral_held import roster_parts
from .multilateral_parts import WALL_BEHIND_M, linear_scenario, multilateral_parts  # noqa: F401
from .two_port import state_space


def unstable_mode(parts: LoopParts, delay_samples: int, q: np.ndarray, device_tags,
                  position_rows=None) -> dict:
    """The eigenvalue of largest modulus of the loop with every link ``delay_samples`` long, and
    the share of each mode (``|Q x|`` of its eigenvector's device positions, summing to 1).

    ``position_rows``: the engine's state row of each device's position (a block may hold
    several devices: the held object's grasp block); default each block's first state."""
    rate = [Link(ln.source, ln.target, delay_samples) for ln in parts.links]
    closed = LoopParts(parts.blocks, tuple(rate), parts.period_s, parts.notes, parts.ports)
    a = state_space(closed)[0]
    lam = np.linalg.eigvals(a)
    top = int(np.argmax(np.abs(lam)))
    # its eigenvector by inverse iteration (the links' registers make A large: N samples per
    # link; all eigenvectors would cost several times the eigenvalues)
    vec, lam, top = _eigenvector(a, lam[top])[:, None], lam[top:top + 1], 0
    # the device positions among the stacked block states
    stacked = [r for blk in parts.blocks for r in blk.state_rows]
    if position_rows is None:
        starts = np.cumsum([0] + [blk.a.shape[0] for blk in parts.blocks[:-1]])
        positions = [vec[at, top] for at in starts]
    else:
        positions = [vec[stacked.index(r), top] for r in position_rows]
    modes = np.abs(q @ np.array(positions))
    share = modes / modes.sum() if modes.sum() > 0 else modes
    return {"eigenvalue_abs": float(abs(lam[top])), "mode_share": share.tolist(),
            "mode": int(np.argmax(share)), "devices": list(device_tags)}


def _eigenvector(a: np.ndarray, eigenvalue: complex) -> np.ndarray:
    """The eigenvector of ``a`` for ``eigenvalue`` (unit norm): two steps of inverse iteration
    with the shift a relative 1e-10 off it (a simple eigenvalue: the solve is well posed)."""
    shift = eigenvalue * (1.0 + 1e-10) + 1e-12
    x = np.ones(a.shape[0], dtype=complex)
    m = a - shift * np.eye(a.shape[0])
    for _ in range(2):
        x = np.linalg.solve(m, x)
        x /= np.linalg.norm(x)
    return x


def multilateral_margin(scenario) -> dict:
    """The exact margin on a common delay of every link, and the mode that goes unstable there.

    Returns :func:`~bilateral.analysis.loop_margin.link_margin`'s dict plus ``mode`` (the row
    of ``Q``), its ``function``, ``mode_share`` and the eigenvalue modulus at ``N* + 1``.
    """
    k, p = scenario.devices.masters, scenario.devices.slaves
    q = mode_matrix(scenario.controller, k, p)
    functions = mode_functions(scenario.controller, k + p)
    # the margin is on a common delay of every link: cut them all (one sample each)
    parts = roster_parts(scenario, "loaded", delay_samples=1)
    out = link_margin(parts)
    out["links"] = len(parts.links)
    if math.isfinite(out["margin_samples"]) and out["stable_without_delay"]:
        from ..plugins.multilateral_world import shape_of

        sh = shape_of(scenario)
        beyond = unstable_mode(parts, math.floor(out["margin_samples"]) + 1, q,
                               [dv.tag for dv in sh.roster.devices], [rows.x for rows in sh.devs])
        out.update(beyond)
        out["function"] = functions[beyond["mode"]]
    if scenario.devices.held_object:
        from .multilateral_held_report import mode_labels, operating_point_summary

        out["operating_point"] = operating_point_summary(scenario)
        if "mode" in out:
            out["mode_label"] = mode_labels(scenario)[out["mode"]]
    return out


def print_multilateral_stability(scenario, as_json: bool) -> int:
    """What ``bilateral stability`` prints for a multilateral scenario."""
    import json

    m = multilateral_margin(scenario)
    delay_s = scenario.channel.max_delay_s
    if as_json:
        print(json.dumps({"scenario": scenario.name, "world": scenario.world,
                          "link_delay_s": delay_s, **{k: _plain(v) for k, v in m.items()}}, indent=2))
        return 0
    k, p = scenario.devices.masters, scenario.devices.slaves
    if scenario.devices.held_object:
        from .multilateral_held_report import print_held_stability_header

        print_held_stability_header(scenario, m, delay_s)
    else:
        print(f"{scenario.name}: {k} masters, {p} slaves, modes {scenario.controller.mode_set!r}; "
              f"{m['links']} links, each delayed {delay_s:g} s (worst case); hands holding, walls in "
              "contact")
    if not m["stable_without_delay"]:
        print("  unstable without delay")
    elif m["delay_independent"]:
        print(f"  stable for every common delay of the links (loop eigenvalues <= "
              f"{m['sup_loop_eigenvalue']:.3g} on the unit circle)")
    else:
        verdict = "stable" if delay_s < m["margin_s"] else "UNSTABLE"
        shares = ", ".join(f"{s:.2f}" for s in m["mode_share"])
        print(f"  exact margin {m['margin_s'] * 1e3:.3f} ms ({m['margin_samples']:.3f} samples) on a "
              f"common delay of every link: {verdict} at {delay_s * 1e3:g} ms")
        print(f"  beyond it mode {m['mode']} ({m.get('mode_label', m['function'])}) goes unstable "
              f"(|z| = {m['eigenvalue_abs']:.4f} at {math.floor(m['margin_samples']) + 1} samples; "
              f"modes' shares of the unstable eigenvector {shares})")
    return 0


def _plain(value):
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else str(value)
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def multilateral_nport(scenario, freq_hz):
    """The n-port of the free devices (``"rest"``): :class:`~bilateral.analysis.two_port.NPort`."""
    from .two_port import port_admittance

    return port_admittance(roster_parts(scenario, "rest"), freq_hz)


def modal_impedance(scenario, nport) -> np.ndarray:
    """What the devices feel per mode: ``Z_mode = Q Z Q^-1``, shape (F, n, n).

    ``Z`` is the impedance of the forces acting on the devices (``Y diag(sign)`` inverted:
    :attr:`NPort.power_admittance`), and ``f_mode = Q f``, ``v_mode = Q v``, so the force of
    mode ``r`` per velocity of mode ``r`` is ``Z_mode[r, r]``: for a force mode the inertia the
    operators push, for a position mode the stiffness that holds it.
    """
    k, p = scenario.devices.masters, scenario.devices.slaves
    q = mode_matrix(scenario.controller, k, p)
    z = np.linalg.inv(nport.power_admittance)
    return q @ z @ np.linalg.inv(q)


def print_multilateral_transparency(scenario, freq_hz, folder, as_json: bool) -> int:
    """What ``bilateral transparency`` prints for a multilateral scenario (and its JSON file)."""
    import json
    from pathlib import Path

    if scenario.devices.held_object:
        from .multilateral_held_report import print_held_transparency

        return print_held_transparency(scenario, freq_hz, folder, as_json)
    nport = multilateral_nport(scenario, freq_hz)
    z_mode = modal_impedance(scenario, nport)
    functions = mode_functions(scenario.controller, scenario.devices.masters + scenario.devices.slaves)
    w = 2 * math.pi * nport.freq_hz
    payload = {"scenario": scenario.name, "world": scenario.world, "freq_hz": nport.freq_hz.tolist(),
               "ports": [f"{pt.device} ({pt.kind}, {pt.force} -> {pt.velocity})" for pt in nport.ports],
               "admittance_abs": np.abs(nport.admittance).tolist(),
               "hybrid_abs": np.abs(nport.hybrid()).tolist(),
               "hybrid_ports": [pt.device for pt in nport.hybrid_ports],
               "mode_functions": list(functions),
               "modal_impedance_abs": np.abs(np.diagonal(z_mode, axis1=1, axis2=2)).tolist()}
    Path(folder).mkdir(parents=True, exist_ok=True)
    (Path(folder) / "transparency.json").write_text(json.dumps(payload) + "\n", encoding="utf-8")
    if as_json:
        print(json.dumps(payload))
        return 0
    print(f"{scenario.name}: the {len(nport.ports)}-port of the free devices (v = Y f), ports "
          + ", ".join(pt.device for pt in nport.ports))
    print("  what each mode feels, Z_mode[r, r] = (Q Z Q^-1)[r, r]: force modes as a mass "
          "Im Z / w (kg), position modes as a stiffness |Z| w (N/m)")
    shown = np.unique(np.clip(np.searchsorted(nport.freq_hz, [1.0, 10.0, 100.0]), 0, w.size - 1))
    for f_i in shown:
        cells = []
        for r, fn in enumerate(functions):
            z = z_mode[f_i, r, r]
            cells.append(f"mode {r} {fn}: {z.imag / w[f_i]:.3g} kg" if fn == "force"
                         else f"mode {r} {fn}: {abs(z) * w[f_i]:.3g} N/m")
        print(f"  {nport.freq_hz[f_i]:8.3g} Hz  " + "; ".join(cells))
    print(f"transparency.json in {folder}/")
    return 0
