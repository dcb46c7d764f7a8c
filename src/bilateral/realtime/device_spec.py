"""A side's device from its ``--device`` spec: the simulated device (of axes or of joints) or a
user's ``module:Class``.

Its own module because it picks between :mod:`.devices` and :mod:`.joint_device`, and the
device of joints is built on :class:`~.devices.DeviceInterface` (in ``devices`` it would make
an import circle).
"""

from __future__ import annotations

from ..errors import ConfigError
from .devices import DeviceInterface, SimulatedDevice


def make_device(spec: str, config, role: str) -> DeviceInterface:
    """``'sim'`` → :class:`SimulatedDevice` (a device of joints:
    :class:`~bilateral.realtime.joint_device.SimulatedJoints`); ``'package.module:Class'`` →
    ``Class(config, role)``."""
    if spec == "sim":
        from .worlds import world_sides

        if world_sides(config.scenario)[role].joints:  # a device of coupled joints (an arm)
            from .joint_device import SimulatedJoints

            return SimulatedJoints(config, role)
        return SimulatedDevice(config, role)
    module, sep, name = spec.partition(":")
    if not sep:
        raise ConfigError("device", f"{spec!r} is not 'sim' or 'module:Class'",
                          "sim, or package.module:Class of a DeviceInterface")
    import importlib

    try:
        cls = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as err:
        raise ConfigError("device", f"cannot load {spec!r}: {err}", "an importable module:Class") from None
    device = cls(config, role)
    if not isinstance(device, DeviceInterface):
        raise ConfigError("device", f"{spec!r} is not a DeviceInterface", "a DeviceInterface subclass")
    return device
