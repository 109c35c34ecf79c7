"""Build RodFMU.fmu: an FMU that needs nothing on the target but Linux x86-64.

    python -m rodfmu.fmu.build [-o build/RodFMU.fmu] [--if-stale]

What goes into it (docs/fmu.md says why each piece is there):

- ``binaries/linux64/RodFMU.so``: the FMI face (``rodfmu/fmu/native``, C, links libc only),
  compiled here with the system C compiler;
- ``resources/runtime/rodfmu-runtime/``: the model process, :mod:`rodfmu.fmu.runtime` frozen
  by PyInstaller with its own CPython, numpy, numba and the parts of scipy the base states
  use (no h5py, matplotlib, dask, fmpy);
- ``resources/kernels/``: numba's compiled kernels for a generic x86-64 CPU, made by running
  the frozen runtime once over every code path (:mod:`rodfmu.fmu.warmup`), the defaults'
  base states, and their manifest, whose SHA-256 is compiled into the face;
- ``modelDescription.xml`` (from :class:`rodfmu.fmu.slave.RodFMU`) and
  ``documentation/index.html``.

The frozen runtime and kernels take 2–3 minutes; they are kept in a cache folder
(``$RODFMU_CACHE_DIR/fmu-runtime/<build id>``), keyed by a hash of the package's sources, so
that a rebuild of the same sources takes seconds.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import uuid
import zipfile
from pathlib import Path
from xml.etree.ElementTree import tostring

PACKAGE = Path(__file__).resolve().parents[1]       # the rodfmu package being built
NATIVE = Path(__file__).resolve().parent / "native"
RUNTIME_NAME = "rodfmu-runtime"
PLATFORM = "linux64"
BUILD_INFO = "resources/build.json"
# What the model process imports by name (importlib), so PyInstaller's analysis cannot see it.
HIDDEN = ("rodfmu.fmu.slave", "rodfmu.fmu.warmup", "rodfmu.base_state", "rodfmu.snapshot_io",
          "rodfmu.simulation", "rodfmu.scene")
# What the model process never imports; left out to keep the FMU small (docs/fmu.md).
EXCLUDED = ("h5py", "matplotlib", "dask", "distributed", "tkinter", "IPython", "fmpy", "PIL",
            "imageio", "imageio_ffmpeg", "pytest", "tqdm", "pandas", "setuptools",
            "pkg_resources", "rodfmu.viz", "rodfmu.cli", "rodfmu.sweep", "rodfmu.orbits",
            "rodfmu.onset", "scipy.optimize", "scipy.stats", "scipy.integrate",
            "scipy.interpolate", "scipy.signal", "scipy.spatial", "scipy.io", "scipy.ndimage",
            "scipy.special", "scipy.fft", "scipy.fftpack", "scipy.cluster",
            "scipy.odr", "scipy.datasets", "scipy.differentiate", "numba.np.ufunc.tbbpool",
            "numba.np.ufunc.omppool")
_GUID_NAMESPACE = uuid.UUID("5a0f3c1e-52f4-4e55-9a43-726f64666d75")


class BuildError(RuntimeError):
    """Something the build needs is missing or failed; the message says what to do."""


def say(text: str) -> None:
    print(f"rodfmu fmu build: {text}", file=sys.stderr, flush=True)


# --- identity -------------------------------------------------------------------------------------
def tree_sha256(folder: Path) -> str:
    """SHA-256 over the relative paths and contents of a package's source files (caches,
    compiled files and dotfiles left out)."""
    digest = hashlib.sha256()
    for path in sorted(Path(folder).rglob("*")):
        rel = path.relative_to(folder)
        if (path.is_dir() or "__pycache__" in rel.parts or path.suffix in (".pyc", ".so")
                or any(p.startswith(".") for p in rel.parts)):
            continue
        digest.update(rel.as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def package_version(package: Path = PACKAGE) -> str:
    text = (package / "__init__.py").read_text()
    return re.search(r'^__version__ = "([^"]+)"', text, re.M).group(1)


def build_id(package: Path = PACKAGE) -> str:
    """``<version>+<12 hex digits of the sources' hash>``: what the FMU reports and checks."""
    return f"{package_version(package)}+{tree_sha256(package)[:12]}"


# --- the frozen runtime and its kernels -------------------------------------------------------------
def _cache_folder() -> Path:
    from ..io import cache_root
    return cache_root() / "fmu-runtime"


def _run(cmd: list, what: str, **kwargs) -> subprocess.CompletedProcess:
    done = subprocess.run(cmd, capture_output=True, text=True, **kwargs)
    if done.returncode != 0:
        raise BuildError(f"{what} failed (exit {done.returncode}):\n{done.stderr[-4000:]}")
    return done


def freeze_runtime(dest: Path, work: Path) -> Path:
    """PyInstaller, one folder: ``dest/rodfmu-runtime/rodfmu-runtime`` and its libraries."""
    try:
        import PyInstaller  # noqa: F401
    except ImportError:
        raise BuildError("building the FMU needs PyInstaller: pip install 'rodfmu[fmu]' "
                         "(or pip install pyinstaller)") from None
    entry = work / "rodfmu_runtime.py"
    # numba reads NUMBA_CPU_NAME when it is imported: set it before anything can import it
    entry.write_text("import os, sys\nfrom rodfmu.fmu.runtime import kernel_cpu, main\n"
                     "os.environ['NUMBA_CPU_NAME'] = kernel_cpu(sys.argv[1:])\n"
                     "os.environ['NUMBA_CPU_FEATURES'] = ''\n"
                     "os.environ.pop('NUMBA_CACHE_DIR', None)\nsys.exit(main())\n")
    cmd = [sys.executable, "-m", "PyInstaller", "--noconfirm", "--onedir", "--name",
           RUNTIME_NAME, "--log-level", "ERROR", "--distpath", str(dest), "--workpath",
           str(work / "pyi"), "--specpath", str(work), "--paths", str(PACKAGE.parent)]
    for name in HIDDEN:
        cmd += ["--hidden-import", name]
    for name in EXCLUDED:
        cmd += ["--exclude-module", name]
    _run(cmd + [str(entry)], "PyInstaller")
    folder = dest / RUNTIME_NAME
    slim_runtime(folder)
    return folder


def slim_runtime(folder: Path) -> None:
    """What a zip would double or never needs, out of the frozen folder.

    - PyInstaller links the wheels' bundled libraries (OpenBLAS, gfortran: ``numpy.libs/``,
      ``scipy.libs/``) into the top folder too; zip stores a link as a second copy (50 MB)
      and the extension modules find the libraries through their own RPATH, so the links go;
    - the symbol tables of LLVM, libpython and the standard library's extension modules are
      not needed to run (the wheels' libraries are left as they are: ``strip`` breaks
      OpenBLAS's loading, "ELF load command address/offset not page-aligned").
    """
    for path in list(folder.rglob("*")):
        if path.is_symlink() and path.resolve().is_relative_to(folder.resolve()):
            path.unlink()
    if shutil.which("strip") is None:
        return
    internal = folder / "_internal"
    libs = [*folder.rglob("libllvmlite.so"), *internal.glob("libpython3*.so*"),
            *internal.glob("python3*/lib-dynload/*.so")]
    for lib in libs:
        subprocess.run(["strip", "--strip-unneeded", str(lib)], check=False)


def warm_kernels(runtime: Path, kernels: Path, ident: str) -> str:
    """Run the frozen runtime over every code path, once per target CPU: numba's kernels and
    the defaults' base states into ``kernels``; returns the manifest's SHA-256."""
    from .runtime import CPU_TARGETS, write_manifest
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "NUMBA_"))}
    for cpu in reversed(CPU_TARGETS):           # generic first: it writes the base states
        _run([str(runtime / RUNTIME_NAME), "warm", "--kernels", str(kernels), "--cpu", cpu,
              "--build", ident], f"compiling the kernels for {cpu} in the frozen runtime",
             env=env)
    return write_manifest(str(kernels))


def runtime_and_kernels(ident: str, rebuild: bool = False, cache_dir=None) -> tuple:
    """(runtime folder, kernels folder, manifest SHA-256, x of the glibc 2.x the runtime
    needs), from the cache or built now.

    One build at a time per cache folder (a lock file): a second process waits for the
    first and then uses its result."""
    import fcntl
    cache = Path(cache_dir or _cache_folder())
    cache.mkdir(parents=True, exist_ok=True)
    home = cache / ident
    with open(cache / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        stamp = home / "complete.json"
        if stamp.is_file() and not rebuild:
            done = json.loads(stamp.read_text())
            return home / RUNTIME_NAME, home / "kernels", done["manifest"], done["glibc"]
        if home.exists():
            shutil.rmtree(home)
        home.mkdir(parents=True)
        with tempfile.TemporaryDirectory(prefix="rodfmu-freeze-") as work:
            start = time.perf_counter()
            say("freezing the model process with PyInstaller (about a minute, once per "
                "version of the sources) ...")
            runtime = freeze_runtime(home, Path(work))
            say(f"  done in {time.perf_counter() - start:.0f} s; compiling the kernels for "
                "x86-64-v3 and generic x86-64 CPUs (about two minutes) ...")
            start = time.perf_counter()
            manifest = warm_kernels(runtime, home / "kernels", ident)
            say(f"  done in {time.perf_counter() - start:.0f} s")
        glibc = required_glibc(runtime)     # read once: the runtime is 280 MB
        stamp.write_text(json.dumps({"manifest": manifest, "glibc": glibc}))
        _prune(cache, keep=2)
    return runtime, home / "kernels", manifest, glibc


def _prune(cache: Path, keep: int) -> None:
    """Remove all but the ``keep`` newest runtimes (about 290 MB each) from ``cache``."""
    builds = sorted((p for p in cache.iterdir() if (p / "complete.json").is_file()),
                    key=lambda p: (p / "complete.json").stat().st_mtime, reverse=True)
    for old in builds[keep:]:
        shutil.rmtree(old, ignore_errors=True)


# --- the C face --------------------------------------------------------------------------------------
def compiler() -> str:
    cc = os.environ.get("CC") or "gcc"
    if shutil.which(cc.split()[0]) is None:
        raise BuildError(f"no C compiler ({cc!r} not found): RodFMU's FMI face is C code "
                         "compiled at build time; install one (Debian/Ubuntu: apt-get install "
                         "gcc; Fedora: dnf install gcc) or set CC")
    return cc


def compile_face(out: Path, guid: str, ident: str, manifest: str) -> Path:
    """``out/RodFMU.so`` with the GUID, build id and manifest hash compiled in."""
    header = out / "rodfmu_build.h"
    header.write_text(f'#define RODFMU_GUID "{guid}"\n#define RODFMU_BUILD_ID "{ident}"\n'
                      f'#define RODFMU_KERNELS_MANIFEST "{manifest}"\n')
    library = out / "RodFMU.so"
    cmd = compiler().split() + ["-std=c11", "-O2", "-fPIC", "-shared", "-fvisibility=hidden",
                                "-Wall", "-Wextra", "-Werror", "-Wno-format-truncation", "-I", str(out), "-o",
                                str(library), str(NATIVE / "rodfmu_fmi2.c"), "-lm"]
    _run(cmd, "compiling the FMI face")
    return library


def required_glibc(*paths: Path) -> int:
    """x of the newest GLIBC_2.x symbol version any library or program in ``paths`` (files,
    or folders searched whole) needs: the FMU runs on glibc 2.x and newer."""
    newest = 17
    pattern = re.compile(rb"GLIBC_2\.(\d+)(?:\.(\d+))?\x00")
    for top in paths:
        for path in (top.rglob("*") if top.is_dir() else [top]):
            if path.is_file() and (".so" in path.name or os.access(path, os.X_OK)):
                for m in pattern.finditer(path.read_bytes()):
                    newest = max(newest, int(m.group(1)))
    return newest


# --- the FMU --------------------------------------------------------------------------------------
def model_description(ident: str) -> tuple:
    """(modelDescription.xml bytes, GUID) of this build; the GUID follows from the build id."""
    from . import slave
    slave.BUILD.update(id=ident, version=ident.partition("+")[0])
    instance = slave.RodFMU(instance_name="build")
    instance.guid = uuid.uuid5(_GUID_NAMESPACE, ident)
    root = instance.to_xml({"needsExecutionTool": False, "canGetAndSetFMUstate": True,
                            "canSerializeFMUstate": True})
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root), str(instance.guid)


def _add_tree(zf: zipfile.ZipFile, folder: Path, prefix: str) -> None:
    for path in sorted(folder.rglob("*")):
        if path.is_file():
            info = zipfile.ZipInfo.from_file(path, f"{prefix}/{path.relative_to(folder)}")
            info.compress_type = zipfile.ZIP_DEFLATED
            with open(path, "rb") as f:
                zf.writestr(info, f.read())         # keeps the mode bits (executables)


def build_fmu(dest: Path = Path("build/RodFMU.fmu"), rebuild_runtime: bool = False,
              cache_dir=None) -> Path:
    """Write the FMU to ``dest`` (built in a temporary file, then renamed) and return it.

    ``cache_dir``: where the frozen runtime and kernels are kept between builds (default
    ``$RODFMU_CACHE_DIR/fmu-runtime``)."""
    if not sys.platform.startswith("linux") or sys.maxsize < 2 ** 32:
        raise BuildError("RodFMU is built on and for Linux x86-64")
    compiler()                          # say what is missing before anything long
    ident = build_id()
    runtime, kernels, manifest, runtime_glibc = runtime_and_kernels(ident, rebuild_runtime,
                                                                     cache_dir)
    xml, guid = model_description(ident)
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="rodfmu-face-") as tmp:
        library = compile_face(Path(tmp), guid, ident, manifest)
        glibc = f"2.{max(runtime_glibc, required_glibc(library))}"          # the face too
        files = {"modelDescription.xml": xml}
        from .crosscheck import add_documentation
        add_documentation(files, glibc)
        info = {"build": ident, "guid": guid, "python": sys.version.split()[0],
                "glibc": glibc, "kernels_manifest": manifest}
        files[BUILD_INFO] = (json.dumps(info, indent=1) + "\n").encode()
        partial = dest.with_name(dest.name + ".partial")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
            for name, data in files.items():
                zf.writestr(name, data)
            zf.write(library, f"binaries/{PLATFORM}/RodFMU.so")
            _add_tree(zf, runtime, f"resources/runtime/{RUNTIME_NAME}")
            _add_tree(zf, kernels, "resources/kernels")
        os.replace(partial, dest)
    return dest


def is_current(fmu: Path) -> bool:
    """True if ``fmu`` exists and was built from the current sources."""
    try:
        with zipfile.ZipFile(fmu) as zf:
            return json.loads(zf.read(BUILD_INFO))["build"] == build_id()
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return False


def ensure_fmu(dest: Path = Path("build/RodFMU.fmu"), cache_dir=None) -> Path:
    """Build ``dest`` unless it is already built from the current sources."""
    return Path(dest) if is_current(Path(dest)) else build_fmu(dest, cache_dir=cache_dir)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="rodfmu fmu build", description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", default="build/RodFMU.fmu",
                        help="the FMU to write (default: %(default)s)")
    parser.add_argument("--if-stale", action="store_true",
                        help="do nothing if the FMU is already built from the current sources")
    parser.add_argument("--cache", default=None,
                        help="folder of the frozen runtimes kept between builds (default: "
                             "$RODFMU_CACHE_DIR/fmu-runtime)")
    parser.add_argument("--rebuild-runtime", action="store_true",
                        help="freeze the runtime and compile the kernels again, not from the cache")
    args = parser.parse_args(argv)
    dest = Path(args.output)
    try:
        if args.if_stale and is_current(dest):
            print(f"{dest} is current ({build_id()})")
            return 0
        start = time.perf_counter()
        path = build_fmu(dest, args.rebuild_runtime, args.cache)
    except BuildError as err:
        print(f"rodfmu fmu build: {err}", file=sys.stderr)
        return 2
    print(f"{path}  ({build_id()}, {path.stat().st_size / 2 ** 20:.0f} MiB, "
          f"{time.perf_counter() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
