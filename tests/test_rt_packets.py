"""The packet format: round trip, classification of everything wrong, a fuzzed parser."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.errors import ConfigError
from bilateral.realtime import packets as pk

KEY = bytes(range(32))


def _packet(codec=None, **kw) -> bytearray:
    codec = codec or pk.Codec(KEY)
    buf = bytearray(pk.PACKET_SIZE)
    args = dict(kind=pk.DATA, flags=3, session=0xABCD, seq=12345, t_send=1.25, t_echo=0.5,
                values=(1.0, -2.0, 3.5, 0.0, 1e-9, -7.0))
    args.update(kw)
    codec.encode_values(buf, args["kind"], args["flags"], args["session"], args["seq"],
                        args["t_send"], args["t_echo"], args["values"])
    return buf


def test_packet_round_trip_and_size():
    buf = _packet()
    assert len(buf) == pk.PACKET_SIZE == 100
    assert pk.Codec(KEY).check(buf, len(buf)) == pk.OK
    assert pk.header(buf) == (pk.DATA, 3, 0xABCD, 12345, 1.25, 0.5)
    assert pk.values(buf) == (1.0, -2.0, 3.5, 0.0, 1e-9, -7.0)


def test_hello_and_start_payloads_round_trip():
    codec = pk.Codec(KEY)
    buf = bytearray(pk.PACKET_SIZE)
    digest = bytes(range(100, 132))
    codec.encode_hello(buf, pk.HELLO, 7, 1, 2.0, 0.0, digest, 0.001)
    assert codec.check(buf, len(buf)) == pk.OK
    assert pk.hello_payload(buf) == (digest, 0.001)
    codec.encode_start(buf, pk.START, 7, 2, 3.0, 0.0, 10.5, -0.25)
    assert codec.check(buf, len(buf)) == pk.OK
    assert pk.start_payload(buf) == (10.5, -0.25)


def test_wrong_key_is_a_bad_mac():
    buf = _packet(pk.Codec(bytes(32)))
    assert pk.Codec(KEY).check(buf, len(buf)) == pk.BAD_MAC


def test_every_single_bit_flip_is_rejected():
    codec = pk.Codec(KEY)
    good = _packet()
    for byte in range(pk.PACKET_SIZE):
        for bit in range(8):
            bad = bytearray(good)
            bad[byte] ^= 1 << bit
            assert codec.check(bad, len(bad)) != pk.OK, (byte, bit)


def test_classification_of_malformed_packets():
    codec = pk.Codec(KEY)
    good = _packet()
    assert codec.check(good, 3) == pk.TRUNCATED
    assert codec.check(good, pk.PACKET_SIZE - 1) == pk.TRUNCATED
    longer = good + b"\0"
    assert codec.check(longer, len(longer)) == pk.TRUNCATED
    garbage = bytearray(b"XXXX") + good[4:]
    assert codec.check(garbage, len(garbage)) == pk.GARBAGE
    other_version = bytearray(good)
    other_version[4] = pk.VERSION + 1
    assert codec.check(other_version, len(other_version)) == pk.BAD_VERSION
    # an authentic packet of an unknown kind (a newer peer) is dropped, not interpreted
    unknown = bytearray(pk.PACKET_SIZE)
    struct.pack_into("<4sBBHIQdd", unknown, 0, pk.MAGIC, pk.VERSION, 99, 0, 1, 1, 0.0, 0.0)
    codec.seal(unknown)
    assert codec.check(unknown, len(unknown)) == pk.BAD_KIND


def test_key_file_rules(tmp_path):
    hex_key = tmp_path / "k.hex"
    hex_key.write_text("ab" * 32 + "\n")
    assert pk.load_key(hex_key) == bytes([0xAB]) * 32
    raw = tmp_path / "k.raw"
    raw.write_bytes(b"a raw shared secret of 33 bytes!!")
    assert pk.load_key(raw) == b"a raw shared secret of 33 bytes!!"
    short = tmp_path / "short"
    short.write_text("abcd")
    with pytest.raises(ConfigError, match="16 to 64 bytes"):
        pk.load_key(short)
    with pytest.raises(ConfigError, match="cannot read"):
        pk.load_key(tmp_path / "missing")


@settings(max_examples=400, deadline=None)
@given(st.binary(min_size=0, max_size=300))
def test_fuzz_random_datagrams_never_raise_and_never_pass(data):
    codec = pk.Codec(KEY)
    buf = bytearray(2048)
    buf[: len(data)] = data
    verdict = codec.check(buf, len(data))
    assert verdict in range(len(pk.CHECK_NAMES))
    # forging a MAC by chance has probability 2**-128
    assert verdict != pk.OK


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(st.integers(0, pk.PACKET_SIZE - 1), st.integers(1, 255)), min_size=1,
                max_size=8),
       st.integers(-pk.PACKET_SIZE, 50))
def test_fuzz_mutated_packets_are_rejected_unless_unchanged(edits, resize):
    codec = pk.Codec(KEY)
    good = _packet()
    bad = bytearray(good)
    for pos, xor in edits:
        bad[pos] ^= xor
    if resize < 0:
        bad = bad[: len(bad) + resize]
    else:
        bad = bad + bytes(resize)
    buf = bytearray(2048)
    buf[: len(bad)] = bad
    verdict = codec.check(buf, len(bad))
    assert (verdict == pk.OK) == (bytes(bad) == bytes(good))
    if verdict == pk.OK:
        pk.header(buf)
        pk.values(buf)
