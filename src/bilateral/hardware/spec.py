"""Device specifications: ``dynamixel:PORT?ids=1,2&baud=4000000``, ``can:CHANNEL?...`` or a TOML file.

The query keys (or the keys of a TOML file's ``[device]`` table, with ``kind``
and ``port``/``channel``) are the fields of :class:`DynamixelParams` and
:class:`CanParams`; a wrong key or value is one :class:`~bilateral.errors.ConfigError`
line naming ``device.KEY`` and what is allowed. The device settings are local
to one side (a Dynamixel master may teleoperate a CAN slave), so they are not
part of the configuration hash that the two sides compare.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import parse_qsl

from ..errors import ConfigError
from ..parameters import Params, param

AXIS_KINDS = ("linear", "rotary")
KINDS = ("dynamixel", "can")


@dataclass(frozen=True)
class AxisParams(Params):
    """How the device's counts and amperes map onto the scenario's units (shared by all backends).

    The kernels are unit-agnostic: on a ``rotary`` axis the scenario's positions
    are read as rad, velocities rad/s, forces N·m, ``mass_kg`` as kg·m² and
    ``force_constant_n_per_a`` as N·m/A (the ``rotary-*`` presets say so).
    """

    axis_kind: str = param("rotary", choices=AXIS_KINDS,
                           doc="'rotary': positions in rad (counts_per_rev, gear_ratio); "
                               "'linear': in m (metres_per_count)")
    counts_per_rev: int = param(4096, lo=1, hi=2**31 - 1, unit="counts/rev",
                                doc="encoder counts per motor revolution (rotary)",
                                source="Dynamixel X series: 4096")
    gear_ratio: float = param(1.0, lo=0.0, lo_open=True, hi=1e6, unit="1",
                              doc="output revolutions are motor revolutions / gear_ratio (the "
                                  "servo's own gear is inside its encoder count: 1)")
    metres_per_count: float = param(0.0, lo=0.0, hi=1.0, unit="m/count",
                                    doc="linear axis: metres per count (0: the scenario's "
                                        "encoder.resolution_m)")
    max_speed: float = param(50.0, lo=0.0, lo_open=True, hi=1e6, unit="rad/s or m/s",
                             doc="a reading further from the last one than max_speed x elapsed "
                                 "time + 2 counts is a position_jump",
                             source="assumption: above any speed the plant reaches")
    torque_constant: float = param(0.0, lo=0.0, hi=1e4, unit="N·m/A or N/A",
                                   doc="the drive's constant turning current into torque/force "
                                       "(0: the scenario's nominal_force_constant_n_per_a)")


@dataclass(frozen=True)
class DynamixelParams(AxisParams):
    """A chain of Dynamixel X servos (Protocol 2.0) in current-control mode on one serial port."""

    port: str = param("", doc="serial port of the U2D2 / USB-RS485 adapter")
    ids: tuple = param((1,), doc="servo ids, one axis each, in axis order")
    baud: int = param(4_000_000, lo=9600, hi=4_500_000, unit="bit/s",
                      doc="bus baud rate (set in each servo beforehand)")
    latency_timer_ms: float = param(1.0, lo=0.0, hi=255.0, unit="ms",
                                    doc="USB adapter latency timer: a status packet is given up "
                                        "after the bytes' time + 2 x this + 0.5 ms",
                                    source="FTDI default 16 ms; set 1 ms (docs/hardware.md)")
    turnaround_us: float = param(125.0, lo=0.0, hi=1e5, unit="µs",
                                 doc="USB round trip per transaction, in the achievable-rate "
                                     "estimate", source="assumption: one USB 2.0 microframe")
    return_delay_us: float = param(0.0, lo=0.0, hi=508.0, unit="µs",
                                   doc="Return Delay Time written to each servo (2 µs units)",
                                   source="factory 250 µs; 0 for control")
    current_unit_a: float = param(2.69e-3, lo=0.0, lo_open=True, hi=1.0, unit="A",
                                  doc="goal/present current LSB", source="XM430 e-manual: 2.69 mA")
    velocity_unit_rev_min: float = param(0.229, lo=0.0, lo_open=True, hi=100.0, unit="rev/min",
                                         doc="present velocity LSB", source="X series: 0.229 rpm")
    bus_watchdog_ms: float = param(
        -1.0, lo=-1.0, hi=2540.0, unit="ms",
        doc="the servo's own Bus Watchdog (address 98, 20 ms units), armed at the loop's first "
            "tick: a servo that hears nothing for this long stops itself (a killed process). "
            "-1: the side's stall limit, min(realtime.stall_timeout_s, watchdog_timeout_s); "
            "0: off",
        source="X-series e-manual, Bus Watchdog (98); issue 28: kill -9 left a servo powered")


@dataclass(frozen=True)
class CanParams(AxisParams):
    """MIT-mode motors on one CAN bus (python-can), torque-commanded (kp = kd = 0)."""

    channel: str = param("", doc="CAN channel (can0, or any name on interface 'virtual')")
    interface: str = param("socketcan", choices=("socketcan", "virtual", "slcan", "pcan", "kvaser"),
                           doc="python-can interface")
    ids: tuple = param((1,), doc="motor CAN ids, one axis each, in axis order")
    host_id: int = param(0, lo=0, hi=0x7FF, doc="arbitration id the motors answer on")
    bitrate: int = param(1_000_000, lo=10_000, hi=1_000_000, unit="bit/s", doc="bus bit rate")
    frame_timeout_ms: float = param(2.0, lo=0.01, hi=1000.0, unit="ms",
                                    doc="a motor's feedback frame must arrive this long after its "
                                        "command", source="assumption: 8 frames at 1 Mbit/s "
                                        "plus the motor's reply latency, with margin")
    p_max: float = param(12.5, lo=0.0, lo_open=True, hi=1e4, unit="rad or m",
                         doc="position field range [-p_max, p_max]", source="MIT mini cheetah")
    v_max: float = param(45.0, lo=0.0, lo_open=True, hi=1e4, unit="rad/s or m/s",
                         doc="velocity field range")
    t_max: float = param(18.0, lo=0.0, lo_open=True, hi=1e4, unit="N·m or N",
                         doc="torque field range")
    kp_max: float = param(500.0, lo=0.0, lo_open=True, hi=1e5, doc="kp field range [0, kp_max]")
    kd_max: float = param(5.0, lo=0.0, lo_open=True, hi=1e5, doc="kd field range [0, kd_max]")
    zero_at_start: bool = param(False, doc="send 'set zero' at start: the motors' present "
                                           "positions become 0 (the axes' home)")
    emulate: bool = param(False, doc="start an MIT-mode emulator of the scenario's plant on "
                                     "this (virtual) channel in this process")
    emulate_clock: str = param("wall", choices=("wall", "tick"),
                               doc="emulated plant: 'wall' moves in real time; 'tick' one period "
                                   "per command frame, as fast as they come (identify runs "
                                   "without waiting)")


PARAMS = {"dynamixel": DynamixelParams, "can": CanParams}


def _coerce(cls, key: str, text):
    """A query string value → the field's type (TOML values pass as they are)."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    if key not in fields:
        raise ConfigError(f"device.{key}", "unknown key", "one of " + ", ".join(sorted(fields)))
    default = fields[key].default
    if not isinstance(text, str):
        if isinstance(default, tuple):
            text = tuple(text) if isinstance(text, list | tuple) else (text,)
        return text
    try:
        if isinstance(default, bool):
            if text.lower() not in ("1", "0", "true", "false", "yes", "no"):
                raise ValueError(text)
            return text.lower() in ("1", "true", "yes")
        if isinstance(default, tuple):
            return tuple(int(v) for v in text.split(",") if v.strip())
        if isinstance(default, int):
            return int(text)
        if isinstance(default, float):
            return float(text)
    except ValueError:
        raise ConfigError(f"device.{key}", f"{text!r} is not a {type(default).__name__}"
                          + (" list" if isinstance(default, tuple) else ""),
                          "e.g. ids=1,2" if isinstance(default, tuple) else "a number") from None
    return text


def _build(kind: str, values: dict):
    cls = PARAMS[kind]
    out = {key: _coerce(cls, key, v) for key, v in values.items()}
    try:
        obj = cls(**out)
    except ConfigError as err:
        raise ConfigError(f"device.{err.key}", err.message, err.allowed) from None
    except TypeError as err:
        raise ConfigError("device", str(err), "the keys of docs/hardware.md") from None
    if any(float(i) != int(i) for i in obj.ids):
        raise ConfigError("device.ids", f"{obj.ids!r}: not integers", "e.g. ids=1,2")
    object.__setattr__(obj, "ids", tuple(int(i) for i in obj.ids))
    ids = obj.ids
    id_max = 252 if kind == "dynamixel" else 0x7FF
    if not ids or len(set(ids)) != len(ids) or any(not (0 <= i <= id_max) for i in ids):
        raise ConfigError("device.ids", f"{ids!r}: need distinct ids", f"integers 0..{id_max}")
    target = obj.port if kind == "dynamixel" else obj.channel
    if not target:
        raise ConfigError("device." + ("port" if kind == "dynamixel" else "channel"), "empty",
                          "dynamixel:PORT?... or can:CHANNEL?...")
    return obj


def parse_device_spec(spec: str):
    """``(kind, params)`` for a hardware spec, or None when ``spec`` names no hardware backend."""
    kind, sep, rest = spec.partition(":")
    if sep and kind in KINDS:
        target, _, query = rest.partition("?")
        values = dict(parse_qsl(query, keep_blank_values=True, strict_parsing=False))
        values["port" if kind == "dynamixel" else "channel"] = target
        return kind, _build(kind, values)
    if spec.endswith(".toml") and not sep:
        path = Path(spec)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except (OSError, tomllib.TOMLDecodeError) as err:
            raise ConfigError("device", f"cannot read {spec!r}: {err}", "a device TOML file") from None
        table = dict(data.get("device", {}))
        kind = table.pop("kind", None)
        if kind not in KINDS:
            raise ConfigError("device.kind", f"{kind!r}", "one of " + ", ".join(KINDS))
        return kind, _build(kind, table)
    return None


def _shared(scenario, section: str, name: str, device_key: str) -> float:
    """A scenario value the device uses for all of its axes (one count size, one constant).

    A per-axis list of equal numbers is that number; differing ones are refused in one
    line (the device key gives each device its own value instead).
    """
    value = getattr(getattr(scenario, section), name)
    if isinstance(value, tuple):
        if len(set(value)) != 1:
            raise ConfigError(f"device.{device_key}", f"0 takes the scenario's {section}.{name}, "
                              f"which differs between the axes {list(value)}",
                              f"device.{device_key} > 0, or one {section}.{name} for all axes")
        value = value[0]
    return float(value)


def count_size(params: AxisParams, scenario) -> float:
    """Scenario units (rad or m) per encoder count."""
    if params.axis_kind == "rotary":
        return 2.0 * math.pi / (params.counts_per_rev * params.gear_ratio)
    return (params.metres_per_count
            or _shared(scenario, "encoder", "resolution_m", "metres_per_count") or 1e-6)


def torque_constant(params: AxisParams, scenario) -> float:
    """The drive's current → torque/force constant used to convert the loop's amperes."""
    return params.torque_constant or _shared(scenario, "estimators",
                                             "nominal_force_constant_n_per_a", "torque_constant")


def torque_constants(params: AxisParams, scenario, role: str):
    """Each axis's current → torque constant, ``(axes,)``: the device's ``torque_constant``, an
    arm's joint ``N_j K_t,j`` (the motor behind its gear, :attr:`ArmParams.joint_torque_constants`),
    else :func:`torque_constant` for every axis."""
    import numpy as np

    from .device import joint_arm

    n = len(tuple(params.ids))
    arm = joint_arm(scenario, role)
    if params.torque_constant or arm is None:
        return np.full(n, torque_constant(params, scenario))
    return np.array(arm.joint_torque_constants, dtype=float)
