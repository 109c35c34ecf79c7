"""What the FMU build runs once inside the frozen runtime: every kernel the FMU can call.

numba compiles a kernel per argument signature, so the scenes below cover each code path
the FMU's parameters reach (every end condition, drag law, step control, kick plane,
rotary inertia on and off, states saved, restored and serialized). What they compile is
saved into the runtime's kernel folder (:func:`rodfmu.fmu.runtime.install_locator`) and
shipped; the base states of the default parameters are shipped beside them (``seeds``), so
that a first initialization at the defaults neither compiles nor solves.
"""
from __future__ import annotations

import os

import numpy as np

from . import slave as S

# (name, value) overrides of the defaults; every run takes a few internal steps
SCENES = (
    {},                                                     # the defaults: FF, Morison
    {"ends": 2}, {"ends": 4},                               # PF, HF: their base states
    {"ends": 3, "base_state.slack": 0.0, "loads.P_tip": 5.0},   # CF with a tip force
    {"fluid.drag": 1}, {"fluid.drag": 3},                   # none, linear
    {"numerics.controller": 2},                             # the PI controller
    {"perturbation.plane": 1, "rotary_inertia": False},
    {"numerics.N": 72},         # a base state above N = 64: its sparse stability analysis
)
_STEPS = 4


def _set(slave, name: str, value) -> None:
    slave._set_parameter(S.PARAMETER[name], value)


def run_scene(overrides: dict, resources: str) -> None:
    slave = S.RodFMU(instance_name="warmup", resources=resources)
    for name, value in overrides.items():
        _set(slave, name, value)
    slave.setup_experiment(0.0, None, 1e-3 if overrides.get("numerics.controller") == 2 else None)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    dt = S.PARAMETER["numerics.dt"].default
    saved = slave._get_fmu_state()
    for k in range(_STEPS):
        if not slave.do_step(k * dt, dt):
            raise RuntimeError(f"warm-up scene {overrides} failed: "
                               f"{[m.msg for m in slave._get_log_queue()]}")
    _set(slave, "loads.F", 20.0)                                  # an input between steps
    slave.do_step(_STEPS * dt, dt)
    data = S.RodFMU._fmu_state_to_bytes(saved)
    slave._set_fmu_state(S.RodFMU._fmu_state_from_bytes(data))


def save_seeds(folder: str) -> list:
    """The defaults' base states (FF, PF, HF) as ``<key>.npz`` in ``folder``; their names."""
    pkg = S._package()
    from .. import base_state as bs
    rod = pkg.Rod(**S.section({name: p.default for name, p in S.PARAMETER.items()}, "rod"))
    names = []
    for bc in ("FF", "PF", "HF"):
        N, slack = S.PARAMETER["numerics.N"].default, S.PARAMETER["base_state.slack"].default
        state = bs.base_state(bc, slack, rod=rod, N=N, cache=None).state
        name = f"{bs.cache_key(bc, slack, rod, N)}.npz"
        with open(os.path.join(folder, name), "wb") as f:
            np.savez(f, state=state)
        names.append(name)
    return names


def run_scenes(folder: str, seeds: bool = True) -> None:
    """Compile every kernel (saved by numba's locator); with ``seeds``, write the defaults'
    base states into ``folder`` first (they then serve the scenes below)."""
    if seeds:
        save_seeds(folder)
    S.BUILD["seeds"] = folder
    for overrides in SCENES:
        run_scene(overrides, folder)
