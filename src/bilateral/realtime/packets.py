"""The UDP packet format: versioned, fixed-size, authenticated with a keyed BLAKE2b MAC.

Layout (little-endian, :data:`PACKET_SIZE` = 100 bytes)::

    offset size field
    0      4    magic        b"BLRT"
    4      1    version      VERSION (1)
    5      1    kind         DATA, HELLO, HELLO_ACK, START, START_ACK, REFUSE, ESTOP, BYE
    6      2    flags        safe-state causes of the sender (0 = running), see side.CAUSE_*
    8      4    session      session id agreed in the handshake (the master's random nonce)
    12     8    seq          sequence number (DATA: the sender's tick index; control kinds:
                             a separate counter)
    20     8    t_send       sender's monotonic clock at sending, s
    28     8    t_echo       the last t_send received from the peer (round-trip time), s
    36     48   payload      DATA: 6 float64 (controller-defined, see controllers.py);
                             HELLO/REFUSE: config hash (32 B) + period float64 + 8 B zero;
                             START: start time (sender clock) + clock offset, float64
    84     16   mac          BLAKE2b(key, digest_size=16) over bytes 0..83

Everything a receiver can be sent is classified by :meth:`Codec.check` without
raising: a packet is accepted only if its length, magic, version and MAC are
right; what is wrong is returned as a code that the receiver counts.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
from pathlib import Path

from ..errors import ConfigError

MAGIC = b"BLRT"
VERSION = 1

DATA, HELLO, HELLO_ACK, START, START_ACK, REFUSE, ESTOP, BYE = range(1, 9)
KIND_NAMES = {DATA: "data", HELLO: "hello", HELLO_ACK: "hello_ack", START: "start",
              START_ACK: "start_ack", REFUSE: "refuse", ESTOP: "estop", BYE: "bye"}

HEADER = struct.Struct("<4sBBHIQdd")
N_VALUES = 6
VALUES = struct.Struct(f"<{N_VALUES}d")
HELLO_PAYLOAD = struct.Struct("<32sd8x")
START_PAYLOAD = struct.Struct("<dd32x")
MAC_SIZE = 16
BODY_SIZE = HEADER.size + VALUES.size
PACKET_SIZE = BODY_SIZE + MAC_SIZE

# results of Codec.check (0 = accepted)
OK, TRUNCATED, GARBAGE, BAD_VERSION, BAD_MAC, BAD_KIND = range(6)
CHECK_NAMES = ("ok", "truncated", "garbage", "bad_version", "bad_mac", "bad_kind")

MIN_KEY_BYTES = 16
MAX_KEY_BYTES = 64  # BLAKE2b key limit


def load_key(path: str | Path) -> bytes:
    """Read a shared key file: hex text (as written by ``bilateral rt keygen``) or raw bytes.

    Raises :class:`ConfigError` (key ``key``) for a missing file or a key shorter
    than 16 or longer than 64 bytes.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise ConfigError("key", f"cannot read key file {str(path)!r}: {err.strerror}",
                          "a readable file") from None
    text = raw.strip()
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = text
    if not MIN_KEY_BYTES <= len(key) <= MAX_KEY_BYTES:
        raise ConfigError("key", f"{len(key)} bytes in {str(path)!r}",
                          f"{MIN_KEY_BYTES} to {MAX_KEY_BYTES} bytes (hex text or raw)")
    return key


class Codec:
    """Encode into and check packets in preallocated buffers, with one shared key.

    Parameters
    ----------
    key : bytes
        Shared secret, 16 to 64 bytes.

    Notes
    -----
    The MAC is keyed BLAKE2b truncated to 16 bytes (about 1 µs for a 100-byte
    packet) over the whole packet before the MAC, compared in constant time.
    Replay protection (sequence window, timestamp window, session id) is the
    receiver's job (:mod:`bilateral.realtime.link`): the MAC makes those fields
    unforgeable.
    """

    def __init__(self, key: bytes) -> None:
        if not MIN_KEY_BYTES <= len(key) <= MAX_KEY_BYTES:
            raise ConfigError("key", f"{len(key)} bytes", f"{MIN_KEY_BYTES} to {MAX_KEY_BYTES} bytes")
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
                      t_send: float, t_echo: float, values) -> None:
        """Fill ``buf`` (at least PACKET_SIZE bytes) with a packet carrying 6 float64 values."""
        HEADER.pack_into(buf, 0, MAGIC, VERSION, kind, flags, session, seq, t_send, t_echo)
        VALUES.pack_into(buf, HEADER.size, values[0], values[1], values[2], values[3], values[4],
                         values[5])
        self.seal(buf)

    def encode_hello(self, buf: bytearray, kind: int, session: int, seq: int, t_send: float,
                     t_echo: float, config_hash: bytes, period_s: float) -> None:
        """A HELLO, HELLO_ACK or REFUSE packet: the sender's configuration hash and period."""
        HEADER.pack_into(buf, 0, MAGIC, VERSION, kind, 0, session, seq, t_send, t_echo)
        HELLO_PAYLOAD.pack_into(buf, HEADER.size, config_hash, period_s)
        self.seal(buf)

    def encode_start(self, buf: bytearray, kind: int, session: int, seq: int, t_send: float,
                     t_echo: float, start_time_s: float, offset_s: float) -> None:
        """A START or START_ACK packet: the start time in the sender's clock and the clock offset."""
        HEADER.pack_into(buf, 0, MAGIC, VERSION, kind, 0, session, seq, t_send, t_echo)
        START_PAYLOAD.pack_into(buf, HEADER.size, start_time_s, offset_s)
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
        return OK


def header(buf) -> tuple[int, int, int, int, float, float]:
    """``(kind, flags, session, seq, t_send, t_echo)`` of a checked packet."""
    _, _, kind, flags, session, seq, t_send, t_echo = HEADER.unpack_from(buf, 0)
    return kind, flags, session, seq, t_send, t_echo


def values(buf) -> tuple[float, ...]:
    """The 6 float64 payload values of a checked DATA packet."""
    return VALUES.unpack_from(buf, HEADER.size)


def hello_payload(buf) -> tuple[bytes, float]:
    """``(config_hash, period_s)`` of a checked HELLO, HELLO_ACK or REFUSE packet."""
    return HELLO_PAYLOAD.unpack_from(buf, HEADER.size)


def start_payload(buf) -> tuple[float, float]:
    """``(start_time_s, offset_s)`` of a checked START or START_ACK packet."""
    return START_PAYLOAD.unpack_from(buf, HEADER.size)
