"""rodfmu: nonlinear 3D dynamics of pre-stressed active Kirchhoff rods, as an FMI 2.0 FMU."""
from .scene import End, Fluid, Loads, Numerics, Outputs, Perturbation, Rod, Scene
from .simulation import Simulation, SolverError

__version__ = "0.1.0"
__all__ = ["End", "Fluid", "Loads", "Numerics", "Outputs", "Perturbation", "Rod", "Scene",
           "Simulation", "SolverError", "__version__"]
