"""Named safety causes of the hardware backends (the device side of ``realtime.side``'s causes).

A backend that meets one of these latches it, holds its last good reading,
commands zero current from then on and reports ``faulted``: the loop's
``device`` cause (``realtime.side.CAUSE_DEVICE``) trips on the same tick, and
its safe state disables the device, which switches the torque off through the
protocol. The summary and the one line to the user name
the device cause (``fault; device: servo_silent (id 2, tick 812)``).
"""

from __future__ import annotations

HW_NO_STATUS = 1 << 0        # a servo/motor did not answer within its timeout
HW_CORRUPT = 1 << 1          # a status packet or frame failed its CRC / was malformed
HW_OVERLOAD = 1 << 2         # Dynamixel hardware error: overload; MIT error: overload
HW_OVERHEAT = 1 << 3         # Dynamixel overheating; MIT MOS or rotor over-temperature
HW_ELECTRICAL = 1 << 4       # Dynamixel electrical shock / input voltage; MIT over/under-voltage,
                             # over-current
HW_ENCODER = 1 << 5          # Dynamixel motor encoder error
HW_BUS_OFF = 1 << 6          # CAN controller bus-off, or a send the bus refused
HW_ERROR_FRAME = 1 << 7      # a CAN error frame on the bus
HW_POSITION_JUMP = 1 << 8    # a position reading moved further than the axis can in the time
HW_HARDWARE_ERROR = 1 << 9   # another hardware error bit / motor error code
HW_DISABLED = 1 << 10        # the motor reports that it is not enabled (torque off, reset)
HW_PORT_LOST = 1 << 11       # the serial port or CAN interface vanished (unplugged, closed)

HW_CAUSE_NAMES = {
    HW_NO_STATUS: "no_status", HW_CORRUPT: "corrupt_status", HW_OVERLOAD: "overload",
    HW_OVERHEAT: "overheat", HW_ELECTRICAL: "electrical", HW_ENCODER: "encoder_error",
    HW_BUS_OFF: "bus_off", HW_ERROR_FRAME: "error_frame", HW_POSITION_JUMP: "position_jump",
    HW_HARDWARE_ERROR: "hardware_error", HW_DISABLED: "motor_disabled",
    HW_PORT_LOST: "port_lost",
}


def hw_cause_names(mask: int) -> list[str]:
    """The names of the causes set in ``mask``, in bit order."""
    return [name for bit, name in HW_CAUSE_NAMES.items() if mask & bit]
