"""Real time over a real network: two processes, a 1 kHz loop each, authenticated UDP.

The master and the slave run the simulator's estimator and controller kernels
one sample at a time (:mod:`bilateral.devices`, :mod:`bilateral.controllers`),
each in its own periodic loop, and exchange one packet per tick. Layers, from
the wire up:

``packets``      the versioned, MAC-authenticated packet format
``transport``    non-blocking UDP, and an in-memory pair for tests
``link``         drain, check, emulated network delay/loss, replay window, newest packet
``window``       the emulator's store and the replay window (compiled kernels)
``clock``        the peer's clock offset and drift, tracked from echoed timestamps
``handshake``    same configuration and period, clock offset, common start time
``devices``      the device interface and the simulated backend (the plant models)
``controllers``  per-side step objects wrapping the controller kernels
``side``         one tick: safety (watchdog, e-stop, safe hold), control, actuation, log
``timing``       absolute-deadline waiting, SCHED_FIFO and locked memory, statistics
``log``          durable fixed-size binary run logs, and their reader
``trajectory``   logs → :class:`~bilateral.sim.trajectory.Trajectory`
``run``          one side from warm-up to report (``bilateral rt master|slave``)

See ``docs/realtime.md``.
"""
