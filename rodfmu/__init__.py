"""rodfmu: nonlinear 3D dynamics of pre-stressed active Kirchhoff rods, as an FMI 2.0 FMU."""
from pathlib import Path as _Path

if __name__ == "rodfmu":         # the FMU's renamed copy checks its own kernels (rodfmu.fmu)
    from .kernel_cache import guard as _guard
    KERNEL_CACHE = _guard(_Path(__file__).resolve().parent)   # before any kernel is defined

from .scene import End, Fluid, Loads, Numerics, Outputs, Perturbation, Rod, Scene  # noqa: E402
from .simulation import Simulation, SolverError  # noqa: E402

__version__ = "0.1.0"
__all__ = ["End", "Fluid", "Loads", "Numerics", "Outputs", "Perturbation", "Rod", "Scene",
           "Simulation", "SolverError", "__version__"]
