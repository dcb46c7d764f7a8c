"""``--device`` resolution: the hardware backends, then ``sim`` and ``package.module:Class``."""

from __future__ import annotations

from ..errors import ConfigError


def open_backend(spec: str, config, role: str):
    """The n-axis backend named by ``spec`` (or None when ``spec`` names no hardware)."""
    from .spec import parse_device_spec, torque_constants

    parsed = parse_device_spec(spec)
    if parsed is None:
        return None
    kind, params = parsed
    _require(kind)
    from .device import check_device_axes

    check_device_axes(params, config.scenario, role)
    if config.scenario.estimators.velocity_source == "exact":
        raise ConfigError("estimators.velocity_source", "'exact' needs the simulator's true "
                          "velocity, which a real device does not give", "'pseudo_derivative'")
    if kind == "dynamixel":
        from .dynamixel import DynamixelDevice

        return DynamixelDevice(params, config, role)
    from .can_mit import CanMitDevice

    emulator = None
    if params.emulate:
        if params.interface != "virtual":
            raise ConfigError("device.emulate", "the emulator runs on python-can's virtual bus",
                              "interface=virtual")
        from .emulators.mit_can import MitEmulator
        from .emulators.plant import emulated_plants

        # one plant per axis, or the joints of one coupled arm (ids in joint order)
        plants = emulated_plants(config, role, params.emulate_clock, params.ids)
        k_t = dict(zip(params.ids, torque_constants(params, config.scenario, role), strict=True))
        emulator = MitEmulator(plants, params, k_t, params.channel, params.interface).start()
    return CanMitDevice(params, config, role, emulator)


def _require(kind: str) -> None:
    """One line, not a traceback, when the optional package of a backend is missing."""
    import importlib.util

    module, package = {"dynamixel": ("dynamixel_sdk", "dynamixel-sdk"),
                       "can": ("can", "python-can")}[kind]
    if importlib.util.find_spec(module) is None:
        raise ConfigError("device", f"the {kind} backend needs {package}",
                          "pip install 'bilateral[hardware]'")


def make_device(spec: str, config, role: str):
    """The side's device: a hardware backend (n axes, one per id) or, for ``sim`` and
    ``module:Class``, :func:`bilateral.realtime.device_spec.make_device`."""
    from ..realtime.device_spec import make_device as make_plain

    backend = open_backend(spec, config, role)
    return make_plain(spec, config, role) if backend is None else backend
