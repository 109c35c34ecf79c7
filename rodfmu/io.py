"""HDF5 files, written atomically: a temp file in the same folder, then ``os.replace``.

A crash mid-write leaves the previous file (or none), never a partial one.
"""
from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from dataclasses import asdict

import h5py
import numpy as np


@contextmanager
def atomic_h5(path):
    """Yield an open ``h5py.File`` that becomes ``path`` only if the block completes."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".h5", dir=folder)
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as fh:
            yield fh
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)          # mkstemp's 0600 would outlive the rename
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def scene_json(scene) -> str:
    """The scene as JSON (driven-end callables are named, not serialised)."""
    def default(obj):
        return getattr(obj, "__qualname__", repr(obj))
    return json.dumps(asdict(scene), default=default, sort_keys=True)


def save_simulation(sim, path) -> None:
    """Results (one dataset per output), final state and rates, the scene as JSON."""
    with atomic_h5(path) as fh:
        grp = fh.create_group("results")
        for key, value in sim.results.items():
            grp.create_dataset(key, data=np.asarray(value))
        fh.create_dataset("state", data=sim.y)
        fh.create_dataset("rates", data=sim.yd)
        fh.attrs["t"] = sim.t
        fh.attrs["scene"] = scene_json(sim.scene)
        fh.attrs["n_steps"] = sim.n_steps
        fh.attrs["n_newton"] = sim.n_newton
        fh.attrs["n_rejected"] = sim.n_rejected
