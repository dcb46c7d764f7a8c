"""Protocol emulators that move like the project's plant (for tests and for users without hardware).

:mod:`.dynamixel_pty` answers Protocol 2.0 on a pseudo-terminal that the
official SDK opens as its serial port; :mod:`.mit_can` answers MIT-mode frames
on python-can's virtual bus. Both step :class:`.plant.PlantAxis`, the
simulator's own plant (``motor_substep``: inertia, Karnopp friction and
stiction, the drive's current limit; the hand on the master, the wall on the
slave), and quantise its position to the encoder's counts.
"""
