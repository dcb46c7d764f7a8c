"""The UDP packet format: versioned, fixed-size, authenticated with a keyed BLAKE2b MAC.

Layout (little-endian; :data:`PACKET_SIZE` = 110 bytes for every kind but DATA, and
for DATA of one axis; DATA of n axes: ``46 + 48 n + 16`` bytes)::

    offset size field
    0      4    magic        b"BLRT"
    4      1    version      VERSION (3)
    5      1    kind         DATA, HELLO, HELLO_ACK, START, START_ACK, REFUSE, ESTOP, BYE
    6      1    role         the sender: 1 master, 2 slave (authenticated: a reflected
                             packet carries the receiver's own role and is refused)
    7      1    axes         the sender's axis count n (1..16); DATA carries n axes and a
                             peer with another count is refused at the handshake
    8      2    flags        safe-state causes of the sender (0 = running), see side.CAUSE_*
    10     4    session      session id agreed in the handshake (both sides' nonces)
    14     8    seq          sequence number (DATA: the sender's tick index; control kinds:
                             a separate counter)
    22     8    t_send       sender's monotonic clock at sending, s
    30     8    t_echo       t_send of the newest peer packet that arrived (0: none), s
    38     8    t_hold       how long the sender held that echo: t_send - its arrival, s
    46     48 n payload      DATA: 6 float64 per axis, axis a at values 6a..6a+5 (the
                             world's send rows, see realtime/worlds.py; 48 bytes for
                             the other kinds):
                             HELLO/HELLO_ACK/REFUSE: config hash (32 B), period float64,
                             slave nonce uint64 (HELLO_ACK); START/START_ACK: start time
                             (master clock), clock offset, slave nonce, handshake round trip
    end-16 16   mac          BLAKE2b(key, digest_size=16) over every byte before it

Version 3 (n axes) differs from version 2 (one axis, byte 7 reserved) in byte 7
and the DATA length; a version-2 peer is refused as ``bad_version``.

Everything a receiver can be sent is classified by :meth:`Codec.check` without
raising: a packet is accepted only if its length, magic, version and MAC are
right and it comes from the other role; what is wrong is returned as a code
that the receiver counts.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import stat
import struct
from pathlib import Path

from ..errors import ConfigError

MAGIC = b"BLRT"
VERSION = 3
MAX_AXES = 16

DATA, HELLO, HELLO_ACK, START, START_ACK, REFUSE, ESTOP, BYE = range(1, 9)

ROLE_MASTER, ROLE_SLAVE = 1, 2
ROLES = {"master": ROLE_MASTER, "slave": ROLE_SLAVE}

HEADER = struct.Struct("<4sBBBBHIQddd")
# payload values per axis of a DATA packet (the worlds send at most 3 today; room for more)
N_VALUES = 6
VALUES = struct.Struct(f"<{N_VALUES}d")
HELLO_PAYLOAD = struct.Struct("<32sdQ")
START_PAYLOAD = struct.Struct("<ddQd16x")
MAC_SIZE = 16
BODY_SIZE = HEADER.size + VALUES.size
PACKET_SIZE = BODY_SIZE + MAC_SIZE

# results of Codec.check (0 = accepted)
OK, TRUNCATED, GARBAGE, BAD_VERSION, BAD_MAC, BAD_KIND, REFLECTED, BAD_ROLE, BAD_AXES = range(9)
CHECK_NAMES = ("ok", "truncated", "garbage", "bad_version", "bad_mac", "bad_kind", "reflected",
               "bad_role", "bad_axes")


def body_size(kind: int, axes: int) -> int:
    """Bytes before the MAC of a packet of ``kind`` from a sender with ``axes`` axes."""
    return HEADER.size + (8 * N_VALUES * axes if kind == DATA else VALUES.size)


def packet_size(kind: int, axes: int) -> int:
    """Length of a packet of ``kind`` from a sender with ``axes`` axes, bytes."""
    return body_size(kind, axes) + MAC_SIZE

# 32 bytes = 256 bits: a brute-force search is out of reach; BLAKE2b takes up to 64
MIN_KEY_BYTES = 32
MAX_KEY_BYTES = 64


def load_key(path: str | Path) -> bytes:
    """Read a shared key file: hex text, as written by ``bilateral rt keygen``.

    Raises :class:`ConfigError` (key ``--key``) for a missing file, a file readable
    by group or others (as ssh refuses a private key), text that is not hex, or a
    key shorter than 32 or longer than 64 bytes. Raw bytes and pass phrases are
    refused: ``password12345678`` is 16 guessable bytes, not a key.
    """
    path = Path(path)
    name = str(path)
    try:
        mode = path.stat().st_mode
        raw = path.read_bytes()
    except OSError as err:
        raise ConfigError("--key", f"cannot read key file {name!r}: {err.strerror}",
                          "a readable file written by 'bilateral rt keygen FILE'") from None
    if os.name == "posix" and mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError("--key", f"{name!r} is accessible by group or others "
                          f"(mode {stat.S_IMODE(mode):04o})", f"owner only: chmod 600 {name}")
    try:
        text = raw.decode("ascii").strip()
        key = bytes.fromhex(text)
    except (UnicodeDecodeError, ValueError):
        raise ConfigError("--key", f"{name!r} is not hex text", "64 to 128 hex digits, as "
                          "written by 'bilateral rt keygen FILE'") from None
    if not MIN_KEY_BYTES <= len(key) <= MAX_KEY_BYTES:
        raise ConfigError("--key", f"{len(key)} bytes in {name!r}",
                          f"{MIN_KEY_BYTES} to {MAX_KEY_BYTES} bytes ({2 * MIN_KEY_BYTES} to "
                          f"{2 * MAX_KEY_BYTES} hex digits)")
    return key


class Codec:
    """Encode into and check packets in preallocated buffers, with one shared key.

    Parameters
    ----------
    key : bytes
        Shared secret, 32 to 64 bytes.
    role : {'master', 'slave'}
        This side: packets are stamped with it, and only packets stamped with the
        other role are accepted (a packet of its own role was reflected back).
    axes : int
        This side's axis count (1..16): stamped into every packet; DATA carries
        ``N_VALUES`` values per axis and is accepted only from a peer with as many.

    Notes
    -----
    The MAC is keyed BLAKE2b truncated to 16 bytes (about 1 µs for a 100-byte
    packet) over the whole packet before the MAC, compared in constant time.
    Replay protection (sequence window, timestamp window, session id) is the
    receiver's job (:mod:`bilateral.realtime.link`): the MAC makes those fields
    unforgeable.
    """

    def __init__(self, key: bytes, role: str, axes: int = 1) -> None:
        if not MIN_KEY_BYTES <= len(key) <= MAX_KEY_BYTES:
            raise ConfigError("key", f"{len(key)} bytes", f"{MIN_KEY_BYTES} to {MAX_KEY_BYTES} bytes")
        if role not in ROLES:
            raise ConfigError("role", repr(role), "master, slave")
        if not 1 <= int(axes) <= MAX_AXES:
            raise ConfigError("sim.axes", str(axes), f"1 to {MAX_AXES}")
        self.axes = int(axes)
        self.n_values = N_VALUES * self.axes
        self.data_size = packet_size(DATA, self.axes)
        self._data_values = struct.Struct(f"<{self.n_values}d")
        self.role = ROLES[role]
        self.peer_role = ROLE_SLAVE if self.role == ROLE_MASTER else ROLE_MASTER
        self._key = bytes(key)
        self._prototype = hashlib.blake2b(key=self._key, digest_size=MAC_SIZE)

    def _mac(self, body) -> bytes:
        h = self._prototype.copy()
        h.update(body)
        return h.digest()

    def seal(self, buf: bytearray) -> int:
        """Write the MAC of the packet's body after it; returns the packet's length.

        The body's length follows from the packet's kind and axes bytes.
        """
        end = body_size(buf[5], buf[7])
        view = memoryview(buf)
        view[end:end + MAC_SIZE] = self._mac(view[:end])
        return end + MAC_SIZE

    def encode_values(self, buf: bytearray, kind: int, flags: int, session: int, seq: int,
                      t_send: float, t_echo: float, values, t_hold: float = 0.0) -> int:
        """Fill ``buf`` with a packet carrying float64 values; returns its length.

        DATA carries ``n_values`` (= 6 per axis: :attr:`data_size` bytes, ``buf``
        at least that long), the other kinds 6.
        """
        HEADER.pack_into(buf, 0, MAGIC, VERSION, kind, self.role, self.axes, flags, session, seq,
                         t_send, t_echo, t_hold)
        (self._data_values if kind == DATA else VALUES).pack_into(buf, HEADER.size, *values)
        return self.seal(buf)

    def encode_hello(self, buf: bytearray, kind: int, session: int, seq: int, t_send: float,
                     t_echo: float, config_hash: bytes, period_s: float, nonce: int = 0) -> None:
        """A HELLO, HELLO_ACK or REFUSE packet: configuration hash, period, the slave's nonce."""
        HEADER.pack_into(buf, 0, MAGIC, VERSION, kind, self.role, self.axes, 0, session, seq,
                         t_send, t_echo, 0.0)
        HELLO_PAYLOAD.pack_into(buf, HEADER.size, config_hash, period_s, nonce)
        self.seal(buf)

    def encode_start(self, buf: bytearray, kind: int, session: int, seq: int, t_send: float,
                     t_echo: float, start_time_s: float, offset_s: float, nonce: int = 0,
                     rtt_s: float = 0.0) -> None:
        """A START or START_ACK packet: start time (master clock), clock offset, the slave's
        nonce echoed, the handshake's round trip (the offset's error is below half of it)."""
        HEADER.pack_into(buf, 0, MAGIC, VERSION, kind, self.role, self.axes, 0, session, seq,
                         t_send, t_echo, 0.0)
        START_PAYLOAD.pack_into(buf, HEADER.size, start_time_s, offset_s, nonce, rtt_s)
        self.seal(buf)

    def check(self, buf, n: int) -> int:
        """Classify the ``n`` bytes received in ``buf``: :data:`OK` or the reason to drop them."""
        if n < 6:
            return TRUNCATED
        view = memoryview(buf)
        if view[0:4] != MAGIC:
            return GARBAGE
        if buf[4] != VERSION:
            return BAD_VERSION
        if n < 8 or not 1 <= buf[7] <= MAX_AXES:
            return TRUNCATED
        end = body_size(buf[5], buf[7])
        if n != end + MAC_SIZE:
            return TRUNCATED
        if not hmac.compare_digest(self._mac(view[:end]), view[end:n]):
            return BAD_MAC
        if not DATA <= buf[5] <= BYE:
            return BAD_KIND
        if buf[6] != self.peer_role:
            return REFLECTED if buf[6] == self.role else BAD_ROLE
        if buf[5] == DATA and buf[7] != self.axes:
            return BAD_AXES
        return OK

    def looks_like(self, buf, n: int) -> bool:
        """Right size, magic and version: a packet of this protocol, authentic or not."""
        return (8 <= n and bytes(buf[0:4]) == MAGIC and buf[4] == VERSION
                and 1 <= buf[7] <= MAX_AXES and n == packet_size(buf[5], buf[7]))


def header(buf) -> tuple[int, int, int, int, float, float]:
    """``(kind, flags, session, seq, t_send, t_echo)`` of a checked packet."""
    _, _, kind, _role, _axes, flags, session, seq, t_send, t_echo, _hold = HEADER.unpack_from(buf, 0)
    return kind, flags, session, seq, t_send, t_echo


def axes(buf) -> int:
    """The sender's axis count (byte 7) of a checked packet."""
    return buf[7]


def hold(buf) -> float:
    """``t_hold``: how long the sender held the echoed timestamp before sending, s."""
    return HEADER.unpack_from(buf, 0)[10]


def values(buf) -> tuple[float, ...]:
    """The payload values of a checked DATA packet: 6 per axis of its sender."""
    return struct.unpack_from(f"<{N_VALUES * buf[7]}d", buf, HEADER.size)


def hello_payload(buf) -> tuple[bytes, float, int]:
    """``(config_hash, period_s, nonce)`` of a checked HELLO, HELLO_ACK or REFUSE packet."""
    return HELLO_PAYLOAD.unpack_from(buf, HEADER.size)


def start_payload(buf) -> tuple[float, float, int, float]:
    """``(start_time_s, offset_s, nonce, rtt_s)`` of a checked START or START_ACK packet."""
    return START_PAYLOAD.unpack_from(buf, HEADER.size)
