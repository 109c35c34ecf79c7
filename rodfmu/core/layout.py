"""Memory layout shared by every kernel of the numerical core.

A rod state is an array ``y`` of shape ``(N + 1, 12)``: one row per node, the
columns being body-frame components of

    y[:, 0:3]   κ  curvature/twist vector             [1/m]
    y[:, 3:6]   v  centerline velocity                 [m/s]
    y[:, 6:9]   ω  angular velocity of the section     [rad/s]
    y[:, 9:12]  f  internal force (shear, tension)     [N]

Residual rows of a cell come in the same four groups of three, one group per
balance law of the paper:

    rows 0:3   linear momentum, eq. (1)
    rows 3:6   angular momentum, eq. (2)
    rows 6:9   position compatibility, eq. (3)
    rows 9:12  orientation compatibility, eq. (4)

Scalar parameters travel to the kernels packed in one float64 array ``par``
(indices ``P_*``) and switches in one int64 array ``flags`` (indices ``S_*``),
so that every kernel signature stays short and numba compiles it once.
"""

NVAR = 12
KAP, VEL, OMG, FRC = 0, 3, 6, 9          # first column of κ, v, ω, f
ROW_LM, ROW_AM, ROW_PC, ROW_OC = 0, 3, 6, 9

# --- float parameters, par[P_*] ---------------------------------------------
P_EI1 = 0        # bending stiffness about a1            [N m²]
P_EI2 = 1        # bending stiffness about a2            [N m²]
P_GJ = 2         # torsional stiffness                   [N m²]
P_M = 3          # mass per unit length                  [kg/m]
P_J1 = 4         # rotary inertia per length about a1    [kg m]
P_J2 = 5         # rotary inertia per length about a2    [kg m]
P_J3 = 6         # rotary inertia per length about a3    [kg m]
P_FOLLOW = 7     # follower force density F (toward s=0) [N/m]
P_DRAG_N = 8     # normal drag prefactor (see drag.py)   [kg/m²] or [kg/(m s)]
P_DRAG_T = 9     # tangential drag prefactor             [kg/m²] or [kg/(m s)]
P_DS = 10        # cell length                           [m]
P_CS = 11        # shear compliance 1/GA (GA with its shear coefficient), a1 and a2  [1/N]
P_CE = 12        # axial compliance 1/EA, along a3              [1/N]
NPAR = 13

# --- integer switches, flags[S_*] -------------------------------------------
S_DRAG = 0       # DRAG_NONE / DRAG_MORISON / DRAG_LINEAR
S_FOLLOW = 1     # 1: distributed follower force on
S_ROTARY = 2     # 1: rotary inertia on
S_EXTERNAL = 3   # 1: an applied body-frame force density per cell is given
S_COMPAT = 4     # COMPAT_*: the compatibility rows (compatibility.py, cell_law.py)
S_STRETCH = 5    # 1: the rod stretches and shears (r = a3 + C f, balance.py); 0: Kirchhoff's
NFLAGS = 6

DRAG_NONE, DRAG_MORISON, DRAG_LINEAR = 0, 1, 2
# box rows; exact derivatives of the geometry; those in the cell strain k̃ with conjugate momentum rows
COMPAT_BOX, COMPAT_GEOMETRIC, COMPAT_CONJUGATE = 0, 1, 2
