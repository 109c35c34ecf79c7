"""rodfmu: nonlinear 3D dynamics of pre-stressed active Kirchhoff rods, as an FMI 2.0 FMU."""
from __future__ import annotations

import importlib
import sys
from pathlib import Path as _Path
from typing import TYPE_CHECKING

__version__ = "0.1.0"
__all__ = ["End", "Fluid", "Loads", "Numerics", "Outputs", "Perturbation", "Rod", "Scene",
           "Simulation", "SolverError", "__version__"]

# numba's cache of the kernels is checked before any kernel is defined (rodfmu.kernel_cache);
# the FMU's frozen runtime checks its shipped kernels itself (rodfmu.fmu.runtime)
if __name__ == "rodfmu" and not getattr(sys, "frozen", False):
    from .kernel_cache import guard as _guard
    KERNEL_CACHE = _guard(_Path(__file__).resolve().parent)

# The public names are imported on first use (PEP 562), so that ``import rodfmu.fmu.protocol``
# (the FMU's runtime, its build) does not decorate the kernels before the runtime has told
# numba where their cache lives.
_HOME = {"End": "scene", "Fluid": "scene", "Loads": "scene", "Numerics": "scene",
         "Outputs": "scene", "Perturbation": "scene", "Rod": "scene", "Scene": "scene",
         "Simulation": "simulation", "SolverError": "simulation"}

if TYPE_CHECKING:
    from .scene import End, Fluid, Loads, Numerics, Outputs, Perturbation, Rod, Scene
    from .simulation import Simulation, SolverError


def __getattr__(name: str):
    if name in _HOME:
        value = getattr(importlib.import_module(f".{_HOME[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'rodfmu' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
