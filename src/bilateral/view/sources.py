"""What the page draws: a live side's ring, or a finished run's trajectory.

Both give the same charts (:data:`CHARTS`): one per quantity, each series in SI units with
the colours of ``bilateral plot`` (matplotlib's cycle: master C0, slave C1, true values
dotted C2/C3), and a frame decimated by min/max per pixel column
(:func:`~bilateral.view.decimate.minmax_columns`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..realtime.causes import cause_names
from .decimate import minmax_columns
from .feed import CH, HEAD, MAIL, RING_ROWS, STOP, TAKEN, TUNE, n_channels, read_rows

C0, C1, C2, C3, GREY = "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#7f7f7f"
# matplotlib's colour cycle (C0 .. C9)
CYCLE = (C0, C1, C2, C3, "#9467bd", "#8c564b", "#e377c2", GREY, "#bcbd22", "#17becf")
MODE_NAMES = ("wait", "run", "safe_ramp", "safe")
WINDOW_S = 10.0


def _charts(role: str, axis_kind: str, peers=(), extra_peers=()) -> list[dict]:
    """The charts of a live side: its own device, and the peers' values as received.

    ``extra_peers`` (an n-peer run, ``[[name, ...], ...]``): one position and one force
    series per other device, coloured as ``bilateral plot`` colours the roster (device
    ``j`` of ``peers`` in matplotlib's ``C{j}``); this side's true values then grey.
    """
    # shown as bilateral plot shows them: positions in mm (mrad), times in ms; sent in SI
    pos = "mrad" if axis_kind == "rotary" else "mm"
    force = "N·m" if axis_kind == "rotary" else "N"
    if extra_peers:
        peers = list(peers)
        me, true_x, true_f = CYCLE[peers.index(role) % len(CYCLE)], GREY, GREY
        pos_peers = [{"name": f"x@{e[0]}", "label": f"{e[0]} x (received)", "dash": True,
                      "color": CYCLE[peers.index(e[0]) % len(CYCLE)]} for e in extra_peers]
        force_peers = [{"name": f"f@{e[0]}", "label": f"{e[0]} F̂ (received)", "dash": True,
                        "color": CYCLE[peers.index(e[0]) % len(CYCLE)]} for e in extra_peers]
    else:
        me, peer = (C0, C1) if role != "slave" else (C1, C0)
        true_x, true_f = C2, C3
        other = "slave" if role == "master" else ("master" if role == "slave" else "peer")
        pos_peers = [{"name": "x_peer", "label": f"{other} x (received)", "color": peer, "dash": True}]
        force_peers = [{"name": "f_peer", "label": f"{other} F̂ (received)", "color": peer,
                        "dash": True}]
    return [
        {"id": "position", "label": f"position [{pos}]", "scale": 1e3, "series": [
            {"name": "x", "label": f"{role} x (encoder)", "color": me},
            {"name": "x_true", "label": f"{role} x (true)", "color": true_x, "dash": True},
            *pos_peers]},
        {"id": "force", "label": f"force [{force}]", "series": [
            {"name": "f_hat", "label": f"{role} F̂ (estimated)", "color": me},
            {"name": "f_true", "label": f"{role} F (true)", "color": true_f, "dash": True},
            *force_peers]},
        {"id": "timing", "label": "time [ms]", "scale": 1e3, "series": [
            {"name": "age_s", "label": "age of the peer's data", "color": me},
            {"name": "lateness_s", "label": "tick lateness", "color": GREY}]},
        {"id": "state", "label": "mode: 0 wait 1 run 2 ramp 3 safe", "series": [
            {"name": "mode", "label": f"{role} mode", "color": me}]},
    ]


class LiveSource:
    """A running side, read from its shared block (:mod:`bilateral.view.feed`).

    ``checker(key, value) -> dict`` decides a change (range and stability:
    :meth:`Decision.to_json <bilateral.realtime.tuning.Decision.to_json>` of
    :func:`~bilateral.realtime.tuning.check_change` on the running scenario).
    """

    live = True

    def __init__(self, block: np.ndarray, meta: dict, checker=None) -> None:
        self.block = block
        extra = meta.get("extra_peers", [])
        self.meta = {**meta, "mode": "live", "charts": _charts(
            meta["role"], meta.get("axis_kind", ""), meta.get("peers", ()), extra)}
        self.checker = checker
        self.keep = int(round((WINDOW_S + 1.0) / meta["period_s"]))
        # the ring's channels: CHANNELS, then each further peer's position and force
        self.ch = dict(CH)
        for i, each in enumerate(extra):
            self.ch[f"x@{each[0]}"] = len(CH) + 2 * i
            self.ch[f"f@{each[0]}"] = len(CH) + 2 * i + 1
        self.n_ch = n_channels(len(extra))
        self.rows = np.zeros((0, self.n_ch))
        self.count = 0
        self._seq = 0
        self.changes: list[dict] = []

    def update(self) -> None:
        """Take the rows the loop wrote since the last call (at most the ring's)."""
        new, head = read_rows(self.block, self.count, RING_ROWS, self.n_ch)
        self.count = head
        if new.shape[0]:
            self.rows = np.concatenate([self.rows, new])[-self.keep:]

    def frame(self, width: int, t_end=None) -> tuple[dict, np.ndarray]:
        del t_end  # the live window always ends at the newest tick
        rows = self.rows
        names = [s["name"] for c in self.meta["charts"] for s in c["series"]]
        if rows.shape[0] == 0:
            return {"series": names, "state": self.state()}, np.zeros((len(names) + 1, 0))
        t = rows[:, CH["t"]]
        t1 = t[-1]
        tc, yc = minmax_columns(t, rows[:, [self.ch[n] for n in names]].T, t1 - WINDOW_S, t1, width)
        return {"series": names, "state": self.state(), "t0": t1 - WINDOW_S, "t1": t1}, np.vstack(
            [tc[None], yc])

    def state(self) -> dict:
        if self.rows.shape[0] == 0:
            return {"mode": "handshake", "causes": [], "counters": {}, "t": None}
        last = self.rows[-1]
        counters = {n: int(last[CH[n]]) for n in ("overruns", "rx_newest", "rx_refused",
                                                  "rx_missing", "log_dropped", "tunings")}
        return {"mode": MODE_NAMES[int(last[CH["mode"]])], "causes": cause_names(int(last[CH["causes"]])),
                "counters": counters, "t": float(last[CH["t"]]), "ticks": self.count,
                "changes": self.changes[-20:]}

    # -- what changes the run -------------------------------------------------------------
    def _post(self, kind: int, index: float, value: float) -> int:
        """Write the mailbox (the loop takes it at its next tick); the new seq."""
        block = self.block
        self._seq += 1
        block[MAIL + 1], block[MAIL + 2], block[MAIL + 3] = kind, index, value
        block[MAIL] = self._seq  # last: the loop reads the seq first
        return self._seq

    def busy(self) -> bool:
        """A command the loop has not taken yet (the next waits for it)."""
        return self.block[TAKEN] != self.block[MAIL]

    def tune(self, key: str, value) -> dict:
        out = dict(self.checker(key, value))
        out["key"], out["value"] = key, value
        if out["accepted"]:
            index = [t["key"] for t in self.meta["tunables"]].index(key)
            out["seq"] = self._post(TUNE, index, float(value))
            for t in self.meta["tunables"]:
                if t["key"] == key:
                    t["value"] = float(value)
        self.changes.append({k: out[k] for k in ("key", "value", "accepted", "reason")})
        return out

    def stop(self) -> dict:
        return {"seq": self._post(STOP, 0.0, 0.0), "stopped": True}

    @property
    def ticks(self) -> int:
        return int(self.block[HEAD])


class RecordedSource:
    """A finished run: a simulation output folder (``trajectory.npz``) or a real-time log
    folder (``master.log`` and ``slave.log``); the page's slider picks the window's end."""

    live = False

    def __init__(self, folder: str | Path) -> None:
        from ..sim.trajectory import Trajectory

        folder = Path(folder)
        self.tunings: list[dict] = []
        if list(folder.glob("*.log")):
            from ..realtime.trajectory import logs_to_trajectory

            traj, headers = logs_to_trajectory(folder)
            for role in headers:
                summary = folder / f"{role}.summary.json"
                if summary.is_file():
                    for each in json.loads(summary.read_text(encoding="utf-8")).get("tunings", []):
                        self.tunings.append({**each, "role": role})
            kind = "real-time logs"
        elif (folder / "trajectory.npz").is_file() or (folder / "trajectory.mat").is_file():
            traj = Trajectory.load(folder)
            kind = "simulation"
        else:
            raise FileNotFoundError(f"{folder}: neither real-time logs (*.log) nor a trajectory.npz")
        self.t = np.asarray(traj.t, dtype=float)
        self.signals = {}
        for name in traj.names:
            v = np.asarray(traj[name], dtype=float)
            v = v[0] if v.ndim >= 2 else v
            v = v[:, 0] if v.ndim == 2 else v  # axis 0 of n
            if v.shape == self.t.shape:
                self.signals[name] = v
        charts = []
        for cid, label, series in (
                ("position", "position [mm]", (("x_m", "master x_m", C0, False),
                                              ("x_s", "slave x_s", C1, True),
                                              ("x_int", "hand intent", GREY, True))),
                ("force", "force [N]", (("f_m_hat", "master F̂_m", C0, False),
                                        ("f_s_hat", "slave F̂_s", C1, False),
                                        ("f_op", "F_op (true)", C2, True),
                                        ("f_env", "F_env (true)", C3, True))),
                ("timing", "time [ms]", (("data_age_m", "master: age of the slave's data", C0, False),
                                        ("data_age_s", "slave: age of the master's data", C1, False),
                                        ("lateness_m", "master tick lateness", C2, True),
                                        ("lateness_s", "slave tick lateness", C3, True))),
                ("state", "mode: 0 wait 1 run 2 ramp 3 safe",
                 (("mode_m", "master mode", C0, False), ("mode_s", "slave mode", C1, True)))):
            present = [{"name": n, "label": lab, "color": col, "dash": d}
                       for n, lab, col, d in series if n in self.signals]
            if present:
                scale = 1e3 if cid in ("position", "timing") else 1.0
                charts.append({"id": cid, "label": label, "scale": scale, "series": present})
        self.meta = {"mode": "recorded", "kind": kind, "folder": folder.name, "charts": charts,
                     "duration_s": float(self.t[-1] - self.t[0]) if self.t.size else 0.0,
                     "t_start": float(self.t[0]) if self.t.size else 0.0, "tunables": [],
                     "tunings": self.tunings}

    def update(self) -> None:
        pass

    def frame(self, width: int, t_end=None) -> tuple[dict, np.ndarray]:
        names = [s["name"] for c in self.meta["charts"] for s in c["series"]]
        t1 = float(self.t[-1]) if t_end is None else float(t_end)
        ys = np.stack([self.signals[n] for n in names]) if names else np.zeros((0, self.t.size))
        tc, yc = minmax_columns(self.t, ys, t1 - WINDOW_S, t1, width)
        return {"series": names, "state": self.state(), "t0": t1 - WINDOW_S, "t1": t1}, np.vstack(
            [tc[None], yc])

    def state(self) -> dict:
        return {"mode": "recorded", "causes": [], "counters": {}, "tunings": self.tunings}
