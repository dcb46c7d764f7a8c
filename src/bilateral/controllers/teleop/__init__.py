"""The field's teleoperation schemes: one small block per scheme (issue 11, ``docs/schemes.md``).

Every law is a pure function of the quantities one side has at sample ``k``; the
``teleop`` world's loop (:mod:`bilateral.worlds.teleop`) calls them in its
fixed order. Conventions, shared by all the blocks:

* positions ``x``, velocities ``v``, accelerations ``a`` along +x, measured (encoder,
  velocity filter, its backward difference); ``_d`` marks a value as received over
  the network (delayed);
* ``f_h``: the operator's force on the master (+x pushes the handle forward);
  ``f_e``: the force the slave exerts on the environment (the wall's reaction,
  >= 0 in contact);
* a law returns the force its device's motor is to apply, +x, N.

Blocks: :mod:`.pp`, :mod:`.pf`, :mod:`.fourch`, :mod:`.wave`, :mod:`.tdpa` (the
passivity observer and controller, which the loop runs on every scheme and
applies only under ``tdpa``), each with its record ``SCHEME`` (:class:`.scheme.Scheme`:
its fields, whether it is linear, its gains' labels); parameters and the registry of
records (:data:`.params.RECORDS`) in :mod:`.params`.
"""

from .params import RECORDS, SCHEMES, TeleopParams

__all__ = ["RECORDS", "SCHEMES", "TeleopParams"]
