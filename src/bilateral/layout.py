"""Row layouts of the worlds: blocks declare their rows by name, a layout assembles the offsets.

Every world keeps its parameters in one array ``P`` of shape ``(N_P, B)`` and its
state in one array ``S`` of shape ``(N_S, B)`` (rows are fields, columns are batch
elements or axes: axis ``a`` of element ``b`` is column ``b * n + a``). Each block
(motor, device, controller, channel receiver, operator, wall, object, a world's
per-sample scratch values) owns a contiguous band of rows. A block declares the
names of its rows once (:func:`declare`); a world assembles its layout from those
declarations in one place::

    P_LAYOUT = Layout("bilateral parameters")
    MOTOR_M_P = P_LAYOUT.add("motor_m", MOTOR)   # MOTOR = declare("motor", "inv_mass", ...)
    DEV_M_P = P_LAYOUT.add("dev_m", devices.PARAMS)
    N_P = P_LAYOUT.size

:meth:`Layout.add` returns an immutable named tuple of absolute row numbers, one
field per declared row plus ``start`` and ``stop`` of the band, so the compiled
code writes ``s[DEV_M_S.x_prev, i]`` or hands ``DEV_M_P.start`` to a block kernel
that addresses its own rows relative to its start (``p[p0 + P_KN, b]``); packers
write ``col[span(DEV_M_P)] = ...``. Numba reads a global named tuple of ints as a
constant: ``DEV_M_S.x_prev`` compiles to the same machine code as the literal row
number (the worlds' vector chunks are instruction for instruction those of the
hand-numbered layouts they replaced).

A row declared as ``(name, width)`` is a sub-band of ``width`` rows (the
coefficients of a filter, or later one row per joint of a coupled multi-joint
device); its field is its first row.
"""

from __future__ import annotations

import keyword
from collections import namedtuple
from dataclasses import dataclass

# fields of every band besides the declared rows
_RESERVED = ("start", "stop")


@dataclass(frozen=True)
class Declaration:
    """The rows of one block, in order: names and widths (1 for a plain row).

    Attributes
    ----------
    block : str
        What the rows belong to (for error messages).
    names : tuple of str
    widths : tuple of int
    """

    block: str
    names: tuple[str, ...]
    widths: tuple[int, ...]

    @property
    def size(self) -> int:
        """Number of rows of the band."""
        return sum(self.widths)

    @property
    def offsets(self) -> tuple[int, ...]:
        """Each declared row's offset from the band's start, in declaration order."""
        out, row = [], 0
        for width in self.widths:
            out.append(row)
            row += width
        return tuple(out)

    def at(self, start: int, band: str | None = None):
        """The band placed at row ``start``: a named tuple of absolute rows plus ``start``/``stop``."""
        kind = namedtuple(_type_name(band or self.block), (*self.names, *_RESERVED))
        return kind(*(start + o for o in self.offsets), start, start + self.size)


def _type_name(name: str) -> str:
    """``"dev_m"`` -> ``"DevMRows"`` (a valid class name for any band or block name)."""
    words = "".join(c if c.isalnum() else " " for c in name).split()
    return "".join(w.capitalize() for w in words) + "Rows"


def _check_name(block: str, name: str, what: str) -> None:
    if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name) \
            or name.startswith("_"):
        raise ValueError(f"{block}: {what} {name!r} is not a plain identifier")


def declare(block: str, *rows: str | tuple[str, int]) -> Declaration:
    """Declare the rows of a block: each a name, or ``(name, width)`` for a sub-band.

    Raises
    ------
    ValueError
        For a name that is not a plain identifier, is ``start``/``stop``, is declared
        twice, or a width below 1.
    """
    names, widths = [], []
    for row in rows:
        name, width = (row, 1) if isinstance(row, str) else row
        _check_name(block, name, "row name")
        if name in _RESERVED:
            raise ValueError(f"{block}: row name {name!r} is reserved (every band has start/stop)")
        if name in names:
            raise ValueError(f"{block}: row {name!r} declared twice")
        if not isinstance(width, int) or isinstance(width, bool) or width < 1:
            raise ValueError(f"{block}: row {name!r} has width {width!r}; allowed: an integer >= 1")
        names.append(name)
        widths.append(width)
    if not names:
        raise ValueError(f"{block}: a block declares at least one row")
    return Declaration(block, tuple(names), tuple(widths))


class Layout:
    """The bands of one array (a world's ``P`` or ``S``), assembled in order, without gaps.

    Parameters
    ----------
    what : str
        What the array is (for error messages), e.g. ``"network state"``.
    """

    def __init__(self, what: str):
        self.what = what
        self.size = 0
        self.bands: dict[str, tuple] = {}

    def add(self, band: str, rows: Declaration):
        """Append the rows of a block as band ``band``; returns its named tuple of rows."""
        _check_name(self.what, band, "band name")
        if band in self.bands:
            raise ValueError(f"{self.what}: band {band!r} added twice")
        placed = rows.at(self.size, band)
        self.bands[band] = placed
        self.size = placed.stop
        return placed

    def rows(self, band: str, *names: str | tuple[str, int]):
        """A band of the world's own rows (scratch values, receivers): declared and added at once."""
        return self.add(band, declare(f"{self.what}: {band}", *names))

    def scalars(self, band: str, *names: str) -> tuple[int, ...]:
        """:meth:`rows` for single rows named one by one in the world: just their row numbers."""
        return tuple(self.rows(band, *names)[:-2])

    def table(self) -> list[tuple[str, int, int]]:
        """``(band, start, stop)`` of every band, in row order (for documentation and tests)."""
        return [(name, b.start, b.stop) for name, b in self.bands.items()]



def span(band) -> slice:
    """The rows of a band as a slice (``P[span(DEV_M_P)]``), for packing and initial state."""
    return slice(band.start, band.stop)
