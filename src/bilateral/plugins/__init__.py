"""Blocks from the user's own module, compiled into the package's loops (issue 26).

A teleoperation scheme of the ``teleop`` world is given as a :class:`SchemePlugin` in the
user's module and named ``"package.module:attribute"`` in ``controller.scheme`` (TOML,
``--set``, ``bilateral compare --schemes``), or passed to :func:`load` from Python. Its
parameters are a :class:`~bilateral.parameters.Params` dataclass declared with
:func:`~bilateral.parameters.param` (unit, range, source), read from the scenario's
section named after the plug-in; its laws are numba kernels of the built-in laws'
signature (:mod:`bilateral.plugins.registry`), inlined into a variant of the world's
compiled loop (:mod:`bilateral.plugins.teleop_world`) whose compile cache is keyed on the
plug-in's source. See ``docs/plugins.md`` and ``examples/plugin/``.
"""

from .kinds import EnvironmentPlugin, NetworkControllerPlugin, OperatorPlugin, load
from .registry import LOADED, SchemePlugin, rows

__all__ = ["LOADED", "EnvironmentPlugin", "NetworkControllerPlugin", "OperatorPlugin", "SchemePlugin",
           "load", "rows"]
