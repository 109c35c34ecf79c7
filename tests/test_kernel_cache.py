"""The package's numba cache: only the user's own folders, only files rodfmu's numba wrote.

Oracles: a live pickle payload (it creates a marker file when unpickled, shown on plain
``pickle.loads``) put in place of a compiled kernel's files, in a fresh process: the marker
is not created and the kernel's answer is the arithmetic one; the manifest's SHA-256
against a file changed by one byte; the folder modes and owners the rule names.
"""
from __future__ import annotations

import os
import pickle
import subprocess
import sys
import textwrap

import pytest

from rodfmu import kernel_cache as kc

KERNEL = "from numba import njit\n\n\n@njit(cache=True)\ndef twice_plus_one(x):\n    return 2 * x + 1\n"
RUN = textwrap.dedent("""
    import sys
    from pathlib import Path
    from rodfmu import kernel_cache as kc
    pkg = Path(sys.argv[1])
    kc.guard(pkg)
    sys.path.insert(0, str(pkg))
    import tinykernel
    print(tinykernel.twice_plus_one(20))
""")


class _Touch:
    """A pickle that creates a file when it is loaded."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (str(self.path), "w"))


def _run(pkg):
    out = subprocess.run([sys.executable, "-c", RUN, str(pkg)], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout.split()[-1]


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    pkg = tmp_path_factory.mktemp("pkg")
    os.chmod(pkg, 0o700)
    (pkg / "tinykernel.py").write_text(KERNEL)
    assert _run(pkg) == "41"
    return pkg, pkg / "__pycache__"


def test_numba_writes_are_recorded_in_the_manifest(compiled):
    _, cache = compiled
    files = sorted(p.name for p in cache.iterdir() if p.suffix in (".nbi", ".nbc"))
    assert files and sorted(kc.read_manifest(cache)) == files


@pytest.mark.parametrize("which", [".nbc", ".nbi"])
def test_a_cache_file_rodfmu_did_not_write_is_never_unpickled(compiled, tmp_path, which):
    pkg, cache = compiled
    marker = tmp_path / "marker"
    payload = pickle.dumps(_Touch(marker))
    pickle.loads(payload)                        # the payload is live
    assert marker.exists()
    marker.unlink()
    for path in cache.glob(f"*{which}"):
        path.write_bytes(payload)
    assert _run(pkg) == "41"                     # compiled again, not loaded
    assert not marker.exists()
    assert all(kc.verified_bytes(p) is not None for p in cache.glob("*.nb?"))


def test_a_changed_byte_is_not_verified(tmp_path):
    folder = tmp_path / "__pycache__"
    folder.mkdir(mode=0o700)
    path = folder / "m.f-1.py311.1.nbc"
    path.write_bytes(b"data")
    kc.record(path)
    assert kc.verified_bytes(path) == b"data"
    path.write_bytes(b"dat\x00")
    assert kc.verified_bytes(path) is None


@pytest.mark.parametrize("mode", [0o777, 0o720, 0o702])
def test_a_folder_others_can_write_is_not_used(tmp_path, mode):
    folder = tmp_path / "__pycache__"
    folder.mkdir()
    os.chmod(folder, mode)
    assert "writable by group or others" in kc.folder_problem(folder)


def test_a_folder_of_another_user_or_a_link_is_not_used(tmp_path):
    folder = tmp_path / "__pycache__"
    folder.mkdir(mode=0o700)
    link = tmp_path / "link"
    link.symlink_to(folder)
    assert "symbolic link" in kc.folder_problem(link)
    if os.getuid() != 0:
        pytest.skip("changing a folder's owner needs root")
    os.chown(folder, 12345, -1)
    assert "belongs to uid 12345" in kc.folder_problem(folder)


def test_an_unsafe_folder_sends_numba_to_a_private_one(tmp_path, monkeypatch):
    """A package whose __pycache__ others can write: numba is pointed at <cache>/numba."""
    from numba.core import config
    pkg = tmp_path / "pkg"
    (pkg / "__pycache__").mkdir(parents=True)
    os.chmod(pkg / "__pycache__", 0o777)
    (pkg / "k.py").write_text(KERNEL)
    monkeypatch.setenv("RODFMU_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(config, "CACHE_DIR", config.CACHE_DIR)      # restored afterwards
    report = kc.guard(pkg)
    assert "writable by group or others" in report["redirected"]
    assert config.CACHE_DIR == str(tmp_path / "cache" / "numba")
    assert all(str(f).startswith(str(tmp_path / "cache" / "numba")) for f in report["folders"])


def test_the_package_checked_its_own_folders_at_import():
    import rodfmu
    assert rodfmu.KERNEL_CACHE["folders"]
    assert all(kc.folder_problem(f) is None for f in rodfmu.KERNEL_CACHE["folders"])
