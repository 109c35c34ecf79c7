"""RodFMU on a clean Linux with no Python: what a recipient of the FMU has.

A Debian 12 root made by ``debootstrap --variant=minbase bookworm`` (no Python in it; made
once and kept in ``~/.cache/rodfmu/debian-bookworm/``, tests/clean_root.py), the FMU extracted into it
as a host would, and the plain C host of test_fmu_hosts.py run there by ``chroot`` as the
unprivileged user 65534 with an empty environment (``env -i``). Oracle: fmpy's numbers for
the same scene in this venv, to 1e-12 of each output's scale.

It needs root (debootstrap, chroot, mounting /proc); as another user it is skipped. debootstrap
is installed from Debian's packages if missing.
"""
from __future__ import annotations

import os

import pytest
from fmpy import read_model_description

import clean_root
from test_fmu import fmu, fmu_cache  # noqa: F401  (fixtures)
from test_fmu_hosts import (OUTPUTS, SMALL, _logged, assert_rows_equal_fmpy, c_host,  # noqa: F401
                            typed)

H = 0.01


@pytest.fixture(scope="session")
def debian_root():
    if os.geteuid() != 0:
        pytest.skip("making and entering a Debian root needs root (debootstrap, chroot)")
    return clean_root.make_root()


def test_the_fmu_runs_in_a_clean_root_as_nobody_with_an_empty_environment(
        debian_root, c_host, fmu):
    """No Python, no HOME, no PATH, user 65534: the C host instantiates, sets parameters,
    steps and reads the outputs, and they are fmpy's numbers. The FMU is unzipped as a
    host would (Python's zipfile keeps no mode bits): the face makes its runtime executable."""
    md = read_model_description(fmu)
    by_name = {v.name: v for v in md.modelVariables}
    kind = {"Real": "r", "Integer": "i", "Enumeration": "i", "Boolean": "b"}
    args = [md.guid, "run", "0.1", str(H),
            ",".join(str(by_name[n].valueReference) for n in OUTPUTS)]
    args += [f"{kind[by_name[k].type]}:{by_name[k].valueReference}={v!r}"
             for k, v in typed(fmu, SMALL).items()]
    with clean_root.Proc(debian_root):
        inside = clean_root.install(debian_root, fmu, c_host)
        done = clean_root.run_host(debian_root, inside, args)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    assert not [m for m in _logged(done.stderr) if m[0] >= 3], done.stderr[-3000:]
    assert_rows_equal_fmpy(done.stdout, fmu, SMALL)
