"""Real time over a real network: two processes, a 1 kHz loop each, authenticated UDP.

The master and the slave run their world's own step functions (the ones the
simulator's chunk loop calls: ``RT_SIDES`` of the world's module in ``bilateral.worlds``) on the
world's row layout with one column per axis, each in its own periodic loop, and
exchange one packet per tick carrying every axis. Layers, from the wire up:

``packets``      the versioned, MAC-authenticated packet format
``transport``    non-blocking UDP, and an in-memory pair for tests
``link``         drain, check, emulated network delay/loss, replay window, newest packet
``window``       the emulator's store and the replay window (compiled kernels)
``clock``        the peer's clock offset and drift, tracked from echoed timestamps
``handshake``    same configuration and period, clock offset, common start time
``devices``      the n-axis device interface and the simulated backend (the world's plant)
``worlds``       which worlds have a two-process form; a side's arrays in the world's layout
``side``         one tick: safety (watchdog, e-stop, safe hold), control, actuation, log
``timing``       absolute-deadline waiting, SCHED_FIFO and locked memory, statistics
``log``          durable fixed-size binary run logs, and their reader
``trajectory``   logs → :class:`~bilateral.sim.trajectory.Trajectory`
``run``          one side from warm-up to report (``bilateral rt master|slave``)

See ``docs/realtime.md``.
"""
