"""The UDP packet format: versioned, fixed-size, authenticated with a keyed BLAKE2b MAC.

Layout (little-endian, :data:`PACKET_SIZE` = 110 bytes)::

    offset size field
    0      4    magic        b"BLRT"
    4      1    version      VERSION (2)
    5      1    kind         DATA, HELLO, HELLO_ACK, START, START_ACK, REFUSE, ESTOP, BYE
    6      1    role         the sender: 1 master, 2 slave (authenticated: a reflected
                             packet carries the receiver's own role and is refused)
    7      1    reserved     0
    8      2    flags        safe-state causes of the sender (0 = running), see side.CAUSE_*
    10     4    session      session id agreed in the handshake (both sides' nonces)
    14     8    seq          sequence number (DATA: the sender's tick index; control kinds:
                             a separate counter)
    22     8    t_send       sender's monotonic clock at sending, s
    30     8    t_echo       t_send of the newest peer packet that arrived (0: none), s
    38     8    t_hold       how long the sender held that echo: t_send - its arrival, s
    46     48   payload      DATA: 6 float64 (controller-defined, see controllers.py);
                             HELLO/HELLO_ACK/REFUSE: config hash (32 B), period float64,
                             slave nonce uint64 (HELLO_ACK); START/START_ACK: start time
                             (master clock), clock offset, slave nonce, handshake round trip
    94     16   mac          BLAKE2b(key, digest_size=16) over bytes 0..93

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
VERSION = 2

DATA, HELLO, HELLO_ACK, START, START_ACK, REFUSE, ESTOP, BYE = range(1, 9)

ROLE_MASTER, ROLE_SLAVE = 1, 2
ROLES = {"master": ROLE_MASTER, "slave": ROLE_SLAVE}

HEADER = struct.Struct("<4sBBBxHIQddd")
N_VALUES = 6
VALUES = struct.Struct(f"<{N_VALUES}d")
HELLO_PAYLOAD = struct.Struct("<32sdQ")
START_PAYLOAD = struct.Struct("<ddQd16x")
MAC_SIZE = 16
BODY_SIZE = HEADER.size + VALUES.size
PACKET_SIZE = BODY_SIZE + MAC_SIZE

# results of Codec.check (0 = accepted)
OK, TRUNCATED, GARBAGE, BAD_VERSION, BAD_MAC, BAD_KIND, REFLECTED, BAD_ROLE = range(8)
CHECK_NAMES = ("ok", "truncated", "garbage", "bad_version", "bad_mac", "bad_kind", "reflected",
               "bad_role")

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

    Notes
    -----
    The MAC is keyed BLAKE2b truncated to 16 bytes (about 1 µs for a 100-byte
    packet) over the whole packet before the MAC, compared in constant time.
    Replay protection (sequence window, timestamp window, session id) is the
    receiver's job (:mod:`bilateral.realtime.link`): the MAC makes those fields
    unforgeable.
    """

    def __init__(self, key: bytes, role: str) -> None:
        if not MIN_KEY_BYTES <= len(key) <= MAX_KEY_BYTES:
            raise ConfigError("key", f"{len(key)} bytes", f"{MIN_KEY_BYTES} to {MAX_KEY_BYTES} bytes")
        if role not in ROLES:
            raise ConfigError("role", repr(role), "master, slave")
        self.role = ROLES[role]
        self.peer_role = ROLE_SLAVE if self.role == ROLE_MASTER else ROLE_MASTER
        self._key = bytes(key)
        self._prototype = hashlib.blake2b(key=self._key, digest_size=MAC_SIZE)

    def _mac(self, body) -> bytes:
        h = self._prototype.copy()
        h.update(body)
        return h.digest()

    def seal(self, buf: bytearray) -> None:
        """Write the MAC of ``buf[:BODY_SIZE]`` into ``buf[BODY_SIZE:PACKET_SIZE]``."""
        view = memoryview(buf)
        view[BODY_SIZE:PACKET_SIZE] = self._mac(view[:BODY_SIZE])

    def encode_values(self, buf: bytearray, kind: int, flags: int, session: int, seq: int,
                      t_send: float, t_echo: float, values, t_hold: float = 0.0) -> None:
        """Fill ``buf`` (at least PACKET_SIZE bytes) with a packet carrying 6 float64 values."""
        HEADER.pack_into(buf, 0, MAGIC, VERSION, kind, self.role, flags, session, seq, t_send,
                         t_echo, t_hold)
        VALUES.pack_into(buf, HEADER.size, values[0], values[1], values[2], values[3], values[4],
                         values[5])
        self.seal(buf)

    def encode_hello(self, buf: bytearray, kind: int, session: int, seq: int, t_send: float,
                     t_echo: float, config_hash: bytes, period_s: float, nonce: int = 0) -> None:
        """A HELLO, HELLO_ACK or REFUSE packet: configuration hash, period, the slave's nonce."""
        HEADER.pack_into(buf, 0, MAGIC, VERSION, kind, self.role, 0, session, seq, t_send, t_echo,
                         0.0)
        HELLO_PAYLOAD.pack_into(buf, HEADER.size, config_hash, period_s, nonce)
        self.seal(buf)

    def encode_start(self, buf: bytearray, kind: int, session: int, seq: int, t_send: float,
                     t_echo: float, start_time_s: float, offset_s: float, nonce: int = 0,
                     rtt_s: float = 0.0) -> None:
        """A START or START_ACK packet: start time (master clock), clock offset, the slave's
        nonce echoed, the handshake's round trip (the offset's error is below half of it)."""
        HEADER.pack_into(buf, 0, MAGIC, VERSION, kind, self.role, 0, session, seq, t_send, t_echo,
                         0.0)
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
        if n != PACKET_SIZE:
            return TRUNCATED
        if not hmac.compare_digest(self._mac(view[:BODY_SIZE]), view[BODY_SIZE:PACKET_SIZE]):
            return BAD_MAC
        if not DATA <= buf[5] <= BYE:
            return BAD_KIND
        if buf[6] != self.peer_role:
            return REFLECTED if buf[6] == self.role else BAD_ROLE
        return OK

    def looks_like(self, buf, n: int) -> bool:
        """Right size, magic and version: a packet of this protocol, authentic or not."""
        return n == PACKET_SIZE and bytes(buf[0:4]) == MAGIC and buf[4] == VERSION


def header(buf) -> tuple[int, int, int, int, float, float]:
    """``(kind, flags, session, seq, t_send, t_echo)`` of a checked packet."""
    _, _, kind, _role, flags, session, seq, t_send, t_echo, _hold = HEADER.unpack_from(buf, 0)
    return kind, flags, session, seq, t_send, t_echo


def hold(buf) -> float:
    """``t_hold``: how long the sender held the echoed timestamp before sending, s."""
    return HEADER.unpack_from(buf, 0)[9]


def values(buf) -> tuple[float, ...]:
    """The 6 float64 payload values of a checked DATA packet."""
    return VALUES.unpack_from(buf, HEADER.size)


def hello_payload(buf) -> tuple[bytes, float, int]:
    """``(config_hash, period_s, nonce)`` of a checked HELLO, HELLO_ACK or REFUSE packet."""
    return HELLO_PAYLOAD.unpack_from(buf, HEADER.size)


def start_payload(buf) -> tuple[float, float, int, float]:
    """``(start_time_s, offset_s, nonce, rtt_s)`` of a checked START or START_ACK packet."""
    return START_PAYLOAD.unpack_from(buf, HEADER.size)
