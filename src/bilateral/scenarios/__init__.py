"""Named, documented, validated scenarios: the thesis experiments."""

from __future__ import annotations

import tomllib
import warnings
from importlib import resources
from pathlib import Path

from ..errors import ConfigError
from ..sim.params import STRUCTURAL
from .schema import Scenario

__all__ = ["STRUCTURAL", "DefaultWorldWarning", "Scenario", "list_scenarios", "load_scenario"]


def _names_world(text: str) -> bool:
    """Whether a scenario TOML has the top-level key ``world`` (invalid TOML: left to the parser)."""
    try:
        return "world" in tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return True


class DefaultWorldWarning(UserWarning):
    """A scenario file without ``world = ...`` was read as the default world ``bilateral``."""


def _preset_files() -> dict[str, object]:
    folder = resources.files(__package__) / "presets"
    return {p.name[: -len(".toml")]: p for p in folder.iterdir() if p.name.endswith(".toml")}


def list_scenarios() -> list[Scenario]:
    """Every shipped preset, sorted by name.

    Returns
    -------
    list of Scenario
        One per file of ``bilateral/scenarios/presets`` (``bilateral list`` prints them).
    """
    return [load_scenario(name) for name in sorted(_preset_files())]


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a shipped preset by name, or a scenario TOML file by path.

    Parameters
    ----------
    name_or_path : str or Path
        A preset name (``bilateral list``) or a ``.toml`` file; a file without
        ``world = ...`` is a scenario of the default world, ``bilateral`` (say it to be
        explicit; ``bilateral run`` prints which world it took). A relative
        ``operator.intent_file`` or ``environment.curve_file`` in a file is read from the
        file's folder.

    Returns
    -------
    Scenario
        Validated; every field not given takes its documented default.

    Raises
    ------
    ConfigError
        Neither a preset nor a readable ``.toml``, or a bad field (one line naming it).
    """
    presets = _preset_files()
    key = str(name_or_path)
    if key in presets:
        text = presets[key].read_text(encoding="utf-8")
    else:
        path = Path(key)
        if path.suffix != ".toml" or not path.is_file():
            raise ConfigError("scenario", f"{key!r} is neither a preset nor a .toml file",
                              "one of " + ", ".join(sorted(presets)) + ", or a path to a .toml")
        text = path.read_text(encoding="utf-8")
        if not _names_world(text):
            warnings.warn(DefaultWorldWarning(
                f"{path.name} has no 'world = ...' line: taken as world 'bilateral' "
                "(write the world to silence this)"), stacklevel=2)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError:
            return Scenario.from_toml(text)  # says what is wrong, in one line
        # before validation: a table wall's curve is read (and checked) as its section is built
        return Scenario.from_dict(_files_beside(data, path.parent.resolve()))
    return Scenario.from_toml(text)


# the fields that name a data file (plants/recorded.py), in any section that has them
DATA_FILE_FIELDS = ("intent_file", "curve_file")


def _files_beside(data: dict, folder: Path) -> dict:
    """A scenario file's relative data paths (``operator.intent_file``,
    ``environment.curve_file``, in every table that has them: ``[operator.1]`` too) read
    from its folder, not from wherever the command runs; written absolute, so the run's
    ``scenario.toml`` reruns from anywhere."""
    out = {}
    for key, value in data.items():
        if isinstance(value, dict):
            value = _files_beside(value, folder)
        elif key in DATA_FILE_FIELDS and isinstance(value, str) and value \
                and not Path(value).is_absolute():
            value = str(folder / value)
        out[key] = value
    return out
