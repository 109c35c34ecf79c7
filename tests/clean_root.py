"""A clean Debian 12 root without Python, and the C host run in it as nobody: shared by
tests/test_fmu_clean_root.py and benchmarks/bench_fmu.py (first initialization there)."""
from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from pathlib import Path

from rodfmu.io import cache_root

DEBIAN = cache_root() / "debian-bookworm"      # kept between runs and clones (about 250 MB)
NOBODY = 65534
MIRROR = "http://deb.debian.org/debian"


def _debootstrap() -> str:
    exe = shutil.which("debootstrap") or "/usr/sbin/debootstrap"
    if not Path(exe).exists():
        subprocess.run(["apt-get", "update", "-q"], capture_output=True, timeout=600)
        subprocess.run(["apt-get", "install", "-y", "-q", "debootstrap"], check=True,
                       capture_output=True, timeout=600)
        exe = shutil.which("debootstrap") or "/usr/sbin/debootstrap"
    return exe


def make_root(folder: Path = DEBIAN) -> Path:
    """``debootstrap --variant=minbase bookworm`` into ``folder`` once (about 2 minutes);
    needs root. Raises if the root has a Python."""
    if not (folder / ".ready").exists():
        if folder.exists():
            shutil.rmtree(folder)
        folder.parent.mkdir(parents=True, exist_ok=True)
        done = subprocess.run([_debootstrap(), "--variant=minbase", "bookworm", str(folder),
                               MIRROR], capture_output=True, text=True, timeout=1800)
        if done.returncode != 0:
            raise RuntimeError(f"debootstrap failed: {done.stderr[-2000:]}")
        (folder / ".ready").write_text("debootstrap --variant=minbase bookworm\n")
    if list(folder.glob("usr/bin/python*")):
        raise RuntimeError(f"{folder} has a Python: it is not a clean root")
    return folder


class Proc:
    """/proc mounted in the root while in use (the kernel's view of processes and CPUs)."""

    def __init__(self, root: Path):
        self.target = root / "proc"

    def __enter__(self):
        self.mounted = os.path.ismount(self.target)
        if not self.mounted:
            subprocess.run(["mount", "-t", "proc", "proc", str(self.target)], check=True)
        return self

    def __exit__(self, *exc):
        if not self.mounted:
            subprocess.run(["umount", "-l", str(self.target)], check=False)


def install(root: Path, fmu: Path, host: Path, name: str = "rodfmu-test") -> Path:
    """The FMU unzipped (as hosts do: no mode bits) and the C host copied into
    ``root/opt/<name>``, owned by nobody; returns that folder as seen inside the root."""
    work = root / "opt" / name
    if work.exists():
        shutil.rmtree(work)
    (work / "fmu").mkdir(parents=True)
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(work / "fmu")
    shutil.copy(host, work / "host")
    for path in [work, *work.rglob("*")]:
        os.chown(path, NOBODY, NOBODY, follow_symlinks=False)
    return Path("/opt") / name


def run_host(root: Path, inside: Path, host_args: list, timeout=600):
    """The C host in ``root`` as nobody with an empty environment."""
    args = ["chroot", f"--userspec={NOBODY}:{NOBODY}", str(root), "/usr/bin/env", "-i",
            str(inside / "host"), str(inside / "fmu" / "binaries" / "linux64" / "RodFMU.so"),
            (inside / "fmu" / "resources").as_uri(), *host_args]
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout)
