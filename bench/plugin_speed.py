"""A plug-in copy of ``pp`` against the built-in ``pp``, batched, side by side in one process.

    python bench/plugin_speed.py [--batch 256] [--duration 2] [--repeats 3] [--world network]

The plug-in is ``examples/plugin/mylab/laws.py:pd_plus``: the built-in ``pp``'s equations
written again outside the package, compiled into a variant of the teleop world's loop
(``bilateral/plugins/teleop_world.py``). Both run ``teleop-pp`` through ``simulate`` end to
end, the same batch and horizon, alternately, best of ``--repeats``; the first run of each
is a warm-up (compiles, or loads the compiled loop). The results agree bit for bit (checked
here, exit status 1 if not). Issue 26's target: the plug-in at least 0.9 of the built-in.
``bench/run.py`` runs this as two rows and checks the target.

``--world network``: the network world's plug-in controller ``mylab.net:observer_pd`` (the
thesis's eqs 56-65 written again, ``examples/plugin/mylab/net.py``) against the built-in
``controller.law = 'thesis'`` on ``delay-sine``, the same way (both run the loop of linear
walls; the variant computes both controllers per sample and selects one).

``--world teleop-wall``: the teleop world's plug-in wall and hand (``mylab.walls:spring_damper``
with teleop-pp's 10 kN/m, ``mylab.hands:grip``: the linear wall and the hand written again)
against the built-in ones on ``teleop-pp``. The built-in batch runs the loop of linear walls,
the plugged one the loop with the contact models (a plug-in law is not known to be linear), so
the ratio is what a user pays, the contact body included.

``--world bilateral-wall``: the same plug-ins in the ``bilateral`` world (Table 2.1, no delay;
``bilateral/plugins/bilateral_world.py``) against its built-in wall and hand on
``bilateral-free-contact`` (whose 5 kN/m, 20 N s/m wall is ``spring_damper``'s default), the
built-in ones a third time on that world's loop with the contact models.

``--world network-wall``: the same plug-in wall and hand in the network world, on
``delay-contact`` (its wall's and hand's coefficients copied into the plug-ins' sections), the
built-in on its loop of linear walls, the plugged on the loop with the contact models, and
the built-in a third time on that loop.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import bilateral

PLUGIN_DIR = Path(__file__).resolve().parents[1] / "examples" / "plugin"
REF = "mylab.laws:pd_plus"
TARGET = 0.9


# the network world's row: the preset, the field and the plug-in
NETWORK = ("delay-sine", "controller.law", "mylab.net:observer_pd")
# the teleop world's wall and hand: their fields and the plug-ins (the wall at teleop-pp's stiffness)
TELEOP_WALL = {"environment.model": "mylab.walls:spring_damper",
               "spring_damper.stiffness_n_per_m": 10000.0, "operator.model": "mylab.hands:grip"}
# the bilateral world's: bilateral-free-contact's wall and hand are the plug-ins' defaults
BILATERAL_WALL = {"environment.model": "mylab.walls:spring_damper", "operator.model": "mylab.hands:grip"}
# the network world's row of the plugged wall and hand: the preset with a wall in contact
NETWORK_WALL = "delay-contact"
# --world: (preset, plug-ins; None: the preset's own wall and hand coefficients copied)
WALLS = {"teleop-wall": ("teleop-pp", TELEOP_WALL),
         "bilateral-wall": ("bilateral-free-contact", BILATERAL_WALL),
         "network-wall": (NETWORK_WALL, None)}


def _plugged_wall_and_hand(sc) -> dict:
    """The plug-in wall and hand with ``sc``'s own wall and hand coefficients (the same bits)."""
    env, op = sc.environment, sc.operator
    return {"environment.model": "mylab.walls:spring_damper",
            "spring_damper.stiffness_n_per_m": env.stiffness_n_per_m,
            "spring_damper.damping_n_s_per_m": env.damping_n_s_per_m,
            "operator.model": "mylab.hands:grip", "grip.stiffness_n_per_m": op.hand_stiffness_n_per_m,
            "grip.damping_n_s_per_m": op.hand_damping_n_s_per_m}


def scenarios(duration_s: float, world: str = "teleop"):
    """``(built-in, plug-in)`` scenarios over ``duration_s``: ``teleop-pp`` and ``pd_plus``, or
    (``world = 'network'``) ``delay-sine`` and its plug-in controller."""
    if str(PLUGIN_DIR) not in sys.path:
        sys.path.insert(0, str(PLUGIN_DIR))
    preset, key, ref = NETWORK if world == "network" else ("teleop-pp", "controller.scheme", REF)
    preset, plugs = WALLS.get(world, (preset, {key: ref}))
    base = bilateral.load_scenario(preset).with_changes({"sim.duration_s": duration_s})
    return base, base.with_changes(_plugged_wall_and_hand(base) if plugs is None else plugs)


def measure(batch: int, duration_s: float, repeats: int, world: str = "teleop") -> dict[str, float]:
    """Steps per second (element-samples) of each, and whether the two agreed bit for bit.

    ``world = 'teleop-wall'`` (or ``'network-wall'``) adds ``builtin_contact_loop``: the built-in
    wall and hand on the loop *with* the contact models (the one a plug-in wall runs), in the
    same alternation, so that the ratio's share of the contact body is told from the plug-ins'
    own.
    """
    pair = dict(zip(("builtin", "plugin"), scenarios(duration_s, world), strict=True))
    n = int(round(duration_s / pair["builtin"].sim.period_s)) + 1
    runs = {key: (sc, False) for key, sc in pair.items()}
    if world in WALLS:
        runs["builtin_contact_loop"] = (pair["builtin"], True)
    warm = {k: _run(sc, batch, contact) for k, (sc, contact) in runs.items()}
    best = dict.fromkeys(runs, float("inf"))
    for _ in range(repeats):
        for key, (sc, contact) in runs.items():
            t0 = time.perf_counter()
            _run(sc, batch, contact)
            best[key] = min(best[key], time.perf_counter() - t0)
    rates = {key: batch * n / seconds for key, seconds in best.items()}
    rates["agree"] = bool(np.array_equal(warm["builtin"]["x_s"], warm["plugin"]["x_s"]))
    return rates


def _run(sc, batch: int, contact_loop: bool):
    """``simulate``; with ``contact_loop`` on the world's loop with the contact models."""
    if not contact_loop:
        return bilateral.simulate(sc, batch=batch, signals="x_s")
    import importlib

    world = importlib.import_module(f"bilateral.worlds.{sc.world}")
    chosen = world.loop_for
    world.loop_for = lambda scenarios: world.LOOP  # what a batch with a non-linear wall runs
    try:
        return bilateral.simulate(sc, batch=batch, signals="x_s")
    finally:
        world.loop_for = chosen


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--world", choices=("teleop", "network", *WALLS), default="teleop")
    args = ap.parse_args(argv)
    r = measure(args.batch, args.duration, args.repeats, args.world)
    ratio = r["plugin"] / r["builtin"]
    if args.world == "network":
        preset, builtin, ref = NETWORK[0], "controller.law = 'thesis'", NETWORK[2]
    elif args.world in WALLS:
        preset, builtin, ref = WALLS[args.world][0], "wall and hand", "spring_damper + grip"
    else:
        preset, builtin, ref = "teleop-pp", "pp", REF
    print(f"{preset} batched, B = {args.batch}, {args.duration:g} s, best of {args.repeats}")
    print(f"  built-in {builtin:<20} {r['builtin']:12.4g} steps/s")
    print(f"  plug-in {ref}  {r['plugin']:12.4g} steps/s   {ratio:.3f} of the built-in "
          f"({'PASS' if ratio >= TARGET else 'MISS'}: target >= {TARGET:g})")
    if "builtin_contact_loop" in r:
        print(f"  built-in on the contact loop     {r['builtin_contact_loop']:12.4g} steps/s   the plug-ins "
              f"{r['plugin'] / r['builtin_contact_loop']:.3f} of it")
    print(f"  trajectories bit for bit: {'yes' if r['agree'] else 'NO'}")
    return 0 if r["agree"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
