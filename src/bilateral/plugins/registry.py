"""The plug-in schemes of the ``teleop`` world: loaded from the user's module, checked, kept.

A plug-in scheme is a :class:`SchemePlugin` that a user's module defines at module level
(``mylab/laws.py: pd_plus = SchemePlugin(...)``). A scenario names it by its reference
``"mylab.laws:pd_plus"`` in ``controller.scheme`` (TOML, ``--set``, ``compare
--schemes``), or Python passes the object to :func:`load` (or ``bl.plugins.load``). It is
loaded once per process (:func:`load`): imported, its laws' signatures checked, each law
compiled and called once on a resting state (a law numba cannot type, one that returns
the wrong shape or a non-finite force is refused here, in one line naming the module and
function), and its parameter dataclass registered as a section of the ``teleop`` world
named after the plug-in (``[pd_plus]``).

The laws have the signature of the built-in schemes' laws
(:data:`bilateral.controllers.teleop.scheme.LAW_ARGS`)::

    law(p, c, s, i, st, x, v, f_own, x_rx, v_rx, a_rx, f_rx, w_rx, friction_rx) -> (f, wave_out)

with ``c`` the first row of the plug-in's **own** parameter band: its parameters are
``p[c + j, i]``, ``j`` the field's place in its dataclass (:func:`rows`). The world that
runs them is :mod:`bilateral.plugins.teleop_world`.

This module imports nothing of the worlds at import time (``controllers/teleop/params.py``
imports it for ``controller.scheme``'s choices); registering a section imports the world
when a plug-in loads.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError

# the loaded plug-ins, by reference, in loading order (the order is their scheme code's)
LOADED: dict[str, SchemePlugin] = {}
# the loaded plug-ins of the other kinds (an environment law, an operator model, a controller
# of the network world: plugins/kinds.py), by reference; each has ``key``, the field naming it
KINDS_LOADED: dict[str, object] = {}


@dataclass(frozen=True)
class SchemePlugin:
    """A teleoperation scheme from the user's own module.

    Attributes
    ----------
    name : str
        Its section's name (``[name]`` holds its parameters): a Python identifier, not
        one of the ``teleop`` world's sections.
    title : str
        What it is, in a few words.
    params : type
        A frozen dataclass of :class:`bilateral.parameters.Params` whose fields are all
        floats declared with :func:`bilateral.parameters.param` (unit, range, source);
        field ``j`` is row ``c + j`` of the laws' parameter band.
    master, slave : numba functions
        ``@njit(inline="always")`` laws of the signature in the module docstring.
    linear : bool
        Whether its loop is linear (then ``bilateral stability`` gives exact margins).
    gain_labels : tuple of (str, str)
        ``(field, label)`` of the gains printed in reports, fields of ``params``.
    """

    name: str
    title: str
    params: type
    master: Callable
    slave: Callable
    linear: bool = False
    gain_labels: tuple[tuple[str, str], ...] = ()
    #: set by :func:`load`: the reference ``module:attribute`` it was loaded as
    ref: str = ""
    #: set by :func:`load`: a digest of the source files its laws come from
    source_digest: str = ""


def rows(params: type) -> tuple[int, ...]:
    """The offsets ``0, 1, ..`` of a plug-in's parameter fields, in declaration order:
    ``KP, KD = rows(MyParams)``, then ``p[c + KP, i]`` in a law."""
    return tuple(range(len(dataclasses.fields(params))))


def is_reference(value) -> bool:
    """Whether ``value`` reads as a plug-in reference ``package.module:attribute``."""
    if not (isinstance(value, str) and value.count(":") == 1):
        return False
    module, attr = value.split(":")
    return attr.isidentifier() and all(part.isidentifier() for part in module.split("."))


class SchemeChoices(tuple):
    """``controller.scheme``'s choices: the built-in schemes, and any plug-in reference,
    which is loaded (and so checked) when first tested for membership."""

    def __contains__(self, value) -> bool:
        if tuple.__contains__(self, value):
            return True
        if is_reference(value):
            self._load(value)
            return True
        return False

    def _load(self, value) -> None:
        load(value)


class ReferenceChoices(SchemeChoices):
    """The choices of a field that names a plug-in of another kind (``environment.model``,
    ``operator.model``, ``controller.law``): the built-in names, and a reference that the
    loader registered for ``key`` (:data:`KEY_LOADERS`, ``plugins/kinds.py``) loads."""

    def __new__(cls, builtins, key: str):
        self = super().__new__(cls, builtins)
        self.key = key
        return self

    def _load(self, value) -> None:
        KEY_LOADERS[self.key](value)


def _fail(where: str, message: str) -> ConfigError:
    return ConfigError(f"plug-in {where}", message)


def _source_digest(plugin, module, laws=None) -> str:
    """sha256 of the source of the plug-in's module and of its laws' modules (the compile key).

    Keyed on the module names and the files' text, not on where they lie: the same package
    in another folder (a test's temporary one, a notebook's) finds the same compiled loop.
    """
    import hashlib
    import sys

    h = hashlib.sha256()
    modules = {module.__name__: module}
    for law in laws if laws is not None else (plugin.master, plugin.slave):
        name = getattr(getattr(law, "py_func", law), "__module__", None)
        if name in sys.modules:
            modules[name] = sys.modules[name]
    for name in sorted(modules):
        path = inspect.getsourcefile(modules[name])
        h.update(name.encode() + b"\0")
        h.update(Path(path).read_bytes() if path else b"")
    return h.hexdigest()[:16]


def _check_params(where: str, params) -> None:
    from ..parameters import Params

    if not (isinstance(params, type) and dataclasses.is_dataclass(params) and issubclass(params, Params)):
        raise _fail(where, "params must be a frozen dataclass of bilateral.parameters.Params")
    for f in dataclasses.fields(params):
        if not isinstance(f.default, float) or "lo" not in f.metadata:
            raise _fail(where, f"params field {f.name!r} must be a float declared with param(...)")


def _check_law(where: str, law, n_params: int) -> None:
    """The law's argument names and a call on a resting state (compiles it alone, once)."""
    from ..controllers.teleop.scheme import LAW_ARGS

    py = getattr(law, "py_func", None)
    if py is None or not hasattr(law, "compile"):
        raise _fail(where, "not a numba function (decorate it with @njit(inline='always'))")
    names = tuple(inspect.signature(py).parameters)
    if names != LAW_ARGS:
        raise _fail(where, f"signature ({', '.join(names)}); expected ({', '.join(LAW_ARGS)})")
    from numba import njit

    p = np.zeros((n_params + 1, 1))
    s = np.zeros((4, 1))
    try:
        # with the loops' error model: a division by zero gives inf or nan, as it would there
        out = njit(error_model="numpy")(py)(p, 0, s, 0, 0, *([0.0] * 9))
    except Exception as err:  # numba's typing errors run over many lines: the first says what
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise _fail(where, f"does not compile or run: {first}") from None
    if not (isinstance(out, tuple) and len(out) == 2):
        raise _fail(where, f"returns {type(out).__name__}; expected a tuple (force_n, wave_out)")
    if not all(isinstance(v, float) and math.isfinite(v) for v in out):
        raise _fail(where, f"returns {out!r} at rest; expected two finite floats")


def load(ref) -> SchemePlugin:
    """Load (once) and check the plug-in named ``ref`` (``"module:attribute"``), or a
    :class:`SchemePlugin` passed from Python (then its reference is its module's and
    name, and the module must be importable by that name in worker processes)."""
    if isinstance(ref, SchemePlugin):
        given = ref
        ref = given.ref or _reference_of(given)
        if ref in LOADED:
            return LOADED[ref]
        module = importlib.import_module(ref.split(":")[0])
        plugin = given
    else:
        if ref in LOADED:
            return LOADED[ref]
        module, plugin = resolve(ref, "controller.scheme", SchemePlugin)
    _check_params(ref, plugin.params)
    if not plugin.name.isidentifier():
        raise _fail(ref, f"name {plugin.name!r} is not an identifier (it names the section)")
    for field, _label in plugin.gain_labels:
        if field not in {f.name for f in dataclasses.fields(plugin.params)}:
            raise _fail(ref, f"gain label of {field!r}, not a field of its params")
    n = len(dataclasses.fields(plugin.params))
    for side in ("master", "slave"):
        law = getattr(plugin, side)
        _check_law(f"{ref} ({_module_of_law(law)}.{getattr(law, '__name__', side)})", law, n)
    plugin = dataclasses.replace(plugin, ref=ref, source_digest=_source_digest(plugin, module))
    _register_section(plugin)
    LOADED[ref] = plugin
    return plugin


def resolve(ref, field: str, cls: type):
    """``(module, object)`` the reference ``ref`` names, an instance of ``cls``; a one-line
    refusal naming ``field`` (not a reference) or the module and attribute otherwise. Every
    kind of plug-in is imported here."""
    if not is_reference(ref):
        raise ConfigError(field, f"{ref!r} is not a plug-in reference", "'package.module:attribute'")
    mod_name, attr = ref.split(":")
    try:
        module = importlib.import_module(mod_name)
    except Exception as err:
        raise _fail(ref, f"module {mod_name!r} cannot be imported: {type(err).__name__}: "
                    f"{str(err).splitlines()[0] if str(err) else ''}") from None
    if not hasattr(module, attr):
        raise _fail(ref, f"module {mod_name!r} has no attribute {attr!r}")
    obj = getattr(module, attr)
    if not isinstance(obj, cls):
        raise _fail(ref, f"{mod_name}.{attr} is {type(obj).__name__}, not a "
                    f"bilateral.plugins.{cls.__name__}")
    return module, obj


def _reference_of(plugin: SchemePlugin) -> str:
    """``module:attribute`` of a plug-in passed as an object: the module of its master law
    and the name it has there (a worker process imports it by that reference)."""
    name = getattr(getattr(plugin.master, "py_func", plugin.master), "__module__", None)
    module = importlib.import_module(name) if name else None
    attr = next((k for k, v in vars(module).items() if v is plugin), None) if module else None
    if attr is None:
        raise _fail(plugin.name, "a plug-in passed from Python must be a module-level name of an "
                    "importable module (worker processes import it by 'module:attribute')")
    return f"{name}:{attr}"


def _module_of_law(law) -> str:
    return getattr(getattr(law, "py_func", law), "__module__", "?")


# the section tables of the worlds that take plug-in schemes: the teleop world attaches its own
# when it is imported (attach_sections), so this layer never imports a world
_SECTION_TABLES: list[dict] = []


def attach_sections(table: dict) -> None:
    """A world's ``SECTIONS``: every loaded plug-in's section now, and each one loaded later."""
    for plugin in LOADED.values():
        _check_section(table, plugin)
    for plugin in LOADED.values():
        table[plugin.name] = plugin.params
    _SECTION_TABLES.append(table)


def _check_section(table: dict, plugin: SchemePlugin) -> None:
    have = table.get(plugin.name)
    if have is not None and have is not plugin.params:
        raise _fail(plugin.ref, f"name {plugin.name!r} is already a section of the teleop world")


def _register_section(plugin: SchemePlugin) -> None:
    for table in _SECTION_TABLES:  # every check before any change
        _check_section(table, plugin)
    for table in _SECTION_TABLES:
        table[plugin.name] = plugin.params


def plugin(ref: str) -> SchemePlugin:
    """The loaded plug-in ``ref`` (loaded now if it is not yet)."""
    return LOADED[ref] if ref in LOADED else load(ref)


# the keys whose value may name a plug-in (read before the sections that depend on them), and
# each one's loader (plugins/kinds.py adds the other kinds' when it is imported)
KEY_LOADERS: dict[str, Callable] = {"controller.scheme": load}
PLUGIN_KEYS = ("controller.scheme",)


def preload(changes: dict) -> None:
    """Load the plug-ins named in ``changes`` (dotted keys, as ``--set`` gives them, or a
    parsed TOML's nested tables), so that their sections exist before the scenario that
    names them is read."""
    for key, loader in KEY_LOADERS.items():
        head, _, name = key.partition(".")
        value = changes.get(key)
        if value is None and isinstance(changes.get(head), dict):
            value = changes[head].get(name)
        if is_reference(value):
            loader(value)
        # per device (the multilateral world's environment.2.model, [operator.1] tables)
        for given, value in changes.items():
            parts = given.split(".")
            if len(parts) == 3 and parts[0] == head and parts[1].isdigit() and parts[2] == name:
                if is_reference(value):
                    loader(value)
        if isinstance(changes.get(head), dict):
            for index, table in changes[head].items():
                if str(index).isdigit() and isinstance(table, dict) and is_reference(table.get(name)):
                    loader(table[name])


def plugin_record(ref: str):
    """The :class:`~bilateral.controllers.teleop.scheme.Scheme` a plug-in stands for outside
    its world variant: it owns only the common fields (its gains are its own section's), and
    its laws are the user's (the variant binds their band, ``plugins/building.py``)."""
    from ..controllers.teleop.scheme import Scheme

    pl = plugin(ref)
    return Scheme(name=pl.ref, title=pl.title, fields=(), linear=pl.linear, gain_labels=(),
                  master=pl.master, slave=pl.slave)


def _loaded_keyed():
    """``(plugin, key, what)`` of every loaded plug-in: the field that chooses it, its kind."""
    for p in LOADED.values():
        yield p, "controller.scheme", "scheme"
    for p in KINDS_LOADED.values():
        yield p, p.key, p.what


def _chosen(sections: dict, key: str):
    head, _, name = key.partition(".")
    return getattr(sections.get(head), name, None)


def _chooses(sections: dict, key: str, ref: str) -> bool:
    """Whether ``key`` names ``ref``: its one section's field, or in a world with one such
    section per device (the multilateral world's ``[environment.j]``, ``[operator.i]``) any's."""
    head, _, name = key.partition(".")
    if head in sections:
        return getattr(sections[head], name, None) == ref
    return any(getattr(obj, name, None) == ref for section, obj in sections.items()
               if section.partition(".")[0] == head and section.partition(".")[2].isdigit())


def unused_plugin_section(sections: dict, section: str) -> bool:
    """Whether ``section`` is a loaded plug-in's that the scenario does not choose
    (``Scenario.to_dict`` leaves it out, so that its TOML loads where the plug-in is not)."""
    return any(p.name == section and not _chooses(sections, key, p.ref) for p, key, _ in _loaded_keyed())


def drop_unused_plugin_sections(resolved: dict, given: dict) -> None:
    """Remove from a scenario's ``resolved`` sections the plug-ins' that its scheme does not
    choose; one ``given`` away from its defaults is refused (one line), as a field of another
    scheme is."""
    if not LOADED and not KINDS_LOADED:
        return
    for p, key, what in list(_loaded_keyed()):
        chosen = _chosen(resolved, key)
        if p.name not in resolved or _chooses(resolved, key, p.ref):
            continue
        section = resolved.pop(p.name)
        if p.name in given and section != p.params():
            raise ConfigError(p.name, f"is the section of the plug-in {what} {p.ref!r}; "
                              f"{key} is {chosen!r}", f"set it only with {key} = {p.ref!r}")
