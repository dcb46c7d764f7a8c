"""The package's version, in a module of its own that imports nothing.

``bilateral/__init__`` re-exports it as ``bilateral.__version__``; modules inside the
package (``sweeps/spec_toml.py`` writes it into ``sweep.toml``) read it from here, so that
no module imports the package's top, which imports every layer (``tests/test_layers.py``).
Keep it equal to ``version`` in ``pyproject.toml``.
"""

__version__ = "0.1.0"
