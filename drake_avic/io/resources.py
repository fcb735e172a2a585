"""Where the shipped models and built-in diagrams are, installed or not."""
from __future__ import annotations

from importlib import resources
from pathlib import Path


_SOURCE_TREE = Path(__file__).resolve().parents[2]


def _data_dir(installed_name: str, source_folder: str) -> Path:
    # Installed (pip install .): drake_avic/<installed_name>. Editable install or
    # source checkout: the top-level folder of the repository.
    installed = Path(str(resources.files("drake_avic"))) / installed_name
    return installed if installed.is_dir() else _SOURCE_TREE / source_folder


def models_dir() -> Path:
    """The folder holding `package.xml`, `iiwa14.sdf` and `tool_block.sdf`."""
    return _data_dir("models_data", "models")


def diagrams_dir() -> Path:
    """The folder of built-in scenario files (`*.yaml`)."""
    return _data_dir("diagrams_data", "diagrams")


def builtin_diagrams() -> dict[str, Path]:
    """Built-in diagram name -> scenario file."""
    return {p.stem: p for p in sorted(diagrams_dir().glob("*.yaml"))}


def resolve_scenario_path(name_or_path: str) -> Path:
    """A scenario file path, or the name of a built-in diagram (`sliding_surfaces`)."""
    path = Path(name_or_path)
    if path.exists():
        return path
    builtin = builtin_diagrams()
    stem = path.stem if path.suffix == ".yaml" else str(path)
    if stem in builtin and (path.parent == Path(".") or path.parent.name == "diagrams"):
        return builtin[stem]
    return path
