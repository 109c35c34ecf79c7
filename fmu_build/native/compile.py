"""Compile RodFMU's native FMI 2.0 face with the system C compiler.

    compile_face(out_dir, guid) -> [paths]    (used by fmu_build/build.py)

Two shared libraries, for the Python that runs this script (its headers, its libpython,
its site-packages are recorded in them):

- ``RodFMU.so``: the FMU's binary, linked to libc only (fmi2_loader.c). It finds a Python
  in the host process or loads the recorded libpython with global symbols, then loads
- ``RodFMU_python.so``: the FMI functions on top of the Python slave (fmi2_python.c), built
  against this Python's headers; its libpython symbols come from the process.

Where a piece is missing the error says what to install.
"""
from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

HERE = Path(__file__).resolve().parent
SOURCES = ("fmi2_face.h", "fmi2_loader.c", "fmi2_python.c", "face.py", "compile.py")
LOADER, FACE = "RodFMU.so", "RodFMU_python.so"


class NativeBuildError(RuntimeError):
    """Something the build needs is missing; the message says what to install."""


def platform_folder() -> str:
    """FMI 2.0 platform folder of this machine (the face is built for Linux)."""
    if not sys.platform.startswith("linux"):
        raise NativeBuildError(f"RodFMU's native FMI face is built for Linux only (this is "
                               f"{sys.platform}); build the FMU on a Linux machine")
    return "linux64" if sys.maxsize > 2 ** 32 else "linux32"


def sources_sha256() -> str:
    """Hash of the native sources (a change rebuilds the FMU)."""
    digest = hashlib.sha256()
    for name in SOURCES:
        digest.update(name.encode() + b"\0" + (HERE / name).read_bytes() + b"\0")
    return digest.hexdigest()


def compiler() -> str:
    cc = os.environ.get("CC") or "gcc"
    path = shutil.which(cc.split()[0])
    if path is None:
        raise NativeBuildError(
            f"RodFMU build: no C compiler ({cc!r} not found). RodFMU's FMI face is C code "
            "compiled at build time; install a compiler: Debian/Ubuntu `sudo apt-get install "
            "gcc`, Fedora/RHEL `sudo dnf install gcc`, Alpine `apk add build-base` "
            "(or set CC)")
    return cc


def python_facts() -> dict:
    """What the face records about this Python: headers, libpython, home, site-packages."""
    include = Path(sysconfig.get_paths()["include"])
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    if not (include / "Python.h").is_file():
        raise NativeBuildError(
            f"RodFMU build: the C headers of Python {version} are missing ({include}/Python.h). "
            f"Install them: Debian/Ubuntu `sudo apt-get install python{version}-dev`, "
            f"Fedora/RHEL `sudo dnf install python{version.replace('.', '')}-devel` or "
            f"`python3-devel`; pyenv and python.org builds have them")
    soname = sysconfig.get_config_var("INSTSONAME") or f"libpython{version}.so.1.0"
    if soname.endswith(".a"):
        soname = f"libpython{version}.so.1.0"
    candidates = [Path(sysconfig.get_config_var("LIBDIR") or "") / soname,
                  Path(sysconfig.get_config_var("LIBPL") or "") / soname,
                  Path(sys.base_prefix) / "lib" / soname,
                  Path("/usr/lib") / (sysconfig.get_config_var("MULTIARCH") or "") / soname]
    libpython = next((p for p in candidates if p.is_file()), None)
    if libpython is None:
        raise NativeBuildError(
            f"RodFMU build: this Python {version} has no shared library {soname} (looked in "
            f"{', '.join(sorted({str(p.parent) for p in candidates}))}); a host that is not "
            f"Python needs it. Install it: Debian/Ubuntu `sudo apt-get install libpython{version}`; "
            f"pyenv: `PYTHON_CONFIGURE_OPTS=--enable-shared pyenv install {sys.version.split()[0]}`")
    site_dirs = []
    try:
        import site
        site_dirs = [d for d in site.getsitepackages() if os.path.isdir(d)]
    except AttributeError:      # an old virtualenv's site module
        site_dirs = [sysconfig.get_paths()["purelib"]]
    program = getattr(sys, "_base_executable", None) or sys.executable
    return {"version": version, "include": str(include), "libpython": str(libpython.resolve()),
            "soname": soname, "home": sys.base_prefix, "program": program,
            "executable": sys.executable, "site_dirs": site_dirs}


def _c_string(text: str) -> str:
    """A C string literal (split in lines) holding ``text`` exactly."""
    lines = []
    for line in text.encode("utf-8").splitlines(keepends=True):
        out = []
        for b in line:
            ch = chr(b)
            if ch == "\\":
                out.append("\\\\")
            elif ch == '"':
                out.append('\\"')
            elif ch == "\n":
                out.append("\\n")
            elif 32 <= b < 127 and ch != "?":      # '?' escaped: no trigraphs
                out.append(ch)
            else:
                out.append(f"\\{b:03o}")
        lines.append('"' + "".join(out) + '"')
    return " \\\n    ".join(lines) or '""'      # continued lines of one macro


def build_header(guid: str, facts: dict) -> str:
    source = (HERE / "face.py").read_text()
    module = "_rodfmu_face_" + hashlib.sha256(source.encode()).hexdigest()[:12]
    defs = {
        "RODFMU_GUID": guid, "RODFMU_PY_VERSION": facts["version"],
        "RODFMU_LIBPYTHON": facts["libpython"], "RODFMU_LIBPYTHON_SONAME": facts["soname"],
        "RODFMU_PY_HOME": facts["home"], "RODFMU_PY_PROGRAM": facts["program"],
        "RODFMU_PY_EXECUTABLE": facts["executable"],
        "RODFMU_SITE_DIRS": "\n".join(facts["site_dirs"]), "RODFMU_FACE_FILE": FACE,
        "RODFMU_FACE_MODULE": module,
    }
    lines = ["/* generated by fmu_build/native/compile.py: do not edit */"]
    lines += [f"#define {k} {_c_string(v)}" for k, v in defs.items()]
    lines.append(f"#define RODFMU_FACE_SOURCE \\\n    {_c_string(source)}")
    return "\n".join(lines) + "\n"


def _run(cmd: list, what: str) -> None:
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise NativeBuildError(f"RodFMU build: compiling {what} failed:\n$ {' '.join(cmd)}\n"
                               f"{done.stdout}{done.stderr}")


def compile_face(out_dir, guid: str) -> list[Path]:
    """Compile both libraries into ``out_dir``; returns their paths (loader first)."""
    platform_folder()
    cc = compiler()
    facts = python_facts()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    gen = out_dir / "generated"
    gen.mkdir(exist_ok=True)
    (gen / "rodfmu_build.h").write_text(build_header(guid, facts))
    flags = [*cc.split(), "-shared", "-fPIC", "-O2", "-std=gnu11", "-Wall", "-Wextra",
             "-Wno-unused-parameter", "-fvisibility=hidden", f"-I{HERE}", f"-I{gen}"]
    loader, face = out_dir / LOADER, out_dir / FACE
    _run([*flags, "-o", str(loader), str(HERE / "fmi2_loader.c"), "-ldl", "-lpthread"],
         "the FMI loader (fmi2_loader.c)")
    # no -lpython: its symbols come from the process (a host Python, or the libpython the
    # loader made global), so one build serves both and never loads a second libpython
    _run([*flags, f"-I{facts['include']}", "-o", str(face), str(HERE / "fmi2_python.c"),
          "-lpthread", "-lm"], "the Python face (fmi2_python.c)")
    shutil.rmtree(gen)
    return [loader, face]


def describe() -> dict:
    """What a build here would record (for the FMU's resources/native_build.json)."""
    facts = python_facts()
    return {"native_sha256": sources_sha256(), "python": facts["version"],
            "python_full": sys.version.split()[0], "libpython": facts["libpython"],
            "site_dirs": facts["site_dirs"], "platform": platform_folder(),
            "machine": platform.machine()}


if __name__ == "__main__":
    import json
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "build/native")
    print(json.dumps({"libraries": [str(p) for p in compile_face(out, "test-guid")],
                      **describe()}, indent=1))
