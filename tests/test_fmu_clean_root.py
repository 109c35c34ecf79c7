"""RodFMU on a clean Linux with no Python: what a recipient of the FMU has.

A Debian 12 root made by ``debootstrap --variant=minbase bookworm`` (no Python in it; made
once and kept in ``build/debian-bookworm/``), the FMU extracted into it, and the plain C host
of test_fmu_hosts.py run there by ``chroot`` as the unprivileged user 65534 with an empty
environment (``env -i``). Oracle: fmpy's numbers for the same scene in this venv, to 1e-12 of
each output's scale.

It needs root (debootstrap, chroot, mounting /proc); as another user it is skipped. debootstrap
is installed from Debian's packages if missing.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from test_fmu import fmu, fmu_cache  # noqa: F401  (fixtures)
from test_fmu_hosts import (OUTPUTS, SMALL, _logged, assert_rows_equal_fmpy, c_host,  # noqa: F401
                            typed)

ROOT = Path(__file__).resolve().parents[1]
DEBIAN = ROOT / "build" / "debian-bookworm"
NOBODY = "65534:65534"
H = 0.01


def _need_root():
    if os.geteuid() != 0:
        pytest.skip("making and entering a Debian root needs root (debootstrap, chroot)")


def _debootstrap() -> str:
    exe = shutil.which("debootstrap") or "/usr/sbin/debootstrap"
    if not Path(exe).exists():
        subprocess.run(["apt-get", "update", "-q"], capture_output=True, timeout=600)
        subprocess.run(["apt-get", "install", "-y", "-q", "debootstrap"], check=True,
                       capture_output=True, timeout=600)
        exe = shutil.which("debootstrap") or "/usr/sbin/debootstrap"
    return exe


@pytest.fixture(scope="session")
def debian_root():
    """A minimal Debian 12 root without Python (made once, about 2 minutes)."""
    _need_root()
    if not (DEBIAN / ".ready").exists():
        if DEBIAN.exists():
            shutil.rmtree(DEBIAN)
        DEBIAN.parent.mkdir(parents=True, exist_ok=True)
        done = subprocess.run([_debootstrap(), "--variant=minbase", "bookworm", str(DEBIAN),
                               "http://deb.debian.org/debian"], capture_output=True, text=True,
                              timeout=1800)
        assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
        (DEBIAN / ".ready").write_text("debootstrap --variant=minbase bookworm\n")
    assert not list(DEBIAN.glob("usr/bin/python*")), "the clean root must have no Python"
    return DEBIAN


@pytest.fixture
def proc_mounted(debian_root):
    target = debian_root / "proc"
    mounted = os.path.ismount(target)
    if not mounted:
        subprocess.run(["mount", "-t", "proc", "proc", str(target)], check=True)
    yield
    if not mounted:
        subprocess.run(["umount", "-l", str(target)], check=False)


def test_the_fmu_runs_in_a_clean_root_as_nobody_with_an_empty_environment(
        debian_root, proc_mounted, c_host, fmu):
    """No Python, no HOME, no PATH, user 65534: the C host instantiates, sets parameters,
    steps and reads the outputs, and they are fmpy's numbers. The FMU is unzipped as a
    host would (Python's zipfile keeps no mode bits): the face makes its runtime executable."""
    work = debian_root / "opt" / "rodfmu-test"
    if work.exists():
        shutil.rmtree(work)
    (work / "fmu").mkdir(parents=True)
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(work / "fmu")
    shutil.copy(c_host, work / "host")
    for path in [work, *work.rglob("*")]:
        os.chown(path, 65534, 65534, follow_symlinks=False)
    md = read_model_description(fmu)
    by_name = {v.name: v for v in md.modelVariables}
    kind = {"Real": "r", "Integer": "i", "Enumeration": "i", "Boolean": "b"}
    inside = Path("/opt/rodfmu-test")
    args = ["chroot", f"--userspec={NOBODY}", str(debian_root), "/usr/bin/env", "-i",
            str(inside / "host"), str(inside / "fmu" / "binaries" / "linux64" / "RodFMU.so"),
            (inside / "fmu" / "resources").as_uri(), md.guid, "run", "0.1", str(H),
            ",".join(str(by_name[n].valueReference) for n in OUTPUTS)]
    args += [f"{kind[by_name[k].type]}:{by_name[k].valueReference}={v!r}"
             for k, v in typed(fmu, SMALL).items()]
    done = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    assert not [m for m in _logged(done.stderr) if m[0] >= 3], done.stderr[-3000:]
    assert_rows_equal_fmpy(done.stdout, fmu, SMALL)
