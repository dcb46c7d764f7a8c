"""A side's summary at the end of a run (``ROLE.summary.json``) and its printed form."""

from __future__ import annotations

import math

from .link import COUNTERS
from .side import MODE_NAMES, Side, cause_names
from .timing import percentiles_us


def summary_of(side: Side, status, lateness, compute, work, n_ticks: int, session, log_path) -> dict:
    """What a side reports at the end: ``ROLE.summary.json`` (timing, counters, causes)."""
    counters = {name: int(side.link.counters[j]) for j, name in enumerate(COUNTERS)}
    n = min(n_ticks, lateness.shape[0])
    clock = side.link.clock
    now = side.clock.now()
    return {
        "role": side.role,
        "scheduling": status.message,
        "fifo": status.fifo,
        "locked_memory": status.locked_memory,
        "ticks": int(n_ticks),
        "overruns": int(side.overruns),
        "lateness": percentiles_us(lateness[:n]),
        "compute": percentiles_us(compute[:n]),
        "work": percentiles_us(work[:n]),
        "mode": MODE_NAMES[side.mode],
        "entry_causes": cause_names(side.entry_causes),
        # the device's safety limit behind a 'device' cause (an arm's joint_limit_s), else ''
        "safety": getattr(side, "safety_cause", ""),
        "causes": cause_names(side.causes),
        "packets": counters,
        "handshake_rtt_s": session.rtt_s,
        "handshake_ignored": dict(session.counts),
        "peer_offset_s": session.peer_offset_s,
        "clock": {"offset_end_s": clock.offset(now), "drift_ppm": clock.slope * 1e6,
                  "offset_error_bound_s": clock.error_bound(now), "blocks": clock.n},
        "stale_after_s": side.stale_after_s,
        "outage_gap_s": side.outage_gap_s,
        "outages": side.outage_list(),
        "outages_total": int(side.n_outages),
        "log": str(log_path) if log_path is not None else None,
        "log_records": int(side.log.records) if side.log is not None else 0,
        "log_dropped": int(side.log.dropped) if side.log is not None else 0,
        "log_error": side.log.error if side.log is not None else "",
        "bad_values": int(side.link.bad_values),
        # a session of more than two peers: each link's counters, and which peer named what
        "links": {link.codec.peer: {name: int(link.counters[j]) for j, name in enumerate(COUNTERS)}
                  for link in side.links},
        "entry_peers": dict(side.entry_peers),
        # the longest gap between this side's ticks in the 0.2 s before the safe state: a
        # cause that coincides with one beyond the stale limit may be a stall of the machine
        "stall_before_safe_s": (None if math.isnan(side.late_before_safe_s)
                                else side.late_before_safe_s),
        "machine_stall_at_cause": bool(side.late_before_safe_s > side.stale_after_s),
    }


def format_summary(s: dict) -> str:
    """A short human-readable report of a summary."""
    lat, comp = s["lateness"], s["compute"]
    p = s["packets"]
    drops = {k: v for k, v in p.items() if v and k not in ("rx_datagrams", "rx_newest", "tx_packets")}
    outages = s.get("outages", [])
    shown = "; ".join(
        f"at {o['start_s']:.3f} s for {o['length_s'] * 1e3:.0f} ms, "
        + (f"{o['missed']} missed" if o["missed"] is not None else "not recovered")
        for o in outages[:5]) + ("; …" if len(outages) > 5 else "")
    ignored = {k: v for k, v in s.get("handshake_ignored", {}).items() if v}
    dev = s.get("device")
    dev_line = [] if not dev else [
        f"  device {dev['kind']} {dev['ids']}: bus time p50 {dev['bus_time']['p50_us']:.0f} µs, "
        f"p99 {dev['bus_time']['p99_us']:.0f} µs, max {dev['bus_time']['max_us']:.0f} µs; "
        + (f"device: {', '.join(dev['causes'])} ({dev['fault']})" if dev["causes"] else "no fault")
        + ("" if dev["torque_off_acknowledged"] else "; TORQUE OFF NOT ACKNOWLEDGED")]
    return "\n".join([
        f"{s['role']}: {s['ticks']} ticks, {s['overruns']} overruns; {s['scheduling']}",
        f"  lateness p50 {lat['p50_us']:.1f} µs, p99 {lat['p99_us']:.1f} µs, "
        f"p99.9 {lat['p99.9_us']:.1f} µs, max {lat['max_us']:.1f} µs",
        f"  controller+observer compute p50 {comp['p50_us']:.1f} µs, p99 {comp['p99_us']:.1f} µs",
        f"  packets: sent {p['tx_packets']}, received {p['rx_datagrams']}, used {p['rx_newest']}; "
        + (", ".join(f"{k} {v}" for k, v in drops.items()) or "nothing dropped"),
        f"  outages (no new data for > {s.get('outage_gap_s', 0) * 1e3:.0f} ms): "
        + (f"{s.get('outages_total', 0)}: {shown}" if outages else "none"),
        *([f"  from {peer}: used {c['rx_newest']}; "
           + (", ".join(f"{k} {v}" for k, v in c.items() if v and k not in (
               "rx_datagrams", "rx_newest", "tx_packets")) or "nothing dropped")
           for peer, c in s.get("links", {}).items()] if len(s.get("links", {})) > 1 else []),
        *(["  named by the link with " + "; ".join(
            f"{peer}: {', '.join(causes)}" for peer, causes in s["entry_peers"].items())]
          if len(s.get("links", {})) > 1 and s.get("entry_peers") else []),
        *(["  ignored while waiting for the peer: "
           + ", ".join(f"{k} {v}" for k, v in ignored.items())] if ignored else []),
        f"  ended {s['mode']}: " + (", ".join(s["entry_causes"]) or "-")
        + (f" ({s['safety']})" if s.get("safety") else "")
        + (f"; device: {', '.join(dev['causes'])}" if dev and dev["causes"] else "")
        + (f"; log {s['log']} ({s['log_records']} records)" if s["log"] else ""),
        *dev_line,
        *([f"  this side's own ticks stalled {s['stall_before_safe_s'] * 1e3:.0f} ms just before "
           "the safe state: on a machine where both processes stall together that is a stall "
           "of the machine, not only the peer or the network (docs/realtime.md, stale limit)"]
          if s.get("machine_stall_at_cause") else []),
        *([f"  log: {s['log_error']}"] if s.get("log_error") else []),
    ])
