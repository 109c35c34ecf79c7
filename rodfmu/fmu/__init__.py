"""RodFMU, the FMI 2.0 co-simulation face of rodfmu.

slave   the pythonfmu ``Fmi2Slave`` (the variables' table, FMI calls -> Simulation)
loader  the runtime loader of a built FMU (the bundle's unique name, its stable copy)

Neither is imported by ``import rodfmu``; ``fmu_build/build.py`` turns them into an FMU.
"""
