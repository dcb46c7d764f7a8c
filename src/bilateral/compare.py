"""``bilateral compare``: the field's schemes and the thesis's on one operator, plant and network.

The scenario (world ``teleop``) gives the operator, devices, environment and channels.
Every teleop scheme is one element of ONE batch (``controller.scheme`` is a per-element
value); ``dob-network``, the thesis's network scheme, runs through the ``network``
world with the same sections mapped across (:func:`network_scenario`). A scheme that
goes unstable is reported with the signal and time; the others are run again without
it and finish.

Mapping to the network world (``dob-network``): ``sim``, ``master``, ``slave``,
``encoder``, ``estimators``, ``operator``, ``environment``, ``control_channel`` (master
-> slave) and ``measurement_channel`` (slave -> master) are copied as they are; the
thesis scheme's own sections (``controller``, ``master_drive``, ``force``,
``adaptation``, ``compensation``) are those of the shipped preset
:data:`THESIS_PRESET` (the handle moved by the hand, the estimated force of eq 79 with
the stiffness adaptation of §3.2.3); a ``--set`` of one of those sections changes
them.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from .controllers.teleop.params import SCHEMES, applies, for_scheme
from .errors import ConfigError, SimulationUnstable
from .plugins.registry import is_reference
from .plugins.registry import load as load_plugin

THESIS = "dob-network"
ALL_SCHEMES = (*SCHEMES, THESIS)
THESIS_PRESET = "delay-force-adaptive"
MAPPED = ("sim", "master", "slave", "encoder", "estimators", "operator", "environment",
          "control_channel", "measurement_channel")
THESIS_SECTIONS = ("controller", "master_drive", "force", "adaptation", "compensation")
# below this R² the line explains under half of the operator's force in steady contact: the
# slope is no stiffness a reader should take as felt (hysteresis of friction alone keeps a
# spring-like pp at 0.8 in compare-wall, so the model fit's 0.9 would flag every scheme)
FIT_R2_MIN = 0.5


def parse_schemes(text: str) -> list[str]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    bad = [s for s in names if s not in ALL_SCHEMES and not is_reference(s)]
    if bad:
        raise ConfigError("--schemes", f"unknown scheme{'s' * (len(bad) > 1)} "
                          + ", ".join(repr(b) for b in bad), ", ".join(ALL_SCHEMES))
    twice = sorted({s for s in names if names.count(s) > 1})
    if not names or twice:
        raise ConfigError("--schemes", f"{text!r} is not a comma-separated list of distinct schemes"
                          + (f" ({', '.join(twice)} twice)" if twice else ""), ", ".join(ALL_SCHEMES))
    for s in names:
        if is_reference(s):
            load_plugin(s)  # its section exists before the scenarios are read; refused in one line
    return names


def _teleop(scheme: str) -> bool:
    """Whether ``scheme`` runs in the teleop world (a built-in scheme or a plug-in)."""
    return scheme in SCHEMES or is_reference(scheme)


def _split_changes(changes: dict, schemes: list[str]) -> tuple[dict, dict, dict]:
    """``(shared, controller, thesis)``: keys for every scheme, teleop controller keys, thesis keys."""
    shared, ctrl, thesis = {}, {}, {}
    for key, value in changes.items():
        section, _, field = key.partition(".")
        if section in THESIS_SECTIONS and section != "controller":
            thesis[key] = value
        elif section == "controller":
            if field == "scheme":
                raise ConfigError(key, "is chosen by --schemes in a comparison", "--schemes A,B,...")
            teleop = [s for s in schemes if _teleop(s)]
            if not any(applies(field, s) for s in teleop):
                raise ConfigError(key, "applies to none of the compared teleop schemes",
                                  "a controller field of " + ", ".join(teleop or ["(none)"]))
            ctrl[field] = value
        else:
            shared[key] = value
    return shared, ctrl, thesis


def teleop_scenario(base, scheme: str, ctrl: dict, own: dict | None = None):
    """``base`` (teleop world) with ``scheme`` and the controller fields that apply to it (and,
    for a plug-in, ``own``: dotted keys of its own section)."""
    section = for_scheme(base.controller, scheme)
    changes = {f"controller.{f.name}": getattr(section, f.name) for f in dataclasses.fields(section)}
    changes.update({f"controller.{k}": v for k, v in ctrl.items() if applies(k, scheme)})
    return base.with_changes({**changes, **(own or {})})


def _plugin_changes(shared: dict, schemes: list[str]) -> dict:
    """``{key: (ref, value)}`` of the keys of a compared plug-in's own section."""
    from .plugins.registry import LOADED

    sections = {p.name: ref for ref, p in LOADED.items()}
    out = {}
    for key, value in shared.items():
        ref = sections.get(key.partition(".")[0])
        if ref is None:
            continue
        if ref not in schemes:
            raise ConfigError(key, f"is the plug-in {ref!r}'s, which is not compared", f"--schemes ...,{ref}")
        out[key] = (ref, value)
    return out


def network_scenario(base, thesis_changes: dict):
    """The thesis's network scheme on ``base``'s operator, devices, environment and channels."""
    from .plugins.kinds import references
    from .plugins.registry import KINDS_LOADED
    from .scenarios import load_scenario
    from .scenarios.schema import Scenario

    thesis = load_scenario(THESIS_PRESET).to_dict()
    mine = base.to_dict()
    # a plug-in environment law's or operator model's own section goes with the section naming it
    own = tuple(KINDS_LOADED[ref].name for _key, ref in references(base))
    data = {"name": f"{base.name}/{THESIS}", "summary": base.summary, "world": "network",
            **{k: mine[k] for k in (*MAPPED, *own) if k in mine},
            **{k: thesis[k] for k in THESIS_SECTIONS if k in thesis}}
    return Scenario.from_dict(data).with_changes(thesis_changes)


def _run_batch(scenarios: list) -> tuple[list, dict]:
    """Element trajectories of a batch, rerunning without the unstable ones; and the failures."""
    from .sim.simulate import simulate

    todo = list(range(len(scenarios)))
    runs: dict[int, object] = {}
    failures: dict[int, tuple[str, float]] = {}
    while todo:
        try:
            traj = simulate([scenarios[b] for b in todo])
        except SimulationUnstable as err:
            for j, what in err.failures.items():
                failures[todo[j]] = what
                runs[todo[j]] = err.trajectory.select(j)
            todo = [b for j, b in enumerate(todo) if j not in err.failures]
            continue
        for j, b in enumerate(todo):
            runs[b] = traj.select(j)
        todo = []
    return [runs[b] for b in range(len(scenarios))], failures


def run_compare(name: str, schemes: list[str], changes: dict) -> tuple[dict, dict, dict]:
    """Run the comparison: ``(scenarios, trajectories, metrics)``, each keyed by scheme.

    ``metrics[scheme]`` holds the :mod:`~bilateral.analysis.teleop_metrics` values plus
    ``stable``, the verdict of :mod:`~bilateral.analysis.verdict` (``runaway``,
    ``limit_cycle`` or ``bounded``), ``stable_reason`` (one line), the oscillation's
    figures where one was judged, and, for a runaway, ``unstable_signal`` and
    ``unstable_time_s``.
    """
    from .analysis.teleop_metrics import comparison_metrics
    from .analysis.verdict import run_verdicts
    from .scenarios import load_scenario

    shared, ctrl, thesis = _split_changes(changes, schemes)
    own = _plugin_changes(shared, schemes)  # a plug-in's own section: that scheme's scenario only
    shared = {k: v for k, v in shared.items() if k not in own}
    base = load_scenario(name)
    if base.world != "teleop":
        raise ConfigError("scenario", f"world {base.world!r} cannot be compared", "a teleop-world scenario")
    # the preset's own scheme fields stay with their scheme (for_scheme resets the others)
    base = base.with_changes(shared) if shared else base
    scen = {s: teleop_scenario(base, s, ctrl, {k: v for k, (ref, v) in own.items() if ref == s})
            for s in schemes if _teleop(s)}
    if THESIS in schemes:
        scen[THESIS] = network_scenario(base, thesis)   # base has the shared changes already
    trajs, failures = {}, {}
    teleop = [s for s in schemes if _teleop(s)]
    if teleop:
        runs, failed = _run_batch([scen[s] for s in teleop])
        trajs.update(zip(teleop, runs, strict=True))
        failures.update({teleop[b]: f for b, f in failed.items()})
    if THESIS in schemes:
        runs, failed = _run_batch([scen[THESIS]])
        trajs[THESIS] = runs[0]
        if failed:
            failures[THESIS] = failed[0]
    metrics = {}
    for s in schemes:
        values = {k: float(v[0]) for k, v in comparison_metrics(trajs[s], [scen[s]]).items()}
        verdict = run_verdicts(trajs[s], [scen[s]], {0: failures[s]} if s in failures else None)[0]
        values.update({("stable" if k == "verdict" else
                        "stable_reason" if k == "reason" else k): v
                       for k, v in verdict.to_json().items()})
        if s in failures:
            values["unstable_signal"], values["unstable_time_s"] = failures[s]
        metrics[s] = values
    return {s: scen[s] for s in schemes}, {s: trajs[s] for s in schemes}, metrics


def format_table(metrics: dict) -> str:
    """Metrics as rows, schemes as columns."""
    from .analysis.teleop_metrics import UNITS

    schemes = list(metrics)
    width = max(11, *(len(s) for s in schemes))
    rows = [f"{'metric':<30}{'unit':>6}  " + "".join(f"{s:>{width + 1}}" for s in schemes)]
    for key, unit in UNITS.items():
        cells = "".join(f"{metrics[s][key]:>{width + 1}.4g}" for s in schemes)
        rows.append(f"{key:<30}{unit:>6}  {cells}")
    for key in ("perceived_stiffness_model_n_per_m", "z_width_db_at_1hz"):   # --transparency
        if all(key in metrics[s] for s in schemes):
            unit = "N/m" if key.endswith("n_per_m") else "dB"
            cells = "".join(f"{metrics[s][key]:>{width + 1}.4g}" for s in schemes)
            rows.append(f"{key:<30}{unit:>6}  {cells}")
    cells = "".join(f"{metrics[s]['stable']:>{width + 1}}" for s in schemes)
    rows.append(f"{'stable':<30}{'':>6}  {cells}")
    for s in schemes:
        k, r2 = metrics[s].get("perceived_stiffness_n_per_m"), metrics[s].get("perceived_stiffness_fit_r2")
        if k is not None and np.isfinite(k) and k < 0:
            rows.append(f"{s}: perceived stiffness {k:.4g} N/m is negative (fit R² {r2:.2f}): the "
                        "operator's force fell as the master went deeper; no spring was felt")
        elif k is not None and np.isfinite(k) and not r2 >= FIT_R2_MIN:
            rows.append(f"{s}: perceived stiffness {k:.4g} N/m from a poor fit (R² {r2:.2f} < "
                        f"{FIT_R2_MIN:g}: the line explains little of the operator's force)")
    for s in schemes:
        if metrics[s]["stable"] == "runaway":
            rows.append(f"{s}: unstable, {metrics[s]['unstable_signal']} ran away at "
                        f"t = {metrics[s]['unstable_time_s']:.3f} s (metrics up to then)")
        elif metrics[s]["stable"] == "limit_cycle" or not metrics[s].get("judged", True):
            rows.append(f"{s}: {metrics[s]['stable']}, {metrics[s]['stable_reason']}")
    rows.append("stable: runaway (stopped at the runaway limits), limit_cycle (a sustained "
                "oscillation while the hand holds still), bounded (neither; docs/schemes.md)")
    return "\n".join(rows)


def _json_value(v):
    return None if isinstance(v, float) and not np.isfinite(v) else v


def _multilateral(args):
    """The scenario with its ``--set`` changes if it is of the multilateral world, else None."""
    from .cli_args import parse_set
    from .scenarios import load_scenario

    base = load_scenario(args.name)
    if base.world != "multilateral":
        return None
    return base.with_changes(parse_set(args.set))


def command(args) -> int:
    """``bilateral compare`` (see :func:`add_parser`)."""
    from .cli_args import parse_set
    from .cli_outputs import writable_out

    if args.estimators is not None:   # the environment estimators, docs/estimation.md
        from .estimator_compare import command as estimators_command
        return estimators_command(args)
    if args.out is not None:
        writable_out(args.out)
    base = _multilateral(args)
    if base is not None:
        from .compare_modes import command_modes

        return command_modes(args, base, _run_batch)
    schemes = parse_schemes(args.schemes if args.schemes is not None else ",".join(ALL_SCHEMES))
    scen, trajs, metrics = run_compare(args.name, schemes, parse_set(args.set))
    figure = None
    if args.transparency:
        from .analysis.transparency import compare_transparency
        from .cli_args import DEFAULT_OUT
        from .plot.transparency_figures import save_compare_transparency

        reports = compare_transparency(scen, metrics)
        folder = Path(args.out) if args.out is not None else DEFAULT_OUT / args.name
        folder.mkdir(parents=True, exist_ok=True)
        figure = save_compare_transparency(reports, folder / "compare_transparency.png")
    if args.out is not None:
        write_outputs(Path(args.out), scen, trajs, metrics)
    if args.json:
        print(json.dumps({s: {k: _json_value(v) for k, v in m.items()} for s, m in metrics.items()},
                         indent=2))
    else:
        first = next(iter(scen.values()))
        print(f"{args.name}: {first.sim.duration_s:g} s, schemes {', '.join(schemes)}")
        print(format_table(metrics))
        if args.out is not None:
            print(f"results in {args.out}/: one folder per scheme, compare_*.png, metrics.json")
        if figure is not None:
            print(f"transparency of every scheme (model): {figure}")
    return 0


def write_outputs(folder: Path, scen: dict, trajs: dict, metrics: dict) -> list[Path]:
    """Each scheme's trajectory folder (as ``bilateral run``), the overlays and metrics.json."""
    from .plot.teleop_figures import compare_figures

    folder.mkdir(parents=True, exist_ok=True)
    for s, traj in trajs.items():
        sub = folder / s
        sub.mkdir(exist_ok=True)
        traj.save(sub)
        (sub / "scenario.toml").write_text(scen[s].to_toml(), encoding="utf-8")
        (sub / "metrics.json").write_text(json.dumps(
            {"scenario": scen[s].name, "world": scen[s].world, "scheme": s,
             "metrics": {k: _json_value(v) for k, v in metrics[s].items()}}, indent=2) + "\n",
            encoding="utf-8")
    (folder / "metrics.json").write_text(json.dumps(
        {s: {k: _json_value(v) for k, v in m.items()} for s, m in metrics.items()}, indent=2) + "\n",
        encoding="utf-8")
    env = next(iter(scen.values())).environment
    return compare_figures(trajs, folder, env.position_m if env.enabled else None,
                           title=next(iter(scen.values())).name.split("/")[0])


def add_parser(sub) -> None:
    """Register ``bilateral compare`` on the CLI's sub-parsers."""
    p = sub.add_parser(
        "compare", help="run the field's teleoperation schemes and the thesis's side by side",
        description="Runs a teleop-world scenario once per scheme (the teleop schemes as one batch, "
                    "dob-network through the network world with the same operator, devices, "
                    "environment and channels) and prints one table. --json prints "
                    "{scheme: {metric: value}}. See docs/schemes.md.")
    p.add_argument("name", help="preset name or path to a .toml file (world 'teleop')")
    p.add_argument("--schemes", default=None, metavar="A,B,...",
                   help=f"schemes to compare (default all: {','.join(ALL_SCHEMES)}); for a multilateral "
                        "scenario its mode variants (equal, eq9, dominance, dominance@0, dominance@1)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="change a field; a controller field goes to the schemes it applies to")
    p.add_argument("--out", type=Path, default=None,
                   help="folder for each scheme's trajectory and the overlay figures")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument("--estimators", default=None, metavar="A,B,...",
                   help="instead of schemes: these environment estimators (thesis, gradient, rls, "
                        "hc-two-stage, hc-single-stage) on each environment, one row per pair, on a "
                        "network-world scenario such as compare-estimators")
    p.add_argument("--transparency", action="store_true",
                   help="also the model hybrid matrix of every scheme: one figure "
                        "compare_transparency.png (|h_ij| overlaid, Z-width, Z_t/Z_e) in --out (or "
                        "bilateral-out/NAME), and the model's perceived stiffness beside the measured one")
    p.set_defaults(func=command)
