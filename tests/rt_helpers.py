"""Two real-time sides in lockstep on a fake clock and an in-memory link (no sockets, no sleeping)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import bilateral as bl
from bilateral.realtime.config import RealtimeConfig
from bilateral.realtime.devices import SimulatedDevice
from bilateral.realtime.link import Link
from bilateral.realtime.packets import Codec
from bilateral.realtime.run import peer_bounds
from bilateral.realtime.side import Side
from bilateral.realtime.timing import FakeClock
from bilateral.realtime.transport import mock_pair

KEY = bytes(range(32))
SESSION = 0x5EED
# every tick wakes this long after its deadline (a real loop is never early)
LATE_S = 1e-9


def config(changes: dict | None = None, rt: dict | None = None, scenario="bilateral-free-contact"):
    sc = bl.load_scenario(scenario).with_changes(changes or {})
    return RealtimeConfig.build(sc).with_changes(rt or {})


@dataclass
class Pair:
    cfg: RealtimeConfig
    clock: FakeClock
    master: Side
    slave: Side
    wire_m: object  # master's transport end
    wire_s: object
    start_s: float
    k: int = 0

    @property
    def period(self) -> float:
        return self.cfg.period_s

    def step(self, n: int = 1, master_alive: bool = True, slave_alive: bool = True) -> None:
        for _ in range(n):
            now = self.start_s + self.k * self.period + LATE_S
            self.clock.t = now
            if master_alive and not self.master.finished:
                self.master.tick(self.k, now)
            if slave_alive and not self.slave.finished:
                self.slave.tick(self.k, now)
            self.k += 1

    def run_until(self, t_s: float, **kw) -> None:
        self.step(max(0, int(round(t_s / self.period)) - self.k), **kw)


def pair(cfg: RealtimeConfig, schedule_to_slave=None, schedule_to_master=None, key_m=KEY, key_s=KEY,
         start_s: float = 100.0, log_m=None, log_s=None) -> Pair:
    clock = FakeClock(start_s)
    wire_m, wire_s = mock_pair()
    rt, period = cfg.realtime, cfg.period_s
    axes = cfg.scenario.sim.axes
    link_m = Link(wire_m, Codec(key_m, "master", axes), SESSION, 0.0, start_s, period, rt,
                  schedule_to_master, bounds=peer_bounds(cfg, "master"))
    link_s = Link(wire_s, Codec(key_s, "slave", axes), SESSION, 0.0, start_s, period, rt,
                  schedule_to_slave, bounds=peer_bounds(cfg, "slave"))
    master = Side("master", cfg, SimulatedDevice(cfg, "master"), link_m, clock, start_s, log_m)
    slave = Side("slave", cfg, SimulatedDevice(cfg, "slave"), link_s, clock, start_s, log_s)
    return Pair(cfg, clock, master, slave, wire_m, wire_s, start_s)


def record(p: Pair, seconds: float, **kw) -> dict[str, np.ndarray]:
    """Step ``seconds`` and return per-tick arrays of a few true and link signals.

    ``x_m``, ``x_s``, ``i_m``, ``i_s`` are of axis 0; ``*_axes`` hold ``(ticks, n)`` of all.
    """
    n = int(round(seconds / p.period))
    axes = p.master.axes
    out = {name: np.full(n, np.nan) for name in
           ("x_m", "x_s", "i_m", "i_s", "mode_m", "mode_s", "seq_s", "seq_m", "t")}
    out.update({f"{name}_axes": np.full((n, axes), np.nan) for name in ("x_m", "x_s", "i_m", "i_s")})
    for j in range(n):
        p.step(1, **kw)
        out["t"][j] = (p.k - 1) * p.period
        out["x_m_axes"][j] = p.master.device.truth()[0]
        out["x_s_axes"][j] = p.slave.device.truth()[0]
        out["i_m_axes"][j] = p.master.current_a
        out["i_s_axes"][j] = p.slave.current_a
        out["x_m"][j] = out["x_m_axes"][j, 0]
        out["x_s"][j] = out["x_s_axes"][j, 0]
        out["i_m"][j] = out["i_m_axes"][j, 0]
        out["i_s"][j] = out["i_s_axes"][j, 0]
        out["mode_m"][j] = p.master.mode
        out["mode_s"][j] = p.slave.mode
        out["seq_s"][j] = p.slave.link.newest[0]
        out["seq_m"][j] = p.master.link.newest[0]
    return out
