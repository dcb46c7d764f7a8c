"""Timing of ``bilateral rt`` on emulated hardware: tick work, bus time, overruns, per backend.

Run from the repository root::

    python bench/hardware.py               # 5 s per backend
    python bench/hardware.py --seconds 10

Dynamixel: the master and the slave processes each open a pseudo-terminal served by a
Protocol 2.0 emulator in this process (one XM430 per side, 4 Mbaud, the SDK's packets
exactly as on a U2D2; the plants move on the wall clock). CAN: each process runs an
MIT-mode emulator on its own python-can virtual bus (``emulate=1``). Scenario
``bilateral-free-contact`` without the wall, 1 kHz, the machine's default scheduling
(SCHED_FIFO where permitted). Printed per side: ticks, overruns, work per tick (p50 /
p99), bus time per tick (p50 / p99 / max) and the causes the run ended with.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import bilateral as bl  # noqa: E402
from bilateral.hardware.emulators.dynamixel_pty import DynamixelEmulator, velocity_lsb  # noqa: E402
from bilateral.hardware.emulators.plant import PlantAxis  # noqa: E402
from bilateral.hardware.spec import count_size, parse_device_spec  # noqa: E402
from bilateral.realtime.config import RealtimeConfig  # noqa: E402

DXL = "ids=1&axis_kind=linear&latency_timer_ms=10&max_speed=2"
CAN = "interface=virtual&emulate=1&ids=1&axis_kind=linear&p_max=0.5&t_max=12&max_speed=2&frame_timeout_ms=10"


def _run(seconds: float, devices: dict, folder: Path) -> dict:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        addr = f"127.0.0.1:{s.getsockname()[1]}"
    folder.mkdir(parents=True, exist_ok=True)
    key = folder / "key"
    key.write_text("5a" * 32)
    key.chmod(0o600)
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    procs = {}
    for role in ("slave", "master"):
        where = ["--listen", addr] if role == "slave" else ["--peer", addr]
        cmd = [sys.executable, "-m", "bilateral", "rt", role, "bilateral-free-contact", *where,
               "--key", str(key), "--out", str(folder / "run"), "--device", devices[role],
               "--set", f"sim.duration_s={seconds}", "--set", "environment.enabled=false",
               "--set", "realtime.log_fsync=false", "--set", "realtime.stale_margin_s=0.1"]
        procs[role] = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                       text=True)
    for p in procs.values():
        p.communicate(timeout=seconds + 120)
    return {role: json.loads((folder / "run" / f"{role}.summary.json").read_text())
            for role in ("master", "slave")}


def _line(name: str, role: str, s: dict) -> str:
    d = s["device"]
    b, w = d["bus_time"], s["work"]
    return (f"{name:9s} {role:6s} ticks {s['ticks']:6d} overruns {s['overruns']:4d}  work p50 "
            f"{w['p50_us']:6.0f} p99 {w['p99_us']:6.0f} µs  bus p50 {b['p50_us']:6.0f} p99 "
            f"{b['p99_us']:6.0f} max {b['max_us']:6.0f} µs  ended {','.join(s['entry_causes'])}"
            + (f"  device {d['fault']}" if d["causes"] else ""))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    sys.setswitchinterval(1e-4)
    cfg = RealtimeConfig.build(bl.load_scenario("bilateral-free-contact").with_changes(
        {"environment.enabled": False, "sim.duration_s": args.seconds}))
    _, params = parse_device_spec(f"dynamixel:pty?{DXL}")
    size = count_size(params, cfg.scenario)
    lines = []
    with tempfile.TemporaryDirectory() as tmp:
        emus = {role: DynamixelEmulator({1: PlantAxis(cfg, role, "wall")}, size, params.current_unit_a,
                                        velocity_lsb(params, size)).start() for role in ("master", "slave")}
        try:
            got = _run(args.seconds, {r: f"dynamixel:{e.port}?{DXL}" for r, e in emus.items()},
                       Path(tmp) / "dxl")
        finally:
            for e in emus.values():
                e.close()
        lines += [_line("dynamixel", r, s) for r, s in got.items()]
        got = _run(args.seconds, {r: f"can:{r}?{CAN}" for r in ("master", "slave")}, Path(tmp) / "can")
        lines += [_line("can", r, s) for r, s in got.items()]
    print(f"scheduling: {got['master']['scheduling']}")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
