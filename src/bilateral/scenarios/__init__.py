"""Named, documented, validated scenarios: the thesis experiments."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..errors import ConfigError
from ..sim.params import STRUCTURAL
from .schema import Scenario

__all__ = ["STRUCTURAL", "Scenario", "list_scenarios", "load_scenario"]


def _preset_files() -> dict[str, object]:
    folder = resources.files(__package__) / "presets"
    return {p.name[: -len(".toml")]: p for p in folder.iterdir() if p.name.endswith(".toml")}


def list_scenarios() -> list[Scenario]:
    """Every shipped preset, sorted by name."""
    return [load_scenario(name) for name in sorted(_preset_files())]


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a shipped preset by name, or a scenario TOML file by path."""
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
    return Scenario.from_toml(text)
