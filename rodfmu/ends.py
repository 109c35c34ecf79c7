"""What each end kind means to the solver: the one table of end rules.

An end fixes six of the twelve nodal unknowns (κ, v, ω, f; :mod:`rodfmu.core.layout`)
at its node; an end kind at s = L may also hold a position-level support
(:mod:`rodfmu.core.supports`). Scene validation, the stepper, the base states and
the FMU read these tables and nothing else.
"""
from .core import layout as lay
from .core.supports import SUPPORT_CLAMP, SUPPORT_HINGE, SUPPORT_PIN, SUPPORT_SLIDE

# The six components each end kind fixes to a value (zero unless driven or loaded):
# clamped/driven: v and ω; pinned: v and the moment (κ); free: force and moment;
# sliding: the transverse v, the axial force and ω; hinge (axis a2, core.supports.HINGE_AXIS,
# normal to the e1–e3 plane planar base states buckle in): v, the two ω off the axis (ω1, ω3),
# and the moment about the axis (κ2) — it turns freely about a2 and is a clamp about a1, a3.
END_COMPONENTS = {
    "clamped": (lay.VEL, lay.VEL + 1, lay.VEL + 2, lay.OMG, lay.OMG + 1, lay.OMG + 2),
    "driven": (lay.VEL, lay.VEL + 1, lay.VEL + 2, lay.OMG, lay.OMG + 1, lay.OMG + 2),
    "pinned": (lay.VEL, lay.VEL + 1, lay.VEL + 2, lay.KAP, lay.KAP + 1, lay.KAP + 2),
    "free": (lay.FRC, lay.FRC + 1, lay.FRC + 2, lay.KAP, lay.KAP + 1, lay.KAP + 2),
    "sliding": (lay.VEL, lay.VEL + 1, lay.FRC + 2, lay.OMG, lay.OMG + 1, lay.OMG + 2),
    "hinge": (lay.VEL, lay.VEL + 1, lay.VEL + 2, lay.OMG, lay.OMG + 2, lay.KAP + 1),
}

# The position-level constraints an end kind at s = L imposes (core/supports.py); a driven
# or free end has none, and the s = 0 end is held by its velocities alone (its pose is the
# reference every rebuild starts from).
SUPPORT_CODES = {"clamped": SUPPORT_CLAMP, "pinned": SUPPORT_PIN, "sliding": SUPPORT_SLIDE,
                 "hinge": SUPPORT_HINGE}
