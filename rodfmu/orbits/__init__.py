"""Periodic orbits, rotating waves and their stability, computed directly from the stepper.

* :mod:`.flow` — the generalized-α step as a map Φ(x; dt, p) with its exact tangent;
* :mod:`.periodic` — periodic orbits by shooting on Φ^M, Floquet multipliers;
* :mod:`.rotating` — rotating waves as relative equilibria of Φ, their spectrum;
* :mod:`.branches` — continuation of both in a load (pseudo-arclength).

docs/orbits.md explains the method and lists the results with their commands.
"""
from .flow import StepFailed, StepMap
