"""A :class:`Snapshot`: everything of a :class:`~rodfmu.Simulation` that evolves.

It is assembled from the parts' own states (each part gives ``state()`` and takes
``restore(...)``), so a field a part adds is in every snapshot without a list to
keep up to date. :mod:`rodfmu.snapshot_io` checks a snapshot against the simulation
it is loaded into and serializes it (data only, checksummed).
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, fields

import numpy as np


@dataclass
class Snapshot:
    """State of a simulation at a step boundary (a deep copy; reusable after a restore).

    t [s]; y, yd (N+1, 12) the nodal (κ, v, ω, f) and their rates; counters (n_steps,
    n_newton, n_rejected); then each part's state: model (the loads F [N/m], P_tip [N] and
    the packed parameters they run with), stepper (the start rule, the last projection's
    errors), controller (the estimator's last states y_hist and steps h_hist [s], its
    counters, dt_prev, dt_next [s], rates_trusted, the PI law's err_prev, rho_prev and
    rejected flag), pose (q0, r0 [m] of the s = 0 section, q_far, r_far [m] of the far
    support), work (W_* [J], E0 [J]), recorder (samples), clock (t_lo [s], the remainder of
    the exact time t + t_lo). The model's ``scene`` is a fingerprint (JSON of the scene
    but its loads and t_end): a state fits only a simulation of the same scene.
    """
    t: float
    y: np.ndarray
    yd: np.ndarray
    counters: dict
    model: dict
    stepper: dict
    controller: dict
    pose: dict
    work: dict
    recorder: dict
    clock: dict

    def copy(self) -> "Snapshot":
        return copy.deepcopy(self)


PARTS = tuple(f.name for f in fields(Snapshot))[4:]   # the parts, each with state()/restore()
