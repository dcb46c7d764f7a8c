"""Template of a third device driver for ``bilateral rt --device package.module:Class``.

Two drivers ship, as worked examples of what goes here: ``bilateral.hardware.dynamixel``
(Dynamixel servos, ``--device dynamixel:PORT?ids=...``) and ``bilateral.hardware.can_mit``
(CAN MIT-mode motors, ``--device can:CHANNEL?ids=...``), each with a protocol emulator
(docs/hardware.md). Copy this file into your own package, fill in the four marked methods for your
drive (EtherCAT, CAN, an FPGA, a serial amplifier...), and run, e.g.::

    bilateral rt slave my-scenario.toml --listen 0.0.0.0:9000 --key key.hex \\
        --device my_rig.driver:LinearMotorDriver

The loop calls, every tick and in this order: ``read(k)`` (encoder position in
metres and measured current in amperes, as close to the tick's start as the bus
allows), then ``write_current(i)`` with the saturated, ramped current. It calls
``enable()`` once before the first tick and ``disable()`` when the safe state
has ramped the current to zero, on a normal end, and on any exception (so a
crash of the loop leaves the drive off). Every call must return within a few
tens of microseconds and must not allocate: preallocate buffers in
``__init__``, open the bus there, and do blocking work (homing, parameter
upload) before the loop starts.

Safety that belongs in the drive, not here: the drive's own hardware watchdog
(cut the current if no command arrives for, e.g., 20-30 ms, as the dVRK's FPGA
and EtherCAT slaves do), its current limit, limit switches and the e-stop
circuit. The loop's watchdog and ramps are a second line of defence.

The class below is deliberately not runnable: each method raises until filled
in, so that a half-written driver cannot move a motor.
"""

from __future__ import annotations

from .devices import DeviceInterface


class LinearMotorDriverTemplate(DeviceInterface):
    """Skeleton of a driver for one linear motor with an incremental encoder.

    Parameters
    ----------
    config : RealtimeConfig
        The run's configuration; ``config.scenario.master`` / ``.slave`` hold
        the motor's drive limit (``max_force_n``), ``config.scenario.encoder``
        its resolution.
    role : {'master', 'slave'}
    """

    def __init__(self, config, role: str) -> None:
        sc = config.scenario
        motor = sc.master if role == "master" else sc.slave
        # the drive's limit in amperes; the loop's saturation uses the same number
        self.max_current_a = motor.max_force_n / sc.estimators.nominal_force_constant_n_per_a
        self.counts_per_m = 1.0 / sc.encoder.resolution_m if sc.encoder.resolution_m > 0 else 1.0
        raise NotImplementedError("fill in: open the bus, find the drive, home the axis")

    def enable(self) -> None:
        raise NotImplementedError("fill in: switch the drive's power stage on (current mode)")

    def disable(self) -> None:
        raise NotImplementedError("fill in: command 0 A and switch the power stage off; idempotent")

    def read(self, tick: int) -> tuple[float, float]:
        # position_m = encoder_counts / self.counts_per_m (with your sign convention: +x is
        # the master's push direction, the same on both sides); current_a = measured current
        raise NotImplementedError("fill in: latch and read the encoder and the current")

    def write_current(self, current_a: float) -> None:
        # clip again here: the drive must never see more than its limit, whatever the caller
        raise NotImplementedError("fill in: send the current command")
