"""rodfmu's numerical core: numba functions over arrays, no I/O, no scene, no FMI.

layout           index conventions shared by all kernels
balance          the four balance laws, M ẏ + K y' + G(y), and ∂G/∂y
drag             Morison and linear drag with exact Jacobians
discretization   box scheme in s + generalized-α weights: residual and banded Jacobian
banded           banded LU with partial pivoting
newton           Newton iteration of one implicit step
generalized_alpha  the time integrator's coefficients, predictor, rate update
kinematics       frames and centerline from κ
diagnostics      energies, powers, end loads, follower moment
"""
