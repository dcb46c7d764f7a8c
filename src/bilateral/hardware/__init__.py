"""Real devices behind the real-time loop: Dynamixel servos and CAN MIT-mode motors.

``--device dynamixel:PORT?ids=1&baud=4000000`` and ``--device can:CHANNEL?ids=1``
(or a device TOML file) select a backend (:mod:`.spec`); :mod:`.emulators`
speaks the same protocols over a pseudo-terminal and python-can's virtual bus
and moves like the project's plant, so that every backend is tested without
the hardware. See docs/hardware.md.
"""
