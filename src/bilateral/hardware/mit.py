"""The MIT-mode CAN frame protocol of quasi-direct-drive motors (mini cheetah, CubeMars AK, Damiao).

Command (8 bytes, to the motor's id): position 16 bits, velocity 12, kp 12, kd
12, torque 12, each a fixed-point field mapping ``[lo, hi]`` onto
``0 .. 2^bits - 1``::

    p[15:8] p[7:0] v[11:4] v[3:0]|kp[11:8] kp[7:0] kd[11:4] kd[3:0]|t[11:8] t[7:0]

The motor applies ``t + kp (p - x) + kd (v - x')``; with kp = kd = 0 it is a
torque command. Special frames ``FF x7`` then ``FC`` (enable), ``FD`` (disable),
``FE`` (set the present position to zero). Every frame is answered by a
feedback frame to the host's id (Damiao layout)::

    state[3:0]|id[3:0] p[15:8] p[7:0] v[11:4] v[3:0]|t[11:8] t[7:0] T_mos T_rotor

``state``: 0 disabled, 1 enabled, 8 over-voltage, 9 under-voltage,
0xA over-current, 0xB MOS over-temperature, 0xC rotor over-temperature,
0xD lost communication, 0xE overload. Fields are rounded to the nearest code
(the mini cheetah firmware truncates; rounding halves the worst-case error to
half a code: :func:`lsb`).
"""

from __future__ import annotations

ENABLE = bytes([0xFF] * 7 + [0xFC])
DISABLE = bytes([0xFF] * 7 + [0xFD])
SET_ZERO = bytes([0xFF] * 7 + [0xFE])
SPECIAL = (ENABLE, DISABLE, SET_ZERO)
(STATE_DISABLED, STATE_ENABLED, STATE_OVERVOLTAGE, STATE_UNDERVOLTAGE, STATE_OVERCURRENT,
 STATE_MOS_OVERTEMP, STATE_ROTOR_OVERTEMP, STATE_LOST_COMM, STATE_OVERLOAD) = (
    0, 1, 8, 9, 0xA, 0xB, 0xC, 0xD, 0xE)


def lsb(lo: float, hi: float, bits: int) -> float:
    """One code of a field: ``(hi - lo) / (2^bits - 1)``."""
    return (hi - lo) / ((1 << bits) - 1)


def to_code(x: float, lo: float, hi: float, bits: int) -> int:
    """``x`` clamped to ``[lo, hi]`` and rounded to the nearest of the ``2^bits`` codes."""
    top = (1 << bits) - 1
    x = lo if x < lo else (hi if x > hi else x)
    return min(top, max(0, int((x - lo) / (hi - lo) * top + 0.5)))


def from_code(code: int, lo: float, hi: float, bits: int) -> float:
    return lo + code * (hi - lo) / ((1 << bits) - 1)


def pack_command(p: float, v: float, kp: float, kd: float, t: float, lim) -> bytes:
    """A command frame; ``lim`` has ``p_max, v_max, kp_max, kd_max, t_max``."""
    pc = to_code(p, -lim.p_max, lim.p_max, 16)
    vc = to_code(v, -lim.v_max, lim.v_max, 12)
    kpc = to_code(kp, 0.0, lim.kp_max, 12)
    kdc = to_code(kd, 0.0, lim.kd_max, 12)
    tc = to_code(t, -lim.t_max, lim.t_max, 12)
    return bytes([pc >> 8, pc & 0xFF, vc >> 4, ((vc & 0xF) << 4) | (kpc >> 8), kpc & 0xFF,
                  kdc >> 4, ((kdc & 0xF) << 4) | (tc >> 8), tc & 0xFF])


def unpack_command(d: bytes, lim) -> tuple[float, float, float, float, float]:
    pc = (d[0] << 8) | d[1]
    vc = (d[2] << 4) | (d[3] >> 4)
    kpc = ((d[3] & 0xF) << 8) | d[4]
    kdc = (d[5] << 4) | (d[6] >> 4)
    tc = ((d[6] & 0xF) << 8) | d[7]
    return (from_code(pc, -lim.p_max, lim.p_max, 16), from_code(vc, -lim.v_max, lim.v_max, 12),
            from_code(kpc, 0.0, lim.kp_max, 12), from_code(kdc, 0.0, lim.kd_max, 12),
            from_code(tc, -lim.t_max, lim.t_max, 12))


def pack_feedback(motor_id: int, state: int, p: float, v: float, t: float, lim,
                  t_mos: int = 30, t_rotor: int = 30) -> bytes:
    pc = to_code(p, -lim.p_max, lim.p_max, 16)
    vc = to_code(v, -lim.v_max, lim.v_max, 12)
    tc = to_code(t, -lim.t_max, lim.t_max, 12)
    return bytes([((state & 0xF) << 4) | (motor_id & 0xF), pc >> 8, pc & 0xFF, vc >> 4,
                  ((vc & 0xF) << 4) | (tc >> 8), tc & 0xFF, t_mos & 0xFF, t_rotor & 0xFF])


def unpack_feedback(d: bytes, lim) -> tuple[int, int, float, float, float]:
    """``(motor_id, state, position, velocity, torque)`` of a feedback frame."""
    pc = (d[1] << 8) | d[2]
    vc = (d[3] << 4) | (d[4] >> 4)
    tc = ((d[4] & 0xF) << 8) | d[5]
    return (d[0] & 0xF, d[0] >> 4, from_code(pc, -lim.p_max, lim.p_max, 16),
            from_code(vc, -lim.v_max, lim.v_max, 12), from_code(tc, -lim.t_max, lim.t_max, 12))
