"""``bilateral sweep``: the command line's thin layer over :func:`bilateral.sweep`."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import ConfigError

CONFIRM_POINTS = 100_000   # above this many points a sweep runs only with --yes


class _Ordered(argparse.Action):
    """Collect --grid and --values in the order given: that order is the dimensions'."""

    def __call__(self, parser, namespace, value, option_string=None):
        items = getattr(namespace, "axes", None) or []
        items.append((self.dest, value))
        namespace.axes = items


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sweep", help="run a scenario over grids of keys and random draws, in-process or on Dask",
        description="Every point runs the scenario with its values; per point the metrics, whether "
                    "it went unstable (signal, time) and with --stability the exact delay margin. "
                    "Results: OUT/sweep.zarr (xarray), sweep.toml (reruns it), figures. See "
                    "docs/sweeps.md.")
    p.add_argument("name", help="preset name, path to a scenario .toml, or a sweep.toml to rerun")
    p.add_argument("--grid", action=_Ordered, dest="grid", metavar="KEY=LO:HI:N",
                   help="N points from LO to HI (KEY=log:LO:HI:N: geometric); repeatable")
    p.add_argument("--values", action=_Ordered, dest="values", metavar="KEY=A,B,C",
                   help="explicit values (numbers, words, true/false); repeatable")
    p.add_argument("--random", action="append", default=[], metavar="KEY=DIST",
                   help="uniform:LO:HI, normal:SD, normal:P%%, lognormal:S or ±P%% (+-P%%) around the "
                        "scenario's value; repeatable, with --samples")
    p.add_argument("--samples", type=int, default=None, help="joint random draws per grid point")
    p.add_argument("--seed", type=int, default=0, help="seed of the random draws (default 0)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="change the base scenario (repeatable)")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--metrics", default=None, metavar="M1,M2",
                       help="metrics to keep ('none': no simulation, with --stability)")
    which.add_argument("--all", action="store_true", help="keep every metric of the world (default)")
    p.add_argument("--stability", action="store_true",
                   help="keep the exact delay margin / delay independence (network world)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="a local Dask cluster of N processes")
    where.add_argument("--scheduler", default=None, metavar="ADDR",
                       help="an existing Dask cluster, tcp://HOST:PORT")
    p.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                   help="seconds to try to reach --scheduler (default 10)")
    p.add_argument("--chunk", type=int, default=None, metavar="B",
                   help="points per batched simulation (default 256, fewer for long runs)")
    p.add_argument("--out", type=Path, default=None, help="results folder (default bilateral-out/NAME-sweep)")
    p.add_argument("--resume", action="store_true", help="continue the sweep in --out")
    p.add_argument("--yes", action="store_true", help=f"run more than {CONFIRM_POINTS} points")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.set_defaults(func=run_command, axes=[])


def _pairs(items, option: str, example: str) -> list[tuple[str, str]]:
    out = []
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip() or not text.strip():
            raise ConfigError(option, f"{item!r} is not KEY=SPEC", f"e.g. {example}")
        out.append((key.strip(), text.strip()))
    return out


def _plan(args):
    from ..cli_args import parse_set
    from ..scenarios import load_scenario
    from .plan import _split_values, make_plan
    from .spec_toml import is_sweep_file, plan_from_toml

    path = Path(args.name)
    if path.suffix == ".toml" and path.is_file() and is_sweep_file(path.read_text(encoding="utf-8")):
        if args.axes or args.random or args.set or args.samples or args.metrics or args.stability:
            raise ConfigError("sweep.toml", "a sweep file fixes the sweep",
                              "no --grid, --values, --random, --samples, --set, --metrics, --stability")
        return plan_from_toml(path.read_text(encoding="utf-8"), args.chunk)
    sc = load_scenario(args.name).with_changes(parse_set(args.set))
    grid = {}
    for kind, item in args.axes:
        (key, text), = _pairs([item], f"--{kind}", "controller.force_gain=0.5:2:7")
        if key in grid:
            raise ConfigError(key, "is swept twice", "each key in one --grid, --values or --random")
        grid[key] = text if kind == "grid" else _split_values(text)
    random = dict(_pairs(args.random, "--random", "slave.mass_kg=±20%"))
    metrics = None
    if args.metrics is not None:
        metrics = () if args.metrics.strip() == "none" else tuple(
            m.strip() for m in args.metrics.split(",") if m.strip())
    return make_plan(sc, grid=grid, random=random or None, samples=args.samples, seed=args.seed,
                     metrics=metrics, stability=args.stability, chunk=args.chunk)


def run_command(args) -> int:
    from ..cli_args import DEFAULT_OUT
    from ..cli_outputs import writable_out

    plan = _plan(args)
    # before the calibration and the run: one line, not a traceback at the first chunk
    writable_out(args.out if args.out is not None else DEFAULT_OUT / f"{plan.scenario.name}-sweep")
    if plan.n_points > CONFIRM_POINTS and not args.yes and not args.resume:
        raise ConfigError("--yes", f"{plan.n_points} points (more than {CONFIRM_POINTS})",
                          "add --yes to run them")
    from .execute import run_plan

    out = args.out if args.out is not None else DEFAULT_OUT / f"{plan.scenario.name}-sweep"
    started = time.perf_counter()
    try:
        ds = run_plan(plan, workers=args.workers, scheduler=args.scheduler, out=out,
                      resume=args.resume, progress=sys.stderr.isatty(), announce=print,
                      connect_timeout_s=args.connect_timeout)
    except KeyboardInterrupt:
        done = len(list((out / "done").glob("[0-9]*"))) if (out / "done").exists() else 0
        print(f"bilateral: interrupted; {done} of {plan.n_chunks} chunks are in {out} "
              "(the same command with --resume continues)", file=sys.stderr)
        return 130
    status = ds["status"].values
    print(f"{status.size} points: {int((status == 0).sum())} ok, {int((status == 1).sum())} unstable, "
          f"{int((status == 2).sum())} invalid ({time.perf_counter() - started:.3g} s in all)")
    reasons = sorted({r for r in np.asarray(ds["invalid_reason"].values).ravel() if r})
    for r in reasons[:3]:
        print(f"  invalid: {r}")
    written = []
    if not args.no_figures:
        from ..plot.sweep_figures import sweep_figures

        written = sweep_figures(ds, out)
    print(f"results in {out}/: sweep.zarr, sweep.toml, scenario.toml"
          + "".join(f", {p.name}" for p in written))
    return 0
