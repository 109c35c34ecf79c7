"""examples/demo.py shows flapping: its run snaps through the end-to-end axis again and again
(the signature of flapping, as in test_example_scenes.py), it says what it does, and it writes
its results and plot where -o asks, nowhere else."""
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def test_demo_flaps_and_writes_where_asked(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "demo.py"), "--N", "16",
                           "--dt", "0.02", "--t-end", "8", "-o", str(out)],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr
    assert all(step in proc.stdout for step in ("1/3 base state", "2/3 flapping", "3/3 plot"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert {"demo.h5", "demo.png"} <= {p.name for p in out.iterdir()}
    with h5py.File(out / "demo.h5") as fh:
        x = fh["results/r_mid"][:, 0]
    moving = x[np.abs(x) > 1e-3 * np.abs(x).max()]
    assert int(np.sum(np.sign(moving[1:]) != np.sign(moving[:-1]))) >= 4   # snaps through
