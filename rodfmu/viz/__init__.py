"""Seeing the rod move: movies (:mod:`.animate`), plots of recorded outputs (:mod:`.plots`) and
XDMF sidecars for ParaView/VisIt (:mod:`.xdmf`), all read from a results file of
:meth:`rodfmu.Simulation.save`. Nothing here is imported by the solver."""
