"""What ``bilateral rt identify`` does: excite one axis of a device, fit, print, write the snippet."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .identify import IdentifyAborted, excite, fit, format_result

EXIT_ABORTED = 4
# default excitation range: a fraction of a turn, a centimetre
DEFAULT_RANGE = {"rotary": 0.5, "linear": 0.01}


def identify(name: str, changes: dict, device_spec: str, axis: int = 0, role: str = "slave",
             current_a: float | None = None, range_: float | None = None, seconds: float = 3.0,
             load: float | None = None, out: Path | None = None) -> int:
    """Run the excitation (twice with ``load``: the second with the load attached), fit, report."""
    from ..realtime.command import build_config
    from .registry import open_backend
    from .spec import parse_device_spec, torque_constant

    config = build_config(name, changes, None)
    parsed = parse_device_spec(device_spec)
    if parsed is None:
        raise ConfigError("--device", f"{device_spec!r} is not a hardware device",
                          "dynamixel:PORT?..., can:CHANNEL?... or a device .toml")
    kind, params = parsed
    if not 0.5 <= seconds <= 600:
        raise ConfigError("--seconds", f"{seconds:g}", "[0.5, 600] s")
    range_ = DEFAULT_RANGE[params.axis_kind] if range_ is None else range_
    # beyond the simulator's runaway limit the range bounds nothing: the excitation would push
    # the axis one way for the whole run (inf, 1e9), and the fit has no swings to work on
    most = 2.0 * config.scenario.sim.runaway_position_m
    if not 0 < range_ <= most:
        raise ConfigError("--range", f"{range_:g}", f"> 0 and at most {most:g} (twice "
                          "sim.runaway_position_m; scenario units from the start position)")
    device = open_backend(device_spec, config, role)
    try:
        limit = float(device.max_current_a[axis]) if 0 <= axis < device.axes else 0.0
        current = 0.3 * limit if current_a is None else current_a
        k_nominal = torque_constant(params, config.scenario)
        print(f"identify: {kind} axis {axis} (id {device.ids[axis] if 0 <= axis < device.axes else '?'}),"
              f" ±{current:.3g} A, within ±{range_ / 2:g} of the start, {seconds:g} s", flush=True)
        # an emulator on a tick clock moves one period per command: no waiting for the clock
        realtime = not (kind == "can" and params.emulate and params.emulate_clock == "tick")
        try:
            first = excite(device, axis, current, range_, seconds, config.period_s, realtime)
            loaded = None
            if load is not None:
                print(f"identify: attach the known load ({load:g}) and press Enter", flush=True)
                sys.stdin.readline()
                loaded = excite(device, axis, current, range_, seconds, config.period_s, realtime)
            try:
                result = fit(first, k_nominal, loaded, load or 0.0)
            except (np.linalg.LinAlgError, ValueError) as err:
                raise IdentifyAborted(f"the recording does not determine the model ({err}): "
                                      "a larger --current or --range, or a longer --seconds"
                                      ) from None
        except IdentifyAborted as err:
            print(f"identify: aborted, torque off: {err}", file=sys.stderr)
            return EXIT_ABORTED
    finally:
        device.close()
    print(format_result(result, params.axis_kind))
    snippet = result.toml()
    path = Path(out) if out is not None else Path("bilateral-out") / f"identify-{config.scenario.name}.toml"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(snippet, encoding="utf-8")
    except OSError as err:
        raise ConfigError("--out", f"cannot write {str(path)!r}: {err.strerror}", "a writable file") from None
    print(snippet, end="")
    print(f"written: {path} (a scenario file's [estimators], or --set estimators.KEY=VALUE)")
    return 0
