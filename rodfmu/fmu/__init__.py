"""RodFMU, the FMI 2.0 co-simulation face of rodfmu: an FMU that needs nothing on the target.

slave       the variables' table and the FMI calls -> :class:`rodfmu.Simulation` (an adapter)
runtime     the model process: one instance, served over a socket to the C face
protocol    the wire format between the C face and the model process
native/     the C face (binaries/linux64/RodFMU.so): FMI state machine, child process, states
warmup      what the build runs in the frozen runtime: every kernel, the defaults' base states
build       ``python -m rodfmu.fmu.build``: freeze the runtime, compile the face, zip the FMU
crosscheck  documentation/index.html and the FMI cross-check folder

None of these is imported by ``import rodfmu``.
"""
