"""The wire formats, device specs and the bus-rate refusal, from their definitions."""

from __future__ import annotations

import math

import pytest
from dynamixel_sdk import Protocol2PacketHandler
from rt_helpers import config

from bilateral.cli import main
from bilateral.errors import ConfigError
from bilateral.hardware import dxl_protocol as dp
from bilateral.hardware import mit
from bilateral.hardware.dynamixel import max_rate_hz, tick_bus_time_s
from bilateral.hardware.spec import CanParams, count_size, parse_device_spec


def test_crc_and_packets_match_the_e_manual_and_the_sdk():
    # CRC-16/BUYPASS check value, and the e-manual's PING example "FF FF FD 00 01 03 00 01 19 4E"
    assert dp.crc16(b"123456789") == 0xFEE8
    assert dp.packet(1, dp.PING).hex(" ") == "ff ff fd 00 01 03 00 01 19 4e"
    sdk = Protocol2PacketHandler()
    data = bytes(range(256)) * 2
    assert dp.crc16(data) == sdk.updateCRC(0, list(data), len(data))


def test_stuffing_round_trips_and_the_parser_drops_a_bad_crc():
    body = bytes([3, 0xFF, 0xFF, 0xFD, 1, 0xFF, 0xFF, 0xFD, 0xFD])
    assert dp.stuff(body) == bytes([3, 0xFF, 0xFF, 0xFD, 0xFD, 1, 0xFF, 0xFF, 0xFD, 0xFD, 0xFD])
    assert dp.unstuff(dp.stuff(body)) == body
    p = dp.Parser()
    good = dp.packet(7, dp.WRITE, bytes([64, 0, 0xFF, 0xFF, 0xFD]))
    bad = bytearray(dp.packet(7, dp.WRITE, bytes([64, 0, 1])))
    bad[-2] ^= 1
    p.feed(b"\x00\x13" + good + bytes(bad))
    got = p.packets()
    assert [(g[0], g[1], g[2], g[3]) for g in got] == [
        (7, dp.WRITE, bytes([64, 0, 0xFF, 0xFF, 0xFD]), True), (7, dp.WRITE, bytes([64, 0, 1]), False)]


def test_mit_fields_round_trip_within_half_a_code():
    lim = CanParams(channel="x")
    for p, v, kp, kd, t in ((0.0, 0.0, 0.0, 0.0, 0.0), (3.1, -7.7, 12.0, 0.7, -4.2),
                            (12.5, 45.0, 500.0, 5.0, 18.0), (-12.5, -45.0, 0.0, 0.0, -18.0)):
        back = mit.unpack_command(mit.pack_command(p, v, kp, kd, t, lim), lim)
        for got, want, (lo, hi, bits) in zip(back, (p, v, kp, kd, t), (
                (-12.5, 12.5, 16), (-45, 45, 12), (0, 500, 12), (0, 5, 12), (-18, 18, 12)),
                strict=True):
            assert abs(got - want) <= mit.lsb(lo, hi, bits) / 2 + 1e-12
    fb = mit.pack_feedback(5, mit.STATE_OVERLOAD, 1.0, -2.0, 3.0, lim)
    motor_id, state, p, v, t = mit.unpack_feedback(fb, lim)
    assert (motor_id, state) == (5, mit.STATE_OVERLOAD)
    assert abs(p - 1.0) <= mit.lsb(-12.5, 12.5, 16) / 2 and abs(t - 3.0) <= mit.lsb(-18, 18, 12) / 2
    # out-of-range values saturate at the field's ends, never wrap
    assert mit.unpack_command(mit.pack_command(99, 0, 0, 0, -99, lim), lim)[0] == 12.5
    # the bit layout of the mini cheetah command: p = 0x8000 -> bytes 0-1; kp = 0 -> low nibble 3
    frame = mit.pack_command(0.0, 0.0, 0.0, 0.0, 0.0, lim)
    assert frame[3] & 0x0F == 0 and frame[4] == 0 and frame[7] == 0x00 and frame[6] & 0x0F == 0x8


def test_bus_time_and_rate_from_the_packet_sizes():
    # one servo: sync read instruction 15 + status 21 + sync write 17 = 53 bytes = 28 + 25 N
    assert tick_bus_time_s(1, 1_000_000, 0.0) == pytest.approx(53 * 10 / 1e6)
    assert tick_bus_time_s(2, 4_000_000, 125.0) == pytest.approx(78 * 10 / 4e6 + 250e-6)
    assert max_rate_hz(6, 1_000_000) < 1000 < max_rate_hz(2, 4_000_000)


def test_a_period_the_bus_cannot_meet_is_refused_in_one_line():
    cfg = config({"environment.enabled": False, "sim.axes": 4})
    _, params = parse_device_spec("dynamixel:/nonexistent?ids=1,2,3,4&baud=1000000&axis_kind=linear")
    from bilateral.hardware.dynamixel import DynamixelDevice

    with pytest.raises(ConfigError) as err:
        DynamixelDevice(params, cfg, "slave")
    assert err.value.key == "device.baud" and "at most" in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(("spec", "key"), [
    ("dynamixel:/dev/x?ids=1,1", "device.ids"), ("dynamixel:/dev/x?baud=fast", "device.baud"),
    ("dynamixel:/dev/x?speed=1", "device.speed"), ("can:can0?ids=1&interface=usb", "device.interface"),
    ("dynamixel:?ids=1", "device.port"), ("can:can0?axis_kind=helical", "device.axis_kind"),
    ("dynamixel:/dev/x?ids=1.5", "device.ids")])
def test_bad_device_specs_name_the_key(spec, key):
    with pytest.raises(ConfigError) as err:
        parse_device_spec(spec)
    assert err.value.key == key


def test_device_toml_and_units(tmp_path):
    path = tmp_path / "servo.toml"
    path.write_text('[device]\nkind = "dynamixel"\nport = "/dev/ttyUSB0"\nids = [1, 2]\n'
                    'baud = 3000000\ngear_ratio = 2.0\n')
    kind, p = parse_device_spec(str(path))
    assert kind == "dynamixel" and p.ids == (1, 2) and p.baud == 3_000_000
    cfg = config()
    assert count_size(p, cfg.scenario) == pytest.approx(2 * math.pi / (4096 * 2.0))
    _, lin = parse_device_spec("can:can0?axis_kind=linear")
    assert count_size(lin, cfg.scenario) == cfg.scenario.encoder.resolution_m
    assert parse_device_spec("sim") is None and parse_device_spec("my.mod:Class") is None


def test_cli_device_errors_are_one_line(tmp_path, capsys):
    key = tmp_path / "key"
    key.write_text("5a" * 32)
    key.chmod(0o600)
    rc = main(["rt", "slave", "bilateral-free-contact", "--listen", "127.0.0.1:0", "--key", str(key),
               "--out", str(tmp_path / "o"),
               "--device", "dynamixel:/nonexistent-port?ids=1&axis_kind=linear"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "device.port: cannot open" in err[-1] and "compiling" not in " ".join(err), err


def test_a_missing_backend_package_is_one_line(monkeypatch):
    import importlib.util

    from bilateral.hardware import registry

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "dynamixel_sdk" else real(name, *a))
    with pytest.raises(ConfigError, match=r"needs dynamixel-sdk.*bilateral\[hardware\]"):
        registry.open_backend("dynamixel:/dev/ttyUSB0?ids=1", config(), "slave")
