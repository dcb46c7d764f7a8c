"""Template of a third device driver for ``bilateral rt --device package.module:Class``.

Two drivers ship, as worked examples of what goes here: ``bilateral.hardware.dynamixel``
(Dynamixel servos, ``--device dynamixel:PORT?ids=...``) and ``bilateral.hardware.can_mit``
(CAN MIT-mode motors, ``--device can:CHANNEL?ids=...``), each with a protocol emulator
(docs/hardware.md). Copy this file into your own package, fill in the four marked methods for
your drives (EtherCAT, CAN, an FPGA, a serial amplifier...), and run, e.g.::

    bilateral rt slave my-scenario.toml --listen 0.0.0.0:9000 --key key.hex \\
        --device my_rig.driver:LinearMotorDriver

A device has ``axes`` axes, one motor each: the scenario's ``sim.axes`` (a
Cartesian set-up; the loop refuses a device with another count). Every array is
of shape ``(axes,)``. The loop calls, every tick and in this order: ``read(k)``
(encoder positions in metres and measured currents in amperes, as close to the
tick's start as the bus allows: two arrays the driver owns, preallocated, valid
until the next ``read``), then ``write_current(i)`` with the saturated, ramped
currents (an array of the loop's; copy what you need). ``truth()`` need not be
written: a real device does not know its true state (NaN). It calls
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

import numpy as np

from .devices import DeviceInterface


class LinearMotorDriverTemplate(DeviceInterface):
    """Skeleton of a driver for ``sim.axes`` linear motors with incremental encoders.

    Parameters
    ----------
    config : RealtimeConfig
        The run's configuration; ``config.scenario.axis_scenarios()[a]`` is axis
        ``a``'s one-axis scenario: its ``.master`` / ``.slave`` hold the motor's
        drive limit (``max_force_n``), its ``.encoder`` the resolution.
    role : {'master', 'slave'}
    """

    def __init__(self, config, role: str) -> None:
        axes = config.scenario.axis_scenarios()
        self.axes = len(axes)
        motors = [a.master if role == "master" else a.slave for a in axes]
        # each drive's limit in amperes; the loop's saturation uses the same numbers
        self.max_current_a = np.array([m.max_force_n / a.estimators.nominal_force_constant_n_per_a
                                       for m, a in zip(motors, axes, strict=True)])
        self.counts_per_m = np.array([1.0 / a.encoder.resolution_m if a.encoder.resolution_m > 0
                                      else 1.0 for a in axes])
        # what read() returns: preallocated once, filled in place every tick
        self.position_m = np.zeros(self.axes)
        self.current_a = np.zeros(self.axes)
        raise NotImplementedError("fill in: open the bus, find the drives, home the axes")

    def enable(self) -> None:
        raise NotImplementedError("fill in: switch the drive's power stage on (current mode)")

    def disable(self) -> None:
        raise NotImplementedError("fill in: command 0 A and switch the power stage off; idempotent")

    def read(self, tick: int) -> tuple[np.ndarray, np.ndarray]:
        # self.position_m[a] = encoder_counts[a] / self.counts_per_m[a] (with your sign
        # convention: +x is the master's push direction, the same on both sides);
        # self.current_a[a] = measured current; then return (self.position_m, self.current_a)
        raise NotImplementedError("fill in: latch and read the encoders and the currents")

    def write_current(self, current_a: np.ndarray) -> None:
        # clip again here: a drive must never see more than its limit, whatever the caller
        # (np.clip(current_a, -self.max_current_a, self.max_current_a, out=your_buffer))
        raise NotImplementedError("fill in: send the current commands")
