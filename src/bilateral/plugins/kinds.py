"""The other kinds of plug-in: an environment force law, an operator model, a network controller.

Beside the teleop world's schemes (:mod:`bilateral.plugins.registry`), three blocks of the
``network`` world can come from the user's own module, each named by its reference
``"package.module:attribute"`` in the field that names the built-in block:

- ``environment.model``: an :class:`EnvironmentPlugin`, beside the contact models
  (``'linear'``, ``'hunt-crossley'``, ``'layered'``: plants/environment.py);
- ``operator.model``: an :class:`OperatorPlugin`, beside the hand's spring-damper
  (``'impedance'``: plants/operator.py);
- ``controller.law``: a :class:`NetworkControllerPlugin`, beside the thesis's network DOB
  and PD (``'thesis'``, eqs 56-65: controllers/network_position.py).

Each is loaded once per process by the same loader as a scheme (:func:`registry.resolve`:
imported, its ``param(...)`` dataclass checked, each law's argument names compared with its
signature below and the law compiled and called once on a resting state; refused in one
line naming the module and function), and its dataclass becomes the network world's section
named after it. The laws are inlined into a variant of the world's compiled loop
(:mod:`bilateral.plugins.network_world`). Signatures (``c``: the first row of the plug-in's
own parameter band, field ``j`` is ``p[c + j, i]``; ``i`` the batch lane)::

    environment law(p, c, i, penetration_m, velocity_m_s) -> force_n
    operator    law(p, c, i, x_int, v_int, x, v) -> force_n
    controller  master(p, c, s, st, i, x_m, v_m, x_d, v_d, period_s, mass_n_kg,
                       force_constant_n_per_a) -> (i_c, x_hat, v_hat)
                slave(p, c, i, i_rx, x, v, mass_n_kg, force_constant_n_per_a) -> a_ref

The environment's force pushes the slave towards -x (the package keeps it push-only: 0
unless the penetration and the force are positive, as the built-in models); the operator's
is the hand's force on the master, +x, without its mass (``operator.hand_mass_kg`` moves
with the master as for the built-in hand); the master law returns the current sent, A, and
its estimate of the slave, ``st`` the first row of its own state band (``state`` names);
the slave law the slave's acceleration reference, m/s^2 (stateless: it also drives the
virtual slave of the model-following compensation).
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..errors import ConfigError
from . import registry

ENVIRONMENT_ARGS = ("p", "c", "i", "penetration_m", "velocity_m_s")
OPERATOR_ARGS = ("p", "c", "i", "x_int", "v_int", "x", "v")
MASTER_ARGS = ("p", "c", "s", "st", "i", "x_m", "v_m", "x_d", "v_d", "period_s", "mass_n_kg",
               "force_constant_n_per_a")
SLAVE_ARGS = ("p", "c", "i", "i_rx", "x", "v", "mass_n_kg", "force_constant_n_per_a")


@dataclass(frozen=True)
class EnvironmentPlugin:
    """An environment force law from the user's module (``environment.model = "pkg.mod:name"``).

    Attributes
    ----------
    name : str
        Its section's name (``[name]`` holds its parameters): an identifier.
    title : str
        What it is, in a few words.
    params : type
        A frozen :class:`bilateral.parameters.Params` dataclass of float fields declared with
        :func:`~bilateral.parameters.param`; field ``j`` is ``p[c + j, i]``.
    law : numba function
        ``law(p, c, i, penetration_m, velocity_m_s) -> force_n``, ``@njit(inline="always")``:
        the force on the slave towards -x at the penetration ``x_s - x_w`` (m) and its rate (m/s).
    """

    name: str
    title: str
    params: type
    law: Callable
    ref: str = ""
    source_digest: str = ""
    key: ClassVar[str] = "environment.model"
    what: ClassVar[str] = "environment"

    def laws(self) -> tuple[tuple[Callable, tuple[str, ...]], ...]:
        return ((self.law, ENVIRONMENT_ARGS),)


@dataclass(frozen=True)
class OperatorPlugin:
    """An operator model from the user's module (``operator.model = "pkg.mod:name"``).

    Attributes
    ----------
    name, title, params
        As :class:`EnvironmentPlugin`'s.
    law : numba function
        ``law(p, c, i, x_int, v_int, x, v) -> force_n``: the hand's force on the master, +x
        (N), from the intended motion and the master's position and velocity; the hand's mass
        (``operator.hand_mass_kg``) moves with the master, as the built-in hand's.
    """

    name: str
    title: str
    params: type
    law: Callable
    ref: str = ""
    source_digest: str = ""
    key: ClassVar[str] = "operator.model"
    what: ClassVar[str] = "operator"

    def laws(self):
        return ((self.law, OPERATOR_ARGS),)


@dataclass(frozen=True)
class NetworkControllerPlugin:
    """A controller of the ``network`` world from the user's module (``controller.law``).

    Attributes
    ----------
    name, title, params
        As :class:`EnvironmentPlugin`'s.
    master : numba function
        ``master(p, c, s, st, i, x_m, v_m, x_d, v_d, period_s, mass_n_kg,
        force_constant_n_per_a) -> (i_c, x_hat, v_hat)``: from the master's measured
        position and velocity and the slave's as received (delayed), the current to send
        (A) and the estimate of the slave (m, m/s); its own state is ``s[st + j, i]``.
        ``period_s`` is the sample period, ``mass_n_kg``, ``force_constant_n_per_a`` the
        nominal model the devices' DOBs use (``[estimators]``).
    slave : numba function
        ``slave(p, c, i, i_rx, x, v, mass_n_kg, force_constant_n_per_a) -> a_ref``: the
        slave's acceleration reference (m/s^2) from the current received and its own
        position and velocity; its DOB adds the disturbance compensation. Stateless.
    state : tuple of str
        The names of the master law's state rows (0 at the start).
    """

    name: str
    title: str
    params: type
    master: Callable
    slave: Callable
    state: tuple[str, ...] = ()
    ref: str = ""
    source_digest: str = ""
    key: ClassVar[str] = "controller.law"
    what: ClassVar[str] = "controller"

    def laws(self):
        return ((self.master, MASTER_ARGS), (self.slave, SLAVE_ARGS))


KINDS = (EnvironmentPlugin, OperatorPlugin, NetworkControllerPlugin)


def _resting_call(law, args: tuple[str, ...], n_params: int, n_state: int):
    """The law compiled alone (the loops' error model) and called on a resting state: zero
    motion, zero parameters, the default sample period and nominal model."""
    from numba import njit

    from ..devices import EstimatorParams

    est = EstimatorParams()
    values = {"p": np.zeros((n_params + 1, 1)), "s": np.zeros((n_state + 1, 1)), "c": 0, "st": 0,
              "i": 0, "period_s": 1e-3, "mass_n_kg": est.nominal_mass_kg,
              "force_constant_n_per_a": est.nominal_force_constant_n_per_a}
    py = law.py_func
    return njit(error_model="numpy")(py)(*(values.get(a, 0.0) for a in args))


def _check_law(where: str, law, args: tuple[str, ...], n_out: int, n_params: int, n_state: int) -> None:
    py = getattr(law, "py_func", None)
    if py is None or not hasattr(law, "compile"):
        raise registry._fail(where, "not a numba function (decorate it with @njit(inline='always'))")
    names = tuple(inspect.signature(py).parameters)
    if names != args:
        raise registry._fail(where, f"signature ({', '.join(names)}); expected ({', '.join(args)})")
    try:
        out = _resting_call(law, args, n_params, n_state)
    except Exception as err:  # numba's typing errors run over many lines: the first says what
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise registry._fail(where, f"does not compile or run: {first}") from None
    values = out if n_out > 1 else (out,)
    expected = f"a tuple of {n_out} floats" if n_out > 1 else "a float"
    if n_out > 1 and not (isinstance(out, tuple) and len(out) == n_out):
        raise registry._fail(where, f"returns {type(out).__name__}; expected {expected}")
    if not all(isinstance(v, float) for v in values):
        raise registry._fail(where, f"returns {type(out).__name__}; expected {expected}")
    if not all(math.isfinite(v) for v in values):
        raise registry._fail(where, f"returns {out!r} at rest; expected {expected}, finite")


def law_name(law) -> str:
    """``module.function`` of a law (what a refusal names)."""
    py = getattr(law, "py_func", law)
    return f"{getattr(py, '__module__', '?')}.{getattr(py, '__name__', '?')}"


def _loader(cls: type) -> Callable:
    def load_kind(ref):
        if isinstance(ref, cls):
            given = ref
            ref = given.ref or _reference_of(given)
        if ref in registry.KINDS_LOADED:
            loaded = registry.KINDS_LOADED[ref]
            if not isinstance(loaded, cls):  # loaded before for another field: not this kind
                raise registry._fail(ref, f"{ref.replace(':', '.')} is {type(loaded).__name__}, not a "
                                     f"bilateral.plugins.{cls.__name__}")
            return loaded
        module, plugin = registry.resolve(ref, cls.key, cls)
        registry._check_params(ref, plugin.params)
        if not plugin.name.isidentifier():
            raise registry._fail(ref, f"name {plugin.name!r} is not an identifier (it names the section)")
        n = len(dataclasses.fields(plugin.params))
        n_state = len(getattr(plugin, "state", ()))
        for law, args in plugin.laws():
            n_out = 3 if args is MASTER_ARGS else 1
            _check_law(f"{ref} ({law_name(law)})", law, args, n_out, n, n_state)
        laws = [law for law, _ in plugin.laws()]
        plugin = dataclasses.replace(plugin, ref=ref,
                                     source_digest=registry._source_digest(plugin, module, laws))
        _register_section(plugin)
        registry.KINDS_LOADED[ref] = plugin
        return plugin

    load_kind.__name__ = f"load_{cls.what}"
    load_kind.__doc__ = (f"Load (once) and check the {cls.__name__} named ``ref`` (``{cls.key}``), "
                         "or one passed from Python; refused in one line naming module and function.")
    return load_kind


def _reference_of(plugin) -> str:
    """``module:attribute`` of a plug-in passed as an object (its first law's module)."""
    import importlib

    law = plugin.laws()[0][0]
    name = getattr(getattr(law, "py_func", law), "__module__", None)
    module = importlib.import_module(name) if name else None
    attr = next((k for k, v in vars(module).items() if v is plugin), None) if module else None
    if attr is None:
        raise registry._fail(plugin.name, "a plug-in passed from Python must be a module-level name "
                             "of an importable module (worker processes import it by 'module:attribute')")
    return f"{name}:{attr}"


load_environment = _loader(EnvironmentPlugin)
load_operator = _loader(OperatorPlugin)
load_controller = _loader(NetworkControllerPlugin)
LOADERS = {cls.key: fn for cls, fn in zip(KINDS, (load_environment, load_operator, load_controller),
                                           strict=True)}
registry.KEY_LOADERS.update(LOADERS)


def load(plugin):
    """Load (once) and check a plug-in of any kind passed from Python; a reference string is
    a scheme's (``bl.plugins.load("mylab.laws:pd_plus")``: the other kinds load when their
    field names them, or by :data:`LOADERS`, ``LOADERS["environment.model"](ref)``)."""
    for cls in KINDS:
        if isinstance(plugin, cls):
            return LOADERS[cls.key](plugin)
    return registry.load(plugin)


# the section tables of the worlds that take these plug-ins (network, teleop, multilateral)
_SECTION_TABLES: list[dict] = []


def attach_sections(table: dict) -> None:
    """The network world's ``SECTIONS``: every loaded plug-in's section, now and later."""
    for plugin in registry.KINDS_LOADED.values():
        _check_section(table, plugin)
    for plugin in registry.KINDS_LOADED.values():
        table[plugin.name] = plugin.params
    _SECTION_TABLES.append(table)


def _check_section(table: dict, plugin) -> None:
    have = table.get(plugin.name)
    if have is not None and have is not plugin.params:
        raise registry._fail(plugin.ref, f"name {plugin.name!r} is already a section of the network, "
                             "teleop or multilateral world")


def _register_section(plugin) -> None:
    for table in _SECTION_TABLES:  # every check before any change
        _check_section(table, plugin)
    for table in _SECTION_TABLES:
        table[plugin.name] = plugin.params


def references(scenario) -> tuple[tuple[str, str], ...]:
    """``(field, reference)`` of each plug-in a network-world scenario names."""
    out = []
    for key in LOADERS:
        head, _, name = key.partition(".")
        value = getattr(scenario.sections.get(head), name, None)
        if registry.is_reference(value):
            out.append((key, value))
    return tuple(out)


def plugin_refs(scenarios: Sequence) -> tuple[str, ...]:
    """The plug-in references the scenarios name, sorted (a world builds one variant per set);
    each loaded (a scenario unpickled in a sweep's worker was not validated there)."""
    named = {(key, ref) for sc in scenarios for key, ref in references(sc)}
    for key, ref in named:
        LOADERS[key](ref)
    return tuple(sorted({ref for _key, ref in named}))


def refuse_plugins(scenario, what: str, allowed: tuple[str, ...] = (), hint: str = "") -> None:
    """A one-line refusal where ``what`` (an analysis that models the built-in blocks) meets a
    plug-in other than those of the fields ``allowed``; ``hint``: what does take it."""
    for key, ref in references(scenario):
        if key not in allowed:
            raise ConfigError(key, f"{ref!r} is a plug-in: {what} models the built-in blocks only",
                              hint or f"a built-in {key.partition('.')[2]}, or bilateral run / sweep")


def section_values(sc, plugin) -> list[float]:
    """The plug-in's parameter band of one scenario: its section's fields in order."""
    section = sc.sections.get(plugin.name) or plugin.params()
    return [float(getattr(section, f.name)) for f in dataclasses.fields(section)]


def nonfinite_refusal(err, scenarios, signals: dict, named=None) -> ConfigError | None:
    """One line naming the plug-in whose law a run's non-finite value came from, else None.

    ``err`` the run's :class:`~bilateral.errors.SimulationUnstable`; ``signals``: per field
    (``environment.model``, ..) the health-check signals its law's output reaches first;
    ``named(scenario)``: its ``(field, reference)`` pairs (default :func:`references`; the
    multilateral world's are per device, ``environment.2.model``).
    """
    b = err.batch_index
    if np.isfinite(err.value) or not 0 <= b < len(scenarios):
        return None
    for key, ref in (named or references)(scenarios[b]):
        if err.signal in signals.get(key, ()):
            names = ", ".join(law_name(law) for law, _ in registry.KINDS_LOADED[ref].laws())
            return ConfigError(f"plug-in {ref} ({names})",
                               f"non-finite {err.signal} = {err.value!r} at t = {err.time_s:g} s "
                               f"(batch element {b})", "a law that returns finite values")
    return None
