"""The ``teleop`` world with plug-in schemes: a variant of its module, compiled with their laws.

numba inlines a kernel only where the compiled code reads it as a constant, so a plug-in's
law cannot be handed to the package's compiled loop at run time. Instead, for the set of
plug-ins a batch uses, the world's file ``worlds/teleop.py`` is executed again as the module
``bilateral.worlds._teleop_plugins_<key>`` with :data:`bilateral.plugins.building.BUILDING`
set: that variant's layout has one more parameter band per plug-in, its scheme selection
one more record per plug-in (codes after the built-in ones), and its compiled entries
inline the plug-ins' laws exactly as the built-in ones (selects, not branches).

Compile cache: numba names a cached function's files after its source file, so the
variant runs from a copy of the world's file named after ``<key>`` (:func:`_source_copy`),
and its compiled loops are cached apart from the package's own; ``<key>`` is a digest of the
plug-ins' references and of their source files, so an edit of a plug-in's source selects
new cache files (the package's own sources are in the cache directory's key already,
``bilateral/_compile_cache.py``). A plug-in's source thus enters the key of exactly the
loops that inline it.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ..errors import ConfigError, SimulationUnstable
from ..worlds import teleop as base
from . import building, registry

_PREFIX = "bilateral.worlds._teleop_plugins_"
_BUILD_LOCK = threading.Lock()


def plugin_refs(scenarios: Sequence) -> tuple[str, ...]:
    """The plug-in references the scenarios name, sorted (one variant per set): their schemes',
    and their environment laws' and operator models' (``environment.model``,
    ``operator.model``), each loaded (a scenario unpickled in a sweep's worker was not
    validated there)."""
    from . import kinds

    refs = {sc.controller.scheme for sc in scenarios if registry.is_reference(sc.controller.scheme)}
    for key, ref in {named for sc in scenarios for named in kinds.references(sc)}:
        kinds.LOADERS[key](ref)
        refs.add(ref)
    return tuple(sorted(refs))


def _loaded(ref: str):
    """The loaded plug-in ``ref``: an environment law or operator model, else a scheme."""
    return registry.KINDS_LOADED.get(ref) or registry.plugin(ref)


def variant(refs: Sequence[str]):
    """The world module compiled with the plug-ins ``refs`` (the package's own if none): schemes
    (``plugins/building.py``: a band and a record each), environment laws and operator models
    (a band each and the hand's and wall's laws, ``plugins/network_building.py``)."""
    if not refs:
        return base
    return build_variant(base, _PREFIX, tuple(_loaded(r) for r in refs), building)


def build_variant(world, prefix: str, plugins: tuple, builder):
    """The module ``world`` executed again as ``<prefix><key>`` with ``builder.BUILDING`` set
    to ``plugins`` (``key``: a digest of their references and sources); built once per process.
    The teleop world's schemes and the network world's plug-ins (plugins/network_world.py)."""
    key = hashlib.sha256("\n".join(f"{p.ref} {p.source_digest}" for p in plugins).encode()).hexdigest()
    name = prefix + key[:16]
    with _BUILD_LOCK:  # BUILDING is one module-level value: one variant is built at a time
        module = sys.modules.get(name)
        if module is not None:
            return module
        spec = importlib.util.spec_from_file_location(name, _source_copy(name.rpartition(".")[2],
                                                                         world))
        module = importlib.util.module_from_spec(spec)
        builder.BUILDING = plugins
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[name]
            raise
        finally:
            builder.BUILDING = ()
    return module


def _source_copy(stem: str, world=base) -> Path:
    """A copy of the world's file named ``<stem>.py`` beside the compiled code.

    numba names a cached function's files after the *file* its source is in (not its
    module), so a variant executed from ``worlds/teleop.py`` itself would load the
    package's own compiled loop: the variant runs from a copy whose name carries the key.
    Rewritten only when its text differs, since numba's index is stamped with the
    file's modification time.
    """
    from .._compile_cache import CACHE_DIR

    text = Path(world.__file__).read_text()
    folder = Path(CACHE_DIR) / "plugin-worlds"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:  # an unwritable cache: the temporary folder (numba then finds its own place)
        folder = Path(tempfile.gettempdir()) / f"bilateral-plugin-worlds-{Path(CACHE_DIR).name}"
        folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{stem}.py"
    if not path.exists() or path.read_text() != text:
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(text)
        os.replace(tmp, path)  # atomic: sweep workers may build the same variant at once
    return path


def world_for(scenarios: Sequence):
    """The world module that runs a batch: the variant for the plug-ins it names."""
    return variant(plugin_refs(scenarios))


def _refused(err: SimulationUnstable, scenarios: Sequence) -> ConfigError | None:
    """One line naming the plug-in whose law gave a non-finite force, else None."""
    side = {"f_m_cmd": "master", "f_s_cmd": "slave"}.get(err.signal)
    b = err.batch_index
    if side is None:  # a plug-in wall's or hand's non-finite force reaches the motion first
        from .kinds import nonfinite_refusal

        return nonfinite_refusal(err, scenarios, {"environment.model": ("x_s", "v_s"),
                                                  "operator.model": ("x_m", "v_m")})
    if np.isfinite(err.value) or not 0 <= b < len(scenarios):
        return None
    ref = scenarios[b].controller.scheme
    if not registry.is_reference(ref):
        return None
    law = getattr(registry.plugin(ref), side)
    py = getattr(law, "py_func", law)
    return ConfigError(f"plug-in {ref} ({py.__module__}.{py.__name__})",
                       f"non-finite force {err.value!r} at t = {err.time_s:g} s (batch element {b})",
                       "a law that returns finite forces")


def simulate_teleop(scenarios: list, progress: bool = False, signals=None):
    """:func:`bilateral.worlds.teleop.simulate_teleop` in the variant for the batch's plug-ins.

    A plug-in law's non-finite force stops the run as any instability does, and is
    reported as the plug-in's error (one line, its module and function).
    """
    module = world_for(scenarios)
    try:
        return module.simulate_teleop(scenarios, progress, signals)
    except SimulationUnstable as err:
        refused = _refused(err, scenarios)
        if refused is None:
            raise
        raise refused from None


def _realtime_variant():
    """The variant real time runs: compiled with every loaded scheme, environment law and
    operator model (a side's process loads the plug-ins its scenario names before it asks for
    its steps and its arrays; a network controller is not this world's)."""
    from .kinds import EnvironmentPlugin, OperatorPlugin

    walls_hands = [r for r, p in registry.KINDS_LOADED.items()
                   if isinstance(p, EnvironmentPlugin | OperatorPlugin)]
    return variant(tuple(sorted({*registry.LOADED, *walls_hands})))


class _Sides(Mapping):
    """``RT_SIDES`` of a variant (``current()``: :func:`_realtime_variant`), looked up when a
    side asks for its steps; its keys those of ``world``'s."""

    def __init__(self, current=None, world=base):
        self._current = current or _realtime_variant
        self._world = world

    def __getitem__(self, role):
        return self._current().RT_SIDES[role]

    def __iter__(self):
        return iter(self._world.RT_SIDES)

    def __len__(self) -> int:
        return len(self._world.RT_SIDES)


def _assemble_realtime(scenarios: list) -> dict:
    plugin_refs(scenarios)  # each named plug-in loaded (and checked) before the variant is chosen
    return _realtime_variant().assemble_teleop(scenarios)


def realtime_parts() -> tuple[Mapping, object]:
    """``(sides, assemble)`` of the teleop world's real-time form, plug-ins included (schemes,
    walls and hands: the state layout, the signals and their rows are the world's own in every
    variant; each side's plant is its half of the variant's physics phase)."""
    return _Sides(), _assemble_realtime
