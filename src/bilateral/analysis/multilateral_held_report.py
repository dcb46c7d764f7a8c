"""What ``bilateral stability`` and ``transparency`` say of the held-object roster.

The loop is :mod:`bilateral.analysis.multilateral_held`'s (two slaves and the object in one
block, linearised about the grasp). The ports of the n-port are the masters' operators and
the held object's environment (``f_e_o``: the force the object applies on an environment,
``+x``; ``v_o``); the slaves are no ports. What each mode feels is ``Z_mode = Q Z Q^-1``
with ``Z`` the impedance of forces acting on the devices, taken with a probe force on each
slave (``f_p_<tag>``, inputs of the grasp block) beside the operators' forces. With an ideal
acceleration control and exact estimates (docs/multilateral.md, "The held object in the
loop analysis"), for one master:

* mode 0 (force, ``f_m + f_s1 + f_s2``): ``Z = s (M_n/K_f + m_o/3)`` below the object's
  corner against the slaves (``sqrt(2 K_o / m_o)``): the object's mass shared by the three
  devices of the common motion;
* the grasp mode (``(x_s1 - x_s2)/2``): ``Z = s M_n/K_f + D_o + K_o/s``: the contact's
  spring and damper (each contact's ``K_o``, ``D_o``) and the force mode's inertia;
* the operator in free motion (``h11``): a mass ``3 M_n/K_f + m_o``; the force of an
  environment on the object reaches the hand as ``h12 = 1``, the object moves with the
  master as ``-h21 = 1``.
"""

from __future__ import annotations

import math

import numpy as np

from ..controllers.multilateral import mode_functions, mode_matrix


def mode_labels(scenario) -> list[str]:
    """Each mode row in words (the grasp set's rows; docs/multilateral.md, "Grasping")."""
    k = scenario.devices.masters
    functions = mode_functions(scenario.controller, scenario.devices.masters + scenario.devices.slaves)
    if scenario.controller.mode_set != "grasp":
        return list(functions)
    return (["force: the sum of every device's force", "position: the masters' mean against the slaves' mean"]
            + [f"position: master {i} against master {i + 1}" for i in range(1, k)]
            + ["grasp: half the squeeze (x_s1 - x_s2)/2, towards F_ref"])


def operating_point_summary(scenario) -> dict:
    """The grasp's operating point as printed and written (squeezes, forces, the sample's residual)."""
    from .multilateral_held import grasp_operating_point

    pt = grasp_operating_point(scenario)
    return {"contact_squeeze_m": list(pt.squeeze_m), "contact_force_n": list(pt.force_n),
            "fixed_point_residual": pt.residual,
            "valid": "while both contacts press (the push-only contact law's pressed branch)"}


def print_held_stability_header(scenario, m: dict, delay_s: float) -> None:
    """The first lines of ``bilateral stability`` for a held object."""
    op = m["operating_point"]
    print(f"{scenario.name}: {scenario.devices.masters} masters, 2 slaves holding one object, modes "
          f"{scenario.controller.mode_set!r}; {m['links']} links, each delayed {delay_s:g} s (worst "
          "case); hands holding")
    print(f"  linearised about the grasp: both contacts pressed at {op['contact_force_n'][0]:.4g} N "
          f"and {op['contact_force_n'][1]:.4g} N (squeezes {op['contact_squeeze_m'][0] * 1e3:.4g} mm, "
          f"{op['contact_squeeze_m'][1] * 1e3:.4g} mm); the model holds while both contacts press")


def held_transparency(scenario, freq_hz) -> dict:
    """The n-port of the held roster (operators, the object) and what each mode feels.

    Returns the :class:`~bilateral.analysis.two_port.NPort`, the modal impedance (F, n, n)
    over the devices (probes on the slaves, module doc), the mode functions and labels.
    """
    from ..plugins.multilateral_world import shape_of
    from .multilateral_held import held_parts
    from .two_port import loop_response, port_admittance

    sh = shape_of(scenario)
    parts = held_parts(scenario, "rest")
    nport = port_admittance(parts, freq_hz)
    tags = [dv.tag for dv in sh.roster.devices]
    forces = [f"f_h_{t}" for t in tags[:sh.masters]] + [f"f_p_{t}" for t in tags[sh.masters:]]
    resp = loop_response(parts, nport.freq_hz)
    y = resp[:, [parts.outputs.index(f"v_{t}") for t in tags]][:, :, [parts.inputs.index(f) for f in forces]]
    q = mode_matrix(scenario.controller, sh.masters, sh.slaves)
    z_mode = q @ np.linalg.inv(y) @ np.linalg.inv(q)
    return {"nport": nport, "z_mode": z_mode, "functions": mode_functions(scenario.controller, sh.n),
            "labels": mode_labels(scenario), "notes": parts.notes}


def _mode_cell(r: int, fn: str, z: complex, w: float) -> str:
    if fn == "force":
        return f"mode {r} force: {z.imag / w:.3g} kg"
    if fn == "position":
        return f"mode {r} position: {abs(z) * w:.3g} N/m"
    # a grasp mode: the contacts' spring and damper seen through it (Z = s M_n/K_f + D_o + K_o/s)
    return f"mode {r} grasp: {-z.imag * w:.4g} N/m, {z.real:.3g} N s/m"


def print_held_transparency(scenario, freq_hz, folder, as_json: bool) -> int:
    """What ``bilateral transparency`` prints for a held object (and its ``transparency.json``)."""
    import json
    from pathlib import Path

    rep = held_transparency(scenario, freq_hz)
    nport, z_mode, functions = rep["nport"], rep["z_mode"], rep["functions"]
    w = 2 * math.pi * nport.freq_hz
    h = nport.hybrid()
    payload = {"scenario": scenario.name, "world": scenario.world, "freq_hz": nport.freq_hz.tolist(),
               "ports": [f"{pt.device} ({pt.kind}, {pt.force} -> {pt.velocity})" for pt in nport.ports],
               "admittance_abs": np.abs(nport.admittance).tolist(), "hybrid_abs": np.abs(h).tolist(),
               "hybrid_ports": [pt.device for pt in nport.hybrid_ports], "mode_functions": list(functions),
               "mode_labels": rep["labels"],
               "modal_impedance_abs": np.abs(np.diagonal(z_mode, axis1=1, axis2=2)).tolist(),
               "operating_point": operating_point_summary(scenario)}
    Path(folder).mkdir(parents=True, exist_ok=True)
    (Path(folder) / "transparency.json").write_text(json.dumps(payload) + "\n", encoding="utf-8")
    if as_json:
        print(json.dumps(payload))
        return 0
    print(f"{scenario.name}: the {len(nport.ports)}-port of the held object (v = Y f), ports "
          + ", ".join(f"{pt.device} ({pt.kind})" for pt in nport.ports)
          + "; the object's port: f_e_o, its force on an environment, and v_o")
    print(f"  {rep['notes'][-1]}")
    shown = np.unique(np.clip(np.searchsorted(nport.freq_hz, [1.0, 10.0, 100.0]), 0, w.size - 1))
    if scenario.devices.masters == 1:
        print("  the operator (h11 as a mass, kg), an environment's force on the object at the hand "
              "(h12), the object's velocity per the master's (-h21):")
        for f_i in shown:
            print(f"  {nport.freq_hz[f_i]:8.3g} Hz  h11 {h[f_i, 0, 0].imag / w[f_i]:.3g} kg, |h12| "
                  f"{abs(h[f_i, 0, 1]):.3g}, |h21| {abs(h[f_i, 1, 0]):.3g}")
    else:
        # with several operators h11 is their block (each with the others' velocities imposed)
        print("  the hybrid matrix of the operators against the object: hybrid_abs in transparency.json")
    print("  what each mode feels, Z_mode[r, r] = (Q Z Q^-1)[r, r] (a probe force on each slave): "
          "force modes as a mass Im Z / w, position modes as a stiffness |Z| w, the grasp mode as "
          "-Im Z w (N/m; ideally K_o - w^2 M_n/K_f) and Re Z (N s/m; ideally D_o)")
    for r, label in enumerate(rep["labels"]):
        print(f"    mode {r}: {label}")
    for f_i in shown:
        cells = [_mode_cell(r, fn, z_mode[f_i, r, r], w[f_i]) for r, fn in enumerate(functions)]
        print(f"  {nport.freq_hz[f_i]:8.3g} Hz  " + "; ".join(cells))
    print(f"transparency.json in {folder}/")
    return 0
