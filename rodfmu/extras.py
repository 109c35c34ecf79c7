"""Optional dependencies: each one belongs to an extra of ``pip install rodfmu[...]``.

The plain install holds what the solver, base states, analysis and plots need (numpy,
numba, scipy, h5py, matplotlib, tqdm). A feature that needs more imports its package
through :func:`require`, which names the extra to install when the package is missing,
instead of a bare ``ModuleNotFoundError``.
"""
from __future__ import annotations

import importlib
from types import ModuleType

# import name -> (extra, distribution): the extras of pyproject.toml
EXTRAS = {
    "distributed": ("sweeps", "dask[distributed]"),
    "imageio": ("movies", "imageio"),
    "imageio_ffmpeg": ("movies", "imageio-ffmpeg"),
    "pythonfmu": ("fmu", "pythonfmu"),
    "fmpy": ("fmu", "fmpy"),
    "PyInstaller": ("fmu", "pyinstaller"),
    "elastica": ("bench", "pyelastica"),
}


class MissingExtra(ModuleNotFoundError):
    """An optional package is not installed; the message names the extra that brings it.

    Attributes
    ----------
    module : str
        The import name that failed (``"distributed"``).
    extra : str
        The extra of ``pip install rodfmu[extra]`` that installs it (``"sweeps"``).
    """

    def __init__(self, module: str, extra: str, distribution: str, purpose: str):
        self.module, self.extra = module, extra
        super().__init__(f"{purpose} needs the optional package {distribution}: "
                         f"pip install 'rodfmu[{extra}]'", name=module)


def require(module: str, purpose: str) -> ModuleType:
    """Import ``module`` (a key of :data:`EXTRAS`) or raise :class:`MissingExtra`.

    Parameters
    ----------
    module : str
        Import name, e.g. ``"distributed"`` or ``"imageio_ffmpeg"``.
    purpose : str
        What needs it, for the message (``"rodfmu sweep"``, ``"a movie"``).
    """
    extra, distribution = EXTRAS[module]
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        if exc.name is not None and exc.name.split(".")[0] != module.split(".")[0]:
            raise                       # the package is there but broken: its own error
        raise MissingExtra(module, extra, distribution, purpose) from None
