"""``bilateral stability`` and ``bilateral transparency``: the analysis commands of the CLI.

Kept apart from :mod:`bilateral.cli` (the simulation and real-time commands) because
they share nothing with them but the argument conventions; both analyse the loop
as built, from the same linearisation of the compiled kernels.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from .cli_args import DEFAULT_OUT, parse_set
from .errors import ConfigError


def _parse_map(items: list[str]) -> list[tuple[str, tuple[float, float]]]:
    out = []
    for item in items:
        key, sep, text = item.partition("=")
        lo, colon, hi = text.partition(":")
        try:
            bounds = (float(lo), float(hi))
        except ValueError:
            bounds = None
        if not sep or not colon or bounds is None or not bounds[0] < bounds[1]:
            raise ConfigError("--map", f"{item!r} is not PARAM=lo:hi with lo < hi",
                              "e.g. controller.network_observer_cutoff_rad_s=50:3000")
        out.append((key.strip(), bounds))
    if len(out) != 2:
        raise ConfigError("--map", f"{len(out)} parameters given", "exactly two PARAM=lo:hi")
    return out


def _stability_per_axis(sc, args) -> int:
    """``bilateral stability`` of a device with n independent axes: each axis on its own."""
    from .analysis.stability import not_applicable, stability_report

    if args.map:
        raise ConfigError("--map", f"maps one axis, the scenario has sim.axes = {sc.sim.axes}",
                          "sim.axes = 1 (give that axis's values)")
    per_axis = [stability_report(one) for one in sc.axis_scenarios()]
    if args.json:
        print(json.dumps({"scenario": sc.name, "world": sc.world, "axes": [
            {"axis": a, "tests": [v.to_json() for v in verdicts],
             "not_applicable": not_applicable(sc.axis_scenarios()[a])}
            for a, verdicts in enumerate(per_axis)]}, indent=2))
        return 0
    print(f"{sc.name}: {sc.sim.axes} independent axes, each analysed on its own")
    for a, verdicts in enumerate(per_axis):
        print(f"axis {a}:")
        for v in verdicts:
            print(f"  {v.test:<21} {v.model}")
            print(f"  {'':<21} {v.summary()}")
        skipped = not_applicable(sc.axis_scenarios()[a])
        if skipped:
            print(f"  not analysed: {', '.join(skipped)} ({next(iter(skipped.values()))})")
    return 0


def _cmd_stability(args) -> int:
    from .analysis.stability import gains_of, stability_report
    from .analysis.stability_map import stability_map
    from .scenarios import load_scenario

    sc = load_scenario(args.name).with_changes(parse_set(args.set))
    if args.delay_map is not None:
        if args.map or args.at is not None:
            raise ConfigError("--delay-map", "is its own map", "leave out --map and --at")
        from .cli_delay_map import run_delay_map

        return run_delay_map(sc, args.delay_map, args.out, args.json)
    if args.at is not None or sc.world == "arm":
        if sc.world != "arm":
            raise ConfigError("--at", f"applies to the arm world, not {sc.world!r}",
                              "leave it out, or name an arm scenario")
        if args.map:
            return _arm_map(sc, args, "margin")
        from .analysis.arm_loop import parse_at, print_arm_stability

        return print_arm_stability(sc, parse_at(args.at) if args.at is not None else None,
                                   args.json)
    if sc.world == "teleop" and not args.map:
        from .analysis.predictor_loop import print_stability as print_teleop_stability

        return print_teleop_stability(sc, args.json)
    if sc.world == "multilateral" and not args.map:
        from .analysis.multilateral_loop import print_multilateral_stability

        return print_multilateral_stability(sc, args.json)
    if sc.world != "network":
        raise ConfigError("scenario", f"world {sc.world!r} has no delay-stability analysis"
                          + (" map" if sc.world in ("teleop", "multilateral") else ""),
                          "a scenario of world 'network' (or 'teleop', 'multilateral' without --map, "
                          "'arm' with or without --at)")
    spec = _parse_map(args.map) if args.map else None
    for key, _range in spec or ():
        sc.get(key)  # unknown keys fail before the analysis runs
    if args.map:
        from .cli_outputs import writable_out

        writable_out(Path(args.out) if args.out is not None else DEFAULT_OUT / sc.name)
    if sc.sim.axes > 1:
        return _stability_per_axis(sc, args)
    from .analysis.stability import not_applicable

    if args.map and args.model != "compiled_loop":
        from .plugins.kinds import refuse_plugins

        # before the verdicts: the closed-form models are of the built-in blocks (stability_map.py)
        refuse_plugins(sc, f"the map's model {args.model!r}",
                       hint="--model compiled_loop (the loop as compiled, plug-ins included)")
    verdicts = stability_report(sc)
    skipped = not_applicable(sc)
    payload = {"scenario": sc.name, "world": sc.world,
               "tests": [v.to_json() for v in verdicts], "not_applicable": skipped}
    if args.map:
        from .plot.stability_figures import save_stability_map

        (px, rx), (py, ry) = spec
        result = stability_map(sc, px, rx, py, ry, n=args.n, model=args.model,
                               progress=not args.json)
        folder = Path(args.out) if args.out is not None else DEFAULT_OUT / sc.name
        path = save_stability_map(result, folder / "stability_map.png",
                                  point=(float(sc.get(px)), float(sc.get(py))))
        finite = np.isfinite(result["margin_s"])
        payload["map"] = {"figure": str(path), "model": args.model, "param_x": px, "param_y": py,
                          "points": int(result["margin_s"].size),
                          "stable_fraction": float(result["stable"].mean()),
                          "delay_independent_fraction": float(result["delay_independent"].mean()),
                          "min_finite_margin_s": (float(result["margin_s"][finite].min())
                                                  if finite.any() else None)}
    if args.json:
        print(json.dumps(payload, indent=2))
        return 0
    g = gains_of(sc)
    from .plugins.kinds import references

    plugged = references(sc)
    if plugged:
        # the built-in controller's gains would not be the loop's: name the plug-ins instead
        print(f"{sc.name}: " + ", ".join(f"{key} {ref}" for key, ref in plugged)
              + f" (plug-ins); worst-case delays D_c = {g['control_delay_s']:g} s, "
              f"D_m = {g['measurement_delay_s']:g} s")
    else:
        print(f"{sc.name}: b = K_n/M_n = {g['b']:.4g}, K_Pc = {g['kpc']:g}, K_Dc = {g['kdc']:g}, "
              f"K_P = {g['kp']:g}, K_D = {g['kd']:g}, network-observer cut-off {g['g']:g} rad/s; "
              f"worst-case delays D_c = {g['control_delay_s']:g} s, D_m = {g['measurement_delay_s']:g} s")
    for v in verdicts:
        print(f"  {v.test:<21} {v.model}")
        print(f"  {'':<21} {v.summary()}")
    for why in sorted(set(skipped.values())):
        names = ", ".join(t for t, w in skipped.items() if w == why)
        print(f"  not analysed: {names} ({why})")
    if "map" in payload:
        m = payload["map"]
        print(f"map: {m['points']} points, stable {m['stable_fraction']:.0%}, delay-independent "
              f"{m['delay_independent_fraction']:.0%}; figure {m['figure']}")
    return 0


def _arm_map(sc, args, kind: str) -> int:
    """``--map N`` of an arm scenario: ``kind`` "margin" (stability) or "merit" (transparency)."""
    from .analysis.arm_two_port import check_grid_points
    from .cli_arm import print_arm_map
    from .cli_outputs import writable_out

    if args.at is not None:
        raise ConfigError("--at", "the map covers the workspace itself", "leave out --at or --map")
    items = args.map if isinstance(args.map, list) else [args.map]  # stability's takes words
    if len(items) != 1:
        raise ConfigError("--map", f"{' '.join(items)!r} for an arm scenario",
                          "one integer N in [2, 41]: N x N slave configurations")
    n = check_grid_points(items[0])
    folder = writable_out(Path(args.out) if args.out is not None else DEFAULT_OUT / sc.name)
    return print_arm_map(sc, n, folder, args.json, kind)


def _parse_grid(text: str) -> np.ndarray:
    """``LO:HI[:N]`` (Hz) as a log-spaced grid of N points (default 500)."""
    parts = text.split(":")
    try:
        lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2]) if len(parts) > 2 else 500
    except (ValueError, IndexError):
        raise ConfigError("--freq", f"{text!r} is not LO:HI[:N]", "e.g. 0.1:400:500 (Hz)") from None
    if len(parts) > 3 or n < 2 or not (0 < lo < hi):
        raise ConfigError("--freq", f"{text!r}", "0 < LO < HI, N >= 2, e.g. 0.1:400:500 (Hz)")
    return np.logspace(np.log10(lo), np.log10(hi), n)


def _cmd_transparency(args) -> int:
    from .analysis.transparency import format_report, to_json, transparency_report
    from .cli_outputs import writable_out
    from .scenarios import load_scenario

    sc = load_scenario(args.name).with_changes(parse_set(args.set))
    if args.contact:
        from .analysis.transparency import contact_switch

        if not contact_switch(sc):
            raise ConfigError("--contact", f"does not apply to {sc.name} (world {sc.world!r}"
                              + (f", scheme {sc.controller.scheme!r}" if sc.world == "teleop" else "")
                              + "): nothing in its loop switches on contact",
                              "a network-world scenario with force.feedback = 'estimated' (eq 79)")
    if (args.at is not None or args.map is not None) and sc.world != "arm":
        raise ConfigError("--at" if args.at is not None else "--map",
                          f"applies to the arm world, not {sc.world!r}",
                          "leave it out, or name an arm scenario")
    grid = _parse_grid(args.freq) if args.freq else None
    if sc.world == "arm":
        if args.measure or args.contact:
            raise ConfigError("--measure" if args.measure else "--contact",
                              "not for the arm world (its model only, linearised at q0)",
                              "leave it out")
        if args.map is not None:
            return _arm_map(sc, args, "merit")
        from .analysis.arm_loop import linear_arm_scenario, parse_at
        from .cli_arm import print_arm_transparency

        at = parse_at(args.at) if args.at is not None else None
        linear_arm_scenario(sc, at)  # a bad --at fails here, before any output is written
        folder = writable_out(Path(args.out) if args.out is not None else DEFAULT_OUT / sc.name)
        return print_arm_transparency(sc, at, grid, folder, args.json)
    folder = writable_out(Path(args.out) if args.out is not None else DEFAULT_OUT / sc.name)
    if sc.world == "multilateral":
        from .analysis.multilateral_loop import print_multilateral_transparency
        from .analysis.two_port import default_grid

        freq = grid if grid is not None else default_grid(sc.sim.period_s)
        return print_multilateral_transparency(sc, freq, folder, args.json)
    rep = transparency_report(sc, grid, measure=args.measure,
                              operating_point="contact" if args.contact else "rest")
    from .plot.transparency_figures import save_transparency_figures

    folder = Path(args.out) if args.out is not None else DEFAULT_OUT / sc.name
    paths = save_transparency_figures(rep, folder)
    payload = to_json(rep)
    payload["figures"] = [str(p) for p in paths]
    (folder / "transparency.json").write_text(json.dumps(payload) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(payload))
        return 0
    print(format_report(rep))
    print(f"figures and transparency.json in {folder}/: " + ", ".join(p.name for p in paths))
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``stability`` and ``transparency`` on the CLI's subcommand parser."""
    stab = sub.add_parser(
        "stability", help="delay stability of a network scenario: the thesis's test and the exact one",
        description="Prints what each test says for the scenario's gains (delays: constant + variable "
                    "bound of each channel). --json keys: scenario, world, tests[] with test, model, "
                    "delay_s (s: D_c for eq 66, round trip for the built loop), stable, "
                    "delay_independent, delay_margin_s (s; null when infinite or not given), "
                    "summary, details; and map{} with --map.")
    stab.add_argument("name", help="preset name or path to a .toml file (world 'network')")
    stab.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    stab.add_argument("--map", nargs="+", metavar="PARAM=lo:hi", default=None,
                      help="draw the delay margin over two parameters (PARAM=lo:hi twice); an "
                           "arm scenario: --map N, the force-gain margin over N x N slave "
                           "configurations (writes arm_margin_map.png and .json)")
    stab.add_argument("--n", type=int, default=41, help="grid points per axis of the map")
    stab.add_argument("--delay-map", default=None, metavar="LO:HI[:N]",
                      help="a predictor scheme (teleop smith, cdob, mmt, coupled): stability over "
                           "true x assumed round trip LO..HI s, N points each (default 25); "
                           "writes delay_map.png")
    stab.add_argument("--model", choices=("real_loop", "thesis_exact", "compiled_loop"),
                      default="real_loop",
                      help="which model the map shows (compiled_loop: the loop as compiled, "
                           "plug-ins included, in free motion)")
    stab.add_argument("--out", type=Path, default=None,
                      help=f"folder of the map figure (default {DEFAULT_OUT}/NAME)")
    stab.add_argument("--json", action="store_true", help="print the verdicts as JSON")
    stab.add_argument("--at", default=None, metavar="Q0",
                      help="arm world: the slave's joint angles (rad, comma-separated) to "
                           "linearise at (default its initial angles)")
    stab.set_defaults(func=_cmd_stability)
    tr = sub.add_parser(
        "transparency", help="hybrid matrix H, transmitted impedance and Z-width of a scenario "
                             "(model; --measure: also identified from the simulation)",
        description="Conventions: [f_h; -v_s] = H [v_m; f_e], ideal [[0, 1], [-1, 0]] "
                    "(docs/transparency.md). Prints a table and writes hybrid_bode.png, "
                    "transmitted_impedance.png, z_width.png and transparency.json (every number; "
                    "complex values as {re, im}).")
    tr.add_argument("name", help="preset name or path to a .toml file (world 'bilateral' or 'network')")
    tr.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    tr.add_argument("--measure", action="store_true",
                    help="identify H from the nonlinear simulation too (two batched experiments)")
    tr.add_argument("--freq", default=None, metavar="LO:HI[:N]",
                    help="model grid in Hz, log-spaced (default 0.1 Hz to 0.9 Nyquist, 500 points)")
    tr.add_argument("--contact", action="store_true",
                    help="linearise the estimated force of eq 79 in contact (K̂ = the wall's K_e); "
                         "default: at rest, out of contact")
    tr.add_argument("--at", default=None, metavar="Q0",
                    help="arm world: the slave's joint angles (rad, comma-separated) to "
                         "linearise at (default its initial angles)")
    tr.add_argument("--map", default=None, metavar="N",
                    help="arm world: the hybrid matrix's figures of merit at 1 Hz over N x N "
                         "slave configurations (writes arm_transparency_map.png and .json)")
    tr.add_argument("--json", action="store_true", help="print every number as JSON")
    tr.add_argument("--out", type=Path, default=None,
                    help=f"folder of the figures and transparency.json (default {DEFAULT_OUT}/NAME)")
    tr.set_defaults(func=_cmd_transparency)
