"""Network channels between master and slave: delay models and the in-loop channel."""

from .delay import DelayParams, PacketSchedule, arrival_ticks, newest_by_tick, packet_schedule

__all__ = ["DelayParams", "PacketSchedule", "arrival_ticks", "newest_by_tick", "packet_schedule"]
