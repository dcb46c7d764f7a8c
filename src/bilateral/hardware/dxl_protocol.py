"""Dynamixel Protocol 2.0, written from the ROBOTIS e-manual (not from the SDK): CRC, packets, table.

A packet is ``FF FF FD 00 | ID | LEN_L LEN_H | INST | PARAMS | CRC_L CRC_H`` with
``LEN`` counting INST, PARAMS and CRC; inside INST..PARAMS every ``FF FF FD``
is followed by a stuffed ``FD``. The CRC is CRC-16/BUYPASS (polynomial 0x8005,
initial value 0, no reflection) over everything before it. Status packets
(``INST = 0x55``) carry an error byte first: bit 7 is the *alert* (a hardware
error: read ``Hardware Error Status``), bits 0-6 a result code. The emulator
uses this module; the backend uses the official SDK, so the two are written
independently and meet on the wire.
"""

from __future__ import annotations

HEADER = b"\xff\xff\xfd\x00"
BROADCAST = 0xFE
PING, READ, WRITE, SYNC_READ, SYNC_WRITE, STATUS, REBOOT = 0x01, 0x02, 0x03, 0x82, 0x83, 0x55, 0x08
ERR_ALERT = 0x80
ERR_RESULT_FAIL, ERR_INSTRUCTION, ERR_CRC, ERR_DATA_RANGE, ERR_DATA_LENGTH, ERR_LIMIT, ERR_ACCESS = (
    1, 2, 3, 4, 5, 6, 7)

# control table of the X series (XM430-W350), address: (size, name)
MODEL_NUMBER, RETURN_DELAY, OPERATING_MODE, CURRENT_LIMIT = 0, 9, 11, 38
TORQUE_ENABLE, HARDWARE_ERROR, BUS_WATCHDOG, GOAL_CURRENT = 64, 70, 98, 102
BUS_WATCHDOG_UNIT_S = 0.02   # Bus Watchdog counts 20 ms; 0 off, 1-127 armed, 0xFF (-1) tripped
PRESENT_CURRENT, PRESENT_VELOCITY, PRESENT_POSITION, PRESENT_TEMPERATURE = 126, 128, 132, 146
EEPROM_END = 64              # addresses below are writable only with the torque off
MODE_CURRENT = 0             # Operating Mode: current control
XM430_W350 = 1020            # its model number
# Hardware Error Status bits
HWERR_INPUT_VOLTAGE, HWERR_OVERHEAT, HWERR_ENCODER, HWERR_ELECTRICAL, HWERR_OVERLOAD = (
    1 << 0, 1 << 2, 1 << 3, 1 << 4, 1 << 5)
# the block read every tick: present current (2), velocity (4), position (4)
SYNC_READ_ADDRESS, SYNC_READ_LENGTH = PRESENT_CURRENT, 10


def crc16(data: bytes, crc: int = 0) -> int:
    """CRC-16 of Protocol 2.0 (poly 0x8005, MSB first, init 0): ``crc16(b'123456789') == 0xFEE8``."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Insert ``FD`` after each ``FF FF FD`` of INST..PARAMS."""
    out = bytearray()
    run = 0
    for b in body:
        out.append(b)
        if b == 0xFF:
            run += 1
        elif b == 0xFD and run >= 2:
            out.append(0xFD)
            run = 0
        else:
            run = 0
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Remove the ``FD`` stuffed after each ``FF FF FD``."""
    out = bytearray()
    j = 0
    while j < len(body):
        b = body[j]
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF \
                and j + 1 < len(body) and body[j + 1] == 0xFD:
            j += 1  # skip the stuffed byte
        j += 1
    return bytes(out)


def packet(dxl_id: int, inst: int, params: bytes = b"") -> bytes:
    """A complete packet with stuffing and CRC."""
    body = stuff(bytes([inst]) + bytes(params))
    head = HEADER + bytes([dxl_id]) + (len(body) + 2).to_bytes(2, "little")
    crc = crc16(head + body)
    return head + body + crc.to_bytes(2, "little")


def status(dxl_id: int, error: int, data: bytes = b"", corrupt: bool = False) -> bytes:
    """A status packet; ``corrupt`` flips its CRC (what a noisy bus delivers)."""
    pkt = bytearray(packet(dxl_id, STATUS, bytes([error]) + bytes(data)))
    if corrupt:
        pkt[-1] ^= 0x5A
    return bytes(pkt)


class Parser:
    """Splits a byte stream into packets: ``feed(bytes)`` then ``packets()`` → (id, inst, params, ok).

    ``ok`` is False for a packet whose CRC fails (it is still consumed, as a servo
    drops it); bytes before a header are skipped.
    """

    def __init__(self) -> None:
        self.buf = bytearray()

    def feed(self, data: bytes) -> None:
        self.buf += data

    def packets(self):
        out = []
        buf = self.buf
        while True:
            start = buf.find(HEADER)
            if start < 0:
                del buf[:max(0, len(buf) - 3)]
                return out
            del buf[:start]
            if len(buf) < 7:
                return out
            length = buf[5] | (buf[6] << 8)
            if length < 3 or length > 1024:
                del buf[:1]
                continue
            total = 7 + length
            if len(buf) < total:
                return out
            raw = bytes(buf[:total])
            del buf[:total]
            ok = crc16(raw[:-2]) == int.from_bytes(raw[-2:], "little")
            body = unstuff(raw[7:-2])
            out.append((raw[4], body[0], body[1:], ok))
