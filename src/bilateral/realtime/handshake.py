"""Start-up handshake: same configuration, same period, clock offset, common start time.

::

    master                                       slave
    HELLO(session, hash, period)        ──▶      same hash and period?
                                        ◀──      HELLO_ACK(hash, period, echo)   (or REFUSE)
    ... repeated 8 times: round trip and clock offset (NTP-style, the sample with
        the shortest round trip is kept)
    START(start time, offset)           ──▶      start = start_master + offset
                                        ◀──      START_ACK (repeated for every START)
    both loops start at the same instant, tick k at start + k T on both sides

Every packet is authenticated (:class:`~bilateral.realtime.packets.Codec`); the
session id is the master's random nonce and is carried by every later packet,
so packets replayed from an earlier run are dropped. A mismatch raises
:class:`~bilateral.errors.ConfigError` on both sides (the slave tells the master
with REFUSE before it stops).
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass

from ..errors import ConfigError
from . import packets

N_SAMPLES = 8
RESEND_S = 0.02


class HandshakeTimeout(RuntimeError):
    """The peer did not complete the handshake in time."""


@dataclass(frozen=True)
class Session:
    """What the handshake agreed."""

    session: int
    peer_offset_s: float  # peer clock minus local clock
    start_local_s: float  # tick 0 in the local clock
    rtt_s: float          # shortest handshake round trip (nan on the slave)


def _mismatch(own_hash: bytes, own_period: float, peer_hash: bytes, peer_period: float) -> ConfigError:
    what = []
    if peer_hash != own_hash:
        what.append(f"configuration hash {own_hash.hex()[:16]}… here, {peer_hash.hex()[:16]}… "
                    "at the peer")
    if peer_period != own_period:
        what.append(f"period {own_period:g} s here, {peer_period:g} s at the peer")
    return ConfigError("config", "the peer runs another configuration: " + "; ".join(what),
                       "the same scenario, --set changes and real-time file on both sides")


def master_handshake(transport, codec: packets.Codec, clock, config_hash: bytes, period_s: float,
                     params) -> Session:
    """Run the master's side of the handshake; returns the agreed :class:`Session`."""
    session = secrets.randbits(32) or 1
    tx = bytearray(packets.PACKET_SIZE)
    rx = bytearray(2048)
    deadline = clock.now() + params.handshake_timeout_s
    samples: list[tuple[float, float]] = []
    seq = 0
    next_send = clock.now()
    while len(samples) < N_SAMPLES:
        now = clock.now()
        if now > deadline:
            raise HandshakeTimeout(f"no answer from the slave within {params.handshake_timeout_s:g} s")
        if now >= next_send:
            seq += 1
            codec.encode_hello(tx, packets.HELLO, session, seq, now, 0.0, config_hash, period_s)
            try:
                transport.send(tx)
            except OSError:
                pass  # the slave may not be listening yet: keep trying until the timeout
            next_send = now + RESEND_S
        while True:
            n = transport.recv_into(rx)
            if n <= 0:
                break
            if codec.check(rx, n) != packets.OK:
                continue
            kind, _flags, sess, _seq, t_send, t_echo = packets.header(rx)
            if sess != session:
                continue
            if kind == packets.REFUSE:
                peer_hash, peer_period = packets.hello_payload(rx)
                raise _mismatch(config_hash, period_s, peer_hash, peer_period)
            if kind == packets.HELLO_ACK:
                t3 = clock.now()
                rtt = t3 - t_echo
                if 0.0 <= rtt < params.handshake_timeout_s:
                    samples.append((rtt, t_send - 0.5 * (t_echo + t3)))
                    next_send = t3  # next probe at once
        # block on the socket: the answer is stamped the moment it arrives (offset error < RTT/2)
        transport.wait(max(0.0, next_send - clock.now()))
    rtt, offset = min(samples)
    start = clock.now() + params.start_delay_s
    next_send = clock.now()
    while True:
        now = clock.now()
        if now > start - 0.25 * params.start_delay_s:
            raise HandshakeTimeout("the slave did not acknowledge the start time")
        if now >= next_send:
            seq += 1
            codec.encode_start(tx, packets.START, session, seq, now, 0.0, start, offset)
            try:
                transport.send(tx)
            except OSError:
                pass
            next_send = now + RESEND_S
        n = transport.recv_into(rx)
        if n > 0 and codec.check(rx, n) == packets.OK:
            kind, _flags, sess, _seq, _t_send, _t_echo = packets.header(rx)
            if sess == session and kind == packets.START_ACK:
                return Session(session, offset, start, rtt)
        else:
            transport.wait(max(0.0, next_send - clock.now()))


def slave_handshake(transport, codec: packets.Codec, clock, config_hash: bytes, period_s: float,
                    params) -> Session:
    """Run the slave's side: answer HELLOs, refuse a mismatch, acknowledge the start time.

    Returns shortly (three resend intervals) after the start time is agreed,
    acknowledging every repeated START meanwhile in case an acknowledgement was
    lost; later repeats are acknowledged by the loop's
    :class:`~bilateral.realtime.link.Link`.
    """
    tx = bytearray(packets.PACKET_SIZE)
    rx = bytearray(2048)
    deadline = clock.now() + params.handshake_timeout_s
    session = None
    agreed: Session | None = None
    agreed_at = 0.0
    seq = 0
    while True:
        now = clock.now()
        if agreed is not None and now >= agreed_at + 3 * RESEND_S:
            return agreed
        if agreed is None and now > deadline:
            raise HandshakeTimeout(f"no master within {params.handshake_timeout_s:g} s")
        n = transport.recv_into(rx)
        if n <= 0:
            transport.wait(RESEND_S if agreed is None else max(0.0, agreed_at + 3 * RESEND_S - now))
            continue
        if codec.check(rx, n) != packets.OK:
            continue
        kind, _flags, sess, _seq, t_send, _t_echo = packets.header(rx)
        if kind == packets.HELLO and agreed is None:
            peer_hash, peer_period = packets.hello_payload(rx)
            sender = getattr(transport, "last_sender", None)
            if sender is not None:
                transport.set_peer(sender)
            seq += 1
            if peer_hash != config_hash or peer_period != period_s:
                codec.encode_hello(tx, packets.REFUSE, sess, seq, clock.now(), t_send, config_hash,
                                   period_s)
                transport.send(tx)
                raise _mismatch(config_hash, period_s, peer_hash, peer_period)
            session = sess
            codec.encode_hello(tx, packets.HELLO_ACK, session, seq, clock.now(), t_send, config_hash,
                               period_s)
            transport.send(tx)
        elif kind == packets.START and session is not None and sess == session:
            start_master, offset = packets.start_payload(rx)
            if agreed is None:
                agreed = Session(session, -offset, start_master + offset, float("nan"))
                agreed_at = now
            seq += 1
            codec.encode_start(tx, packets.START_ACK, session, seq, clock.now(), t_send,
                               agreed.start_local_s, offset)
            transport.send(tx)
