"""Example scene files shipped with the package, and the scene catalogues shared by the tests
and the benchmarks (:mod:`rodfmu.scenes.hard_cases`).

The example scenes are TOML files of this folder (package data); ``rodfmu example NAME``
writes one into the current folder, :func:`example_names` lists them and
:func:`example_text` returns one's text.
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Optional

from ..errors import ParameterError


def example_names() -> list[str]:
    """Names of the shipped example scenes (``"ff_flapping"``, ...), sorted."""
    return sorted(p.name[:-len(".toml")] for p in resources.files(__name__).iterdir()
                  if p.name.endswith(".toml"))


def example_text(name: str) -> str:
    """The TOML text of the example scene ``name``; a ParameterError lists the names."""
    names = example_names()
    if name not in names:
        raise ParameterError("example", name, "one of " + ", ".join(names), choices=names)
    return resources.files(__name__).joinpath(f"{name}.toml").read_text(encoding="utf-8")


def write_example(name: str, path: Optional[Path] = None, overwrite: bool = False) -> Path:
    """Write the example scene ``name`` to ``path`` (default: ``<name>.toml`` in the current
    folder) and return the path; an existing file is kept unless ``overwrite``."""
    text = example_text(name)
    path = Path(path) if path is not None else Path(f"{name}.toml")
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; give another -o or --force to replace it")
    path.write_text(text, encoding="utf-8")
    return path
