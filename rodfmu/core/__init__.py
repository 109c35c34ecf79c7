"""rodfmu's numerical core: numba functions over arrays, no I/O, no scene, no FMI.

layout           index conventions shared by all kernels
balance          the four balance laws, M ẏ + K y' + G(y), and ∂G/∂y
compatibility    the compatibility rows' corrections that make them exact derivatives of the geometry
drag             Morison and linear drag with exact Jacobians
discretization   box scheme in s + generalized-α weights: residual and banded Jacobian
banded           banded LU with partial pivoting
newton           Newton iteration of one implicit step
generalized_alpha  the time integrator's coefficients, predictor, rate update
kinematics       frames and centerline from κ (Cayley map per cell)
supports         the far support's pose constraints and the projection onto them
held             the far support's pose rows and multipliers inside the step's Newton system
diagnostics      energies, powers, end loads, follower moment

numba's on-disk cache (``cache=True``) checks only the timestamp of the file that
defines a kernel, not of the kernels it calls and compiles in: after an edit of
discretization.py, the cached newton_solve would go on running the old residual.
So the cache of this folder is keyed here by a hash over all its sources, and
dropped whenever that hash changes (before any kernel is imported).
"""
import hashlib
from pathlib import Path


def _drop_stale_kernels() -> None:
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for src in sorted(here.glob("*.py")):
        digest.update(src.name.encode() + b"\0" + src.read_bytes())
    cache = here / "__pycache__"
    stamp = cache / "rodfmu-core-sources.sha256"
    try:
        if stamp.is_file() and stamp.read_text() == digest.hexdigest():
            return
        for old in list(cache.glob("*.nbi")) + list(cache.glob("*.nbc")):
            old.unlink(missing_ok=True)
        cache.mkdir(exist_ok=True)
        stamp.write_text(digest.hexdigest())
    except OSError:          # a read-only install: numba then does not cache here either
        pass


_drop_stale_kernels()
