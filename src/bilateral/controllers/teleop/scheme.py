"""The record of one teleoperation scheme: what the rest of the house needs to know about it.

Each scheme's block file (:mod:`.pp`, :mod:`.pf`, :mod:`.fourch`, :mod:`.wave`,
:mod:`.tdpa`) declares its :class:`Scheme` beside its laws; :mod:`.params` collects them
in :data:`~.params.RECORDS`, whose order gives each scheme its code (the value of the
``scheme`` parameter row the compiled loop selects on). Everything else is derived
from the records: ``controller.scheme``'s choices, which fields belong to which scheme
(opt-in: a field no record names, and not in :data:`COMMON_FIELDS`, belongs to no
scheme, and a test says so), which schemes have a linear loop (``bilateral
stability``'s exact margins), and the labels of the gains in printed reports.
"""

from __future__ import annotations

from dataclasses import dataclass

# the fields of TeleopParams every scheme has: the choice itself and the devices' set-up
# (force measurement, DOB inner loop), not a law's gain; declared here, not implied
COMMON_FIELDS = ("scheme", "force_source", "dob_enabled")


@dataclass(frozen=True)
class Scheme:
    """One scheme of the ``teleop`` world.

    Attributes
    ----------
    name : str
        Its value of ``controller.scheme``.
    title : str
        What it is, in a few words (``controller.scheme``'s doc).
    fields : tuple of str
        The fields of ``TeleopParams`` it owns, besides :data:`COMMON_FIELDS`: only these
        may be set away from their defaults under it, and ``bilateral show`` prints only
        these (and the common ones) for it.
    linear : bool
        Whether its loop is linear once the plants' nonlinear parts are removed, so that
        ``bilateral stability`` gives exact delay margins (``analysis/teleop_loop.py``).
    gain_labels : tuple of (str, str)
        ``(field, label)`` of the gains printed in reports (``bilateral stability``), in
        this order, each with the field's unit.
    """

    name: str
    title: str
    fields: tuple[str, ...]
    linear: bool
    gain_labels: tuple[tuple[str, str], ...]

    def __post_init__(self) -> None:
        for field, _label in self.gain_labels:
            if field not in self.fields:
                raise ValueError(f"scheme {self.name!r}: gain label of {field!r}, a field it does not own")

    def owns(self, field: str) -> bool:
        """Whether ``controller.<field>`` belongs to this scheme (its own or a common field)."""
        return field in self.fields or field in COMMON_FIELDS
