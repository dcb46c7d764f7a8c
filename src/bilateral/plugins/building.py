"""What ``worlds/teleop.py`` needs of the plug-ins while a variant of it is built.

The package's own ``teleop`` world has no plug-ins: :data:`BUILDING` is empty while it is
imported, and :func:`teleop_plugins` returns nothing (its layout, code and golden digests
stay as they are). :mod:`bilateral.plugins.teleop_world` builds a *variant* of the world
module for a set of loaded plug-ins by executing the world's file again under another
module name with :data:`BUILDING` set: the variant appends one parameter band per plug-in
to ``P`` and the plug-ins' records to the scheme selection, so their laws are inlined into
the same vectorised sample loop as the built-in ones (no Python call per sample).
"""

from __future__ import annotations

import dataclasses

import numpy as np

# the plug-ins of the variant being built (set by plugins.teleop_world around the import)
BUILDING: tuple = ()


def _wrapped(law, start: int, name: str):
    """``law`` with ``c`` bound to the plug-in band's first row ``start`` (a constant, as the
    built-in laws' controller band is), in the house's law signature."""
    from numba import njit

    from ..controllers.teleop.scheme import LAW_ARGS

    args = ", ".join(LAW_ARGS)
    call = ", ".join(str(start) if a == "c" else a for a in LAW_ARGS)
    namespace = {"law": law}
    source = f"def {name}({args}):\n    return law({call})"
    exec(compile(source, f"<plug-in {name}>", "exec"), namespace)  # noqa: S102
    return njit(inline="always")(namespace[name])


def teleop_plugins(layout) -> tuple[tuple, tuple, tuple]:
    """``(plugins, bands, records)`` of the variant being built; three empty tuples otherwise.

    Each plug-in gets the band ``plugin_<k>`` of its parameter fields at the end of ``P``
    (``layout``), and a :class:`~bilateral.controllers.teleop.scheme.Scheme` record whose
    laws read that band.
    """
    from ..controllers.teleop.scheme import Scheme
    from ..layout import declare
    from .registry import SchemePlugin

    schemes = tuple(p for p in BUILDING if isinstance(p, SchemePlugin))
    bands, records = [], []
    for k, plugin in enumerate(schemes):
        names = [f.name for f in dataclasses.fields(plugin.params)]
        band = layout.add(f"plugin_{k}", declare(f"plug-in {plugin.ref}", *names))
        bands.append(band)
        records.append(Scheme(
            name=plugin.ref, title=plugin.title, fields=(), linear=plugin.linear, gain_labels=(),
            master=_wrapped(plugin.master, band.start, f"plugin_{k}_master"),
            slave=_wrapped(plugin.slave, band.start, f"plugin_{k}_slave")))
    return schemes, tuple(bands), tuple(records)


def kind_plugins() -> tuple:
    """The environment laws and operator models of the variant being built (``BUILDING``'s
    plug-ins that are not schemes; ``plugins/kinds.py``), in their order; none otherwise."""
    from .registry import SchemePlugin

    return tuple(p for p in BUILDING if not isinstance(p, SchemePlugin))


def pack_plugins(col: np.ndarray, sc, scheme_row: int, first_code: int, plugins: tuple,
                 bands: tuple) -> None:
    """The scheme code and the plug-in's parameter band of one scenario's column ``col``.

    A built-in scheme leaves ``col`` as ``pack_teleop`` made it; a plug-in's code is
    ``first_code + k`` (after the built-in records), its band its section's values.
    """
    scheme = sc.controller.scheme
    for k, (plugin, band) in enumerate(zip(plugins, bands, strict=True)):
        if plugin.ref == scheme:
            col[scheme_row] = float(first_code + k)
            section = sc.sections.get(plugin.name) or plugin.params()
            col[band.start:band.stop] = [getattr(section, f.name) for f in dataclasses.fields(section)]
            return
    if col[scheme_row] < 0:
        raise ValueError(f"controller.scheme {scheme!r}: a plug-in this world was not built for")
