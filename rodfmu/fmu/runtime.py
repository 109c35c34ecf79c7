"""RodFMU's model process: one FMU instance, served to the C face over a socket.

The FMU's C face (``binaries/linux64/RodFMU.so``, source ``rodfmu/fmu/native``) starts this
program, frozen with its own CPython, numpy and numba (``resources/runtime/``), once per
``fmi2Instantiate``, and forwards each FMI call as a request (:mod:`rodfmu.fmu.protocol`).
The host's own Python, if it has one, is never used.

    rodfmu-runtime serve --fd 3 --kernels DIR --manifest SHA256 --build ID
    rodfmu-runtime warm --kernels DIR --cpu NAME --build ID   (at build time, per target)

What it guarantees:

- **Ready kernels.** numba's compiled kernels are shipped in the FMU (``DIR``), made at build
  time for two targets: ``x86-64-v3`` (AVX2 and FMA: Intel since 2013, AMD since 2015;
  1.5x faster here) and ``generic`` (any x86-64); the process takes the best one its CPU
  runs (:func:`kernel_cpu`). Before numba sees one of them, every file is checked against
  the manifest, whose SHA-256 the C face carries; the verified bytes are copied into a
  private folder (mode 0700) and only that copy is used. A file that does not match is never
  read by numba (its cache files are pickles): the kernel is compiled instead, and the host
  is told.
- **No orphan.** A watchdog thread ends the process when its socket closes or its parent
  changes (the host exited or was killed without fmi2FreeInstance).
- **Statuses, not crashes.** A Python exception in a slave method becomes the status of its
  ``fmi2_status`` attribute (default fmi2Error) with its message; the process goes on.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import re
import shutil
import socket
import sys
import tempfile
import threading
import time
import traceback
from typing import Optional

from . import protocol as P

OK, WARNING, DISCARD, ERROR, FATAL = range(5)
STATUS_OF = {"ok": OK, "warning": WARNING, "discard": DISCARD, "error": ERROR, "fatal": FATAL}
CATEGORY_OF = {OK: "logAll", WARNING: "logStatusWarning", DISCARD: "logStatusDiscard",
               ERROR: "logStatusError", FATAL: "logStatusFatal"}
MANIFEST = "MANIFEST.json"       # {relative path: sha256} of the shipped kernels
DEFAULT_SPIN_US = 200.0         # µs of watching the socket before blocking (Channel)
CPU_TARGETS = ("x86-64-v3", "generic")   # the shipped kernel sets, best first
# what x86-64-v3 needs of a CPU, as Linux names the flags in /proc/cpuinfo (LZCNT is "abm")
V3_FLAGS = frozenset({"avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe", "xsave"})
KERNEL_FOLDER = "rodfmu-kernels-"   # + <pid>-<random>: a model process's verified copy
SHIPPED = (".nbi", ".nbc", ".npz")   # numba's index and data files; base states (numbers only)


# --- the shipped numba kernels -----------------------------------------------------------------
def manifest_digest(text: bytes) -> str:
    return hashlib.sha256(text).hexdigest()


def kernel_cpu(argv=()) -> str:
    """The kernel set to use: ``--cpu NAME`` if given (the build), else x86-64-v3 where the
    CPU has its features, else generic. numba reads it (NUMBA_CPU_NAME) when it is imported."""
    argv = list(argv)
    if "--cpu" in argv[:-1]:
        return argv[argv.index("--cpu") + 1]
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((set(line.split(":", 1)[1].split()) for line in f
                          if line.startswith("flags")), set())
    except OSError:
        flags = set()
    return CPU_TARGETS[0] if V3_FLAGS <= flags else CPU_TARGETS[-1]


def private_kernel_folder(tmp: str = None) -> str:
    """A new folder (mode 0700) for this process's verified kernels,
    ``rodfmu-kernels-<pid>-<random>`` in the temporary folder; the folders of model
    processes of this user that are gone (killed before they could remove their own) are
    removed first."""
    tmp = tmp or tempfile.gettempdir()
    for entry in os.scandir(tmp):
        stale = re.fullmatch(re.escape(KERNEL_FOLDER) + r"(\d+)-\w+", entry.name)
        try:
            if (stale and entry.is_dir(follow_symlinks=False)
                    and entry.stat(follow_symlinks=False).st_uid == os.getuid()
                    and not _alive(int(stale.group(1)))):
                shutil.rmtree(entry.path, ignore_errors=True)
        except OSError:
            continue
    return tempfile.mkdtemp(prefix=f"{KERNEL_FOLDER}{os.getpid()}-", dir=tmp)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def verified_kernels(shipped: str, expected_manifest: str, cpu: str, private: str) -> tuple:
    """Copy the shipped kernels of target ``cpu`` (and the base states) that match the
    manifest into the folder ``private`` (:func:`private_kernel_folder`).

    Returns (number of kernels copied, list of problems). The manifest itself must have the
    SHA-256 the C face carries; a file is copied only from the bytes that were hashed (no
    second read that could differ).
    """
    problems: list = []
    try:
        with open(os.path.join(shipped, MANIFEST), "rb") as f:
            text = f.read(1 << 20)
    except OSError as err:
        return 0, [f"no kernel manifest ({err.strerror})"]
    if manifest_digest(text) != expected_manifest:
        return 0, ["the kernel manifest does not match this FMU's binary"]
    copied = 0
    for name, digest in sorted(json.loads(text).items()):
        folder, _, base = name.rpartition("/")
        if folder not in ("", *CPU_TARGETS) or not base.endswith(SHIPPED) \
                or base.startswith("."):
            problems.append(f"{name!r}: not a kernel file name")
            continue
        if folder not in ("", cpu):
            continue                        # the other target's kernels
        try:
            with open(os.path.join(shipped, name), "rb") as f:
                data = f.read()
        except OSError as err:
            problems.append(f"{name}: {err.strerror}")
            continue
        if hashlib.sha256(data).hexdigest() != digest:
            problems.append(f"{name}: checksum mismatch")
            continue
        with open(os.path.join(private, base), "wb") as f:
            f.write(data)
        copied += 1
    return copied, problems


def install_locator(folder: str, stamp: str) -> None:
    """Make numba cache rodfmu's kernels in ``folder``, keyed by ``stamp`` (the build), not by
    source files: a frozen program has none, and an extraction folder changes every run."""
    from numba.core import caching

    class ShippedKernels(caching._CacheLocator):
        def __init__(self, py_func):
            self._module = py_func.__module__

        def ensure_cache_path(self):
            os.makedirs(folder, exist_ok=True)

        def get_cache_path(self):
            return folder

        def get_source_stamp(self):
            return stamp

        def get_disambiguator(self):
            return self._module

        @classmethod
        def from_function(cls, py_func, py_file):
            module = getattr(py_func, "__module__", "") or ""
            return cls(py_func) if module.split(".")[0] == "rodfmu" else None

    caching.CacheImpl._locator_classes.insert(0, ShippedKernels)


def write_manifest(folder: str) -> str:
    """Write the manifest of the kernels in ``folder`` (and its target sub-folders); returns
    its SHA-256."""
    entries = {}
    for sub in ("", *CPU_TARGETS):
        where = os.path.join(folder, sub)
        for name in sorted(os.listdir(where)) if os.path.isdir(where) else ():
            if name.endswith(SHIPPED):
                with open(os.path.join(where, name), "rb") as f:
                    entries[f"{sub}/{name}".lstrip("/")] = hashlib.sha256(f.read()).hexdigest()
    text = (json.dumps(entries, indent=0, sort_keys=True) + "\n").encode()
    with open(os.path.join(folder, MANIFEST), "wb") as f:
        f.write(text)
    return manifest_digest(text)


# --- exceptions and log messages -> (status, category, text) -------------------------------------
def describe(exc: BaseException, where: str) -> tuple:
    """(FMI status, message) of an exception raised by a slave method called for ``where``.

    ``exc.fmi2_status`` ("warning", "discard", "error", "fatal") chooses the status; without
    it the status is fmi2Error (this instance cannot go on, the process can). A message that
    does not start with "RodFMU" gets the FMI function, the exception type and the innermost
    source line, so that a bug is findable.
    """
    status = STATUS_OF.get(str(getattr(exc, "fmi2_status", "error")).lower(), ERROR)
    status = ERROR if status == OK else status
    text = str(exc) or type(exc).__name__
    if not text.startswith("RodFMU"):
        frames = traceback.extract_tb(exc.__traceback__)
        at = (f" (at {os.path.basename(frames[-1].filename)}:{frames[-1].lineno} in "
              f"{frames[-1].name})" if frames else "")
        text = f"RodFMU: {where} failed: {type(exc).__name__}: {text}{at}"
    return status, text


def drain(queue) -> list:
    """The slave's queued log messages as (status, category, text); empties the queue."""
    out = []
    for entry in queue:
        status = int(getattr(entry, "status", OK))
        category = getattr(entry, "category", None) or CATEGORY_OF.get(status, "logAll")
        out.append((status, str(category), str(getattr(entry, "msg", entry))))
    del queue[:]
    return out


# --- the server --------------------------------------------------------------------------------
class Server:
    """One instance: a slave, its FMU states, and the requests of the C face."""

    FUNCTION = {P.NEW: "fmi2Instantiate", P.SETUP: "fmi2SetupExperiment", P.GET: "fmi2Get",
                P.SET: "fmi2Set", P.STEP: "fmi2DoStep", P.GET_STATE: "fmi2GetFMUstate",
                P.SET_STATE: "fmi2SetFMUstate", P.FREE_STATE: "fmi2FreeFMUstate",
                P.STATE_BYTES: "fmi2SerializeFMUstate",
                P.STATE_FROM_BYTES: "fmi2DeSerializeFMUstate"}

    def __init__(self, notes: list):
        self.slave = None
        self.outputs: list = []         # value references of the Real outputs
        self.states: dict = {}
        self.next_handle = 1
        self.notes = notes              # start-up warnings, sent with the first reply
        self.first_initialization = True

    def handle(self, op: int, r: P.Reader) -> bytes:
        logs, self.notes[:] = list(self.notes), []
        where = self.FUNCTION.get(op, "RodFMU")
        failure = None
        try:
            payload, status = self.dispatch(op, r, logs), OK
        except Exception as exc:        # noqa: BLE001 (every failure is a status)
            status, text = describe(exc, where)
            payload, failure = b"", (status, CATEGORY_OF[status], text)
        if self.slave is not None:          # what the slave logged comes before its failure
            logs += drain(self.slave._get_log_queue())
        if failure is not None:
            logs.append(failure)
        return P.reply(status, logs, payload)

    def dispatch(self, op: int, r: P.Reader, logs: list) -> bytes:
        w = P.Writer()
        if op == P.NEW:
            return self.new(r.str(), r.str(), bool(r.u8()), w)
        if op == P.CALL:
            method = r.str()
            if method not in ("enter_initialization_mode", "exit_initialization_mode",
                              "terminate"):
                raise ValueError(f"RodFMU: no such call {method!r}")
            if method == "exit_initialization_mode":
                self.initialize(logs)
            else:
                getattr(self.slave, method)()
            return b""
        if op == P.SETUP:
            start, stop_defined, stop = r.f64(), r.u8(), r.f64()
            tol_defined, tol = r.u8(), r.f64()
            self.slave.setup_experiment(start, stop if stop_defined else None,
                                        tol if tol_defined else None)
            return b""
        if op == P.GET:
            kind, n = r.u8(), r.u32()
            vrs = r.values(P.INTEGER, n)
            getter = ("get_real", "get_integer", "get_boolean", "get_string")[kind]
            return w.values(kind, getattr(self.slave, getter)(vrs)).bytes()
        if op == P.SET:
            kind, n = r.u8(), r.u32()
            vrs = r.values(P.INTEGER, n)
            values = r.values(kind, n)
            setter = ("set_real", "set_integer", "set_boolean", "set_string")[kind]
            getattr(self.slave, setter)(vrs, values)
            return b""
        if op == P.STEP:
            t, h = r.f64(), r.f64()
            done = bool(self.slave.do_step(t, h))
            reached = self.slave.last_successful_time()
            w.u8(done).f64(float("nan") if reached is None else reached)
            # the outputs after the step come with the reply: the face answers the
            # master's fmi2GetReal of them without another round trip
            return w.u32(len(self.outputs)).values(P.REAL, self.slave.output_values()).bytes()
        if op == P.GET_STATE:
            handle = r.u64()
            if handle not in self.states:
                handle, self.next_handle = self.next_handle, self.next_handle + 1
            self.states[handle] = self.slave._get_fmu_state()
            return w.u64(handle).bytes()
        if op == P.SET_STATE:
            self.slave._set_fmu_state(self.state(r.u64()))
            return b""
        if op == P.FREE_STATE:
            self.states.pop(r.u64(), None)
            return b""
        if op == P.STATE_BYTES:
            return w.raw(self.slave._fmu_state_to_bytes(self.state(r.u64()))).bytes()
        if op == P.STATE_FROM_BYTES:
            handle, self.next_handle = self.next_handle, self.next_handle + 1
            self.states[handle] = self.slave._fmu_state_from_bytes(r.raw())
            return w.u64(handle).bytes()
        raise ValueError(f"RodFMU: unknown request {op}")

    def state(self, handle: int):
        if handle not in self.states:
            raise ValueError("RodFMU: this FMU state is not held by this instance's model "
                             "process (freed, or taken before a restart)")
        return self.states[handle]

    def new(self, resources: str, name: str, visible: bool, w: P.Writer) -> bytes:
        from .slave import RodFMU
        self.slave = RodFMU(instance_name=name, resources=resources, visible=visible)
        categories = list(getattr(self.slave, "log_categories", {}) or {})
        w.u32(len(categories))
        for c in categories:
            w.str(c)
        # the outputs' value references in the slave's table order: output_values()'s order
        self.outputs = [vr for vr, v in self.slave.vars.items() if v.causality.name == "output"]
        return w.u32(len(self.outputs)).values(P.INTEGER, self.outputs).bytes()

    def initialize(self, logs: list) -> None:
        """exit_initialization_mode; the first one loads the kernels: say how long it took."""
        start = time.perf_counter()
        self.slave.exit_initialization_mode()
        if self.first_initialization:
            self.first_initialization = False
            logs.append((OK, "logAll", f"RodFMU: the model process initialized in "
                                       f"{time.perf_counter() - start:.2f} s"))


def _watch_parent(sock: socket.socket, parent: int, folder) -> None:
    """End this process (removing its kernel folder) when the C face's end of the socket
    closes or the parent is gone."""
    import select
    poller = select.poll()
    poller.register(sock.fileno(), select.POLLRDHUP | select.POLLHUP | select.POLLERR)
    while True:
        events = poller.poll(500)
        if any(e & (select.POLLRDHUP | select.POLLHUP | select.POLLERR) for _, e in events) \
                or os.getppid() != parent:
            if folder:
                shutil.rmtree(folder, ignore_errors=True)
            os._exit(0)


class Channel:
    """This process's end of the socket: whole request frames in, replies out.

    Waiting for a request first watches the socket without blocking for up to
    :meth:`_spin`: a process blocked in recv wakes some tens of microseconds after data
    arrives (an idle core must be woken), several per cent of a doStep at the default
    numerics. In a co-simulation loop the next request mostly comes within that bound; when
    it does not, the process blocks as before. The C face does the same for the replies
    (``await_reply`` in rodfmu_fmi2.c), with the same rule."""

    def __init__(self, sock: socket.socket, environ=os.environ):
        self.sock, self.environ, self.pending = sock, environ, bytearray()
        self.spin, self.spin_checked = 0.0, -math.inf

    def request(self) -> bytes:
        """The next request's body (op and payload); EOFError when the face has gone."""
        body_length = P.frame_length(self._take(4))
        return self._take(body_length)

    def send(self, frame: bytes) -> None:
        self.sock.sendall(frame)

    def _take(self, n: int) -> bytes:
        while len(self.pending) < n:
            chunk = self._receive()
            if not chunk:
                raise EOFError
            self.pending += chunk
        data = bytes(self.pending[:n])
        del self.pending[:n]
        return data

    def _receive(self) -> bytes:
        spin = self._spin()
        if spin > 0:
            until = time.perf_counter() + spin
            while True:
                try:
                    return self.sock.recv(1 << 16, socket.MSG_DONTWAIT)
                except BlockingIOError:
                    if time.perf_counter() > until:
                        break
        return self.sock.recv(1 << 20)

    def _spin(self) -> float:
        """RODFMU_SPIN_US as seconds if set (0: block at once); unset, DEFAULT_SPIN_US while
        a core is spare (:func:`spare_core`, looked at once a second): on a busy machine the
        watching would take a core from the host and cost more than it saves."""
        text = self.environ.get("RODFMU_SPIN_US")
        if text is not None:
            try:
                us = float(text)
            except ValueError:
                return 0.0
            return min(us, 1e6) * 1e-6 if us >= 0 and math.isfinite(us) else 0.0
        now = time.monotonic()
        if now - self.spin_checked > 1.0:
            self.spin_checked = now
            self.spin = DEFAULT_SPIN_US * 1e-6 if spare_core() else 0.0
        return self.spin


def usable_cpus(affinity: Optional[int] = None, cgroup: Optional[str] = None,
                cpu_max: Optional[str] = None) -> int:
    """The CPUs this process may use: its affinity mask, capped by its cgroup's CPU quota
    (cgroup v2 ``cpu.max``, "quota period", rounded up; "max" or unreadable: no cap). A
    container given one CPU's worth of time on a large machine would otherwise spin on a
    quota. ``affinity``, ``cgroup`` (/proc/self/cgroup's text) and ``cpu_max`` (the file's
    text) are read from the system where not given."""
    cpus = affinity if affinity is not None else len(os.sched_getaffinity(0))
    if cpu_max is None:
        try:
            if cgroup is None:
                with open("/proc/self/cgroup") as f:
                    cgroup = f.read()
            path = next((line[3:].strip() for line in cgroup.splitlines()
                         if line.startswith("0::")), "")
            for candidate in (f"/sys/fs/cgroup{path}/cpu.max", "/sys/fs/cgroup/cpu.max"):
                try:
                    with open(candidate) as f:
                        cpu_max = f.read()
                    break
                except OSError:
                    continue
        except OSError:
            pass
    try:
        quota, period = (int(v) for v in (cpu_max or "").split()[:2])
    except ValueError:                   # "max 100000", nothing, or garbled: no cap
        return cpus
    return min(cpus, -(-quota // period)) if quota > 0 and period > 0 else cpus


def spare_core(reads=None, cpus: Optional[int] = None) -> bool:
    """Whether a core is idle for watching the socket: at least two usable CPUs
    (:func:`usable_cpus`), and no more runnable tasks than those, counting this process and
    the C face it has just answered (the fourth field of /proc/loadavg counts the machine's
    runnable tasks now; the least of three ``reads`` a few microseconds apart, which leaves
    out a task runnable for an instant and leans the rule toward watching). The 1-minute
    load average would count this pair's own work too: on 2 CPUs a co-simulation alone
    pushed it to 1 and switched the watching off after a minute. In a container the count is
    the whole machine's (a busy host stops the watching). The C face applies the same rule
    (rodfmu_fmi2.c). Unreadable: no."""
    try:
        cpus = cpus if cpus is not None else usable_cpus()
        if cpus < 2:
            return False
        if reads is None:
            reads = []
            for _ in range(3):
                with open("/proc/loadavg") as f:
                    reads.append(f.read())
        return min(int(text.split()[3].split("/")[0]) for text in reads) <= cpus
    except (OSError, ValueError, IndexError):
        return False


def serve(fd: int, kernels: str, manifest: str, build: str) -> int:
    sock = socket.socket(fileno=fd)
    folder = private_kernel_folder() if kernels else None
    threading.Thread(target=_watch_parent, args=(sock, os.getppid(), folder),
                     daemon=True).start()
    try:
        return _serve(sock, folder, kernels, manifest, build)
    finally:                            # 7 MB per process: never left behind
        if folder:
            shutil.rmtree(folder, ignore_errors=True)


def _serve(sock, folder, kernels: str, manifest: str, build: str) -> int:
    notes: list = []
    if kernels:
        count, problems = verified_kernels(kernels, manifest,
                                           os.environ.get("NUMBA_CPU_NAME", "generic"), folder)
        install_locator(folder, build)
        if problems:
            notes.append((WARNING, "logStatusWarning",
                          f"RodFMU: {len(problems)} shipped kernel file(s) not used, {count} "
                          f"used ({'; '.join(problems[:3])}); numba compiles what they held "
                          "(about a minute) in " + folder))
    server, channel = Server(notes), Channel(sock)
    from .. import notices          # "computing the base state ...": to the host's logger at
    notices.set_sink(lambda line: channel.send(       # once, in a note, while it waits
        P.note([(OK, P.NOTICE, f"RodFMU: {line}")])))
    if kernels:
        notices.set_kernel_folders([folder])
    from . import slave
    slave.BUILD.update(id=build, version=build.partition("+")[0],
                       seeds=folder if kernels else None)
    try:
        while True:
            body = channel.request()
            if body[0] == P.QUIT:
                channel.send(P.reply(OK, []))
                return 0
            channel.send(server.handle(body[0], P.Reader(body[1:])))
    except ValueError:                  # a frame no face sends: not our peer
        return 3
    except (EOFError, BrokenPipeError, ConnectionResetError):
        return 0


def warm(kernels: str, build: str, cpu: str) -> int:
    """Compile every kernel the FMU's scenes use for target ``cpu`` into ``kernels/<cpu>``
    (the base states into ``kernels``, once); the build writes the manifest."""
    os.makedirs(os.path.join(kernels, cpu), exist_ok=True)
    install_locator(os.path.join(kernels, cpu), build)
    from .warmup import run_scenes
    run_scenes(kernels, seeds=cpu == CPU_TARGETS[-1])
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="rodfmu-runtime", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    s = sub.add_parser("serve")
    s.add_argument("--fd", type=int, default=3)
    s.add_argument("--kernels", default="")
    s.add_argument("--manifest", default="")
    s.add_argument("--build", default="unbuilt")
    w = sub.add_parser("warm")
    w.add_argument("--kernels", required=True)
    w.add_argument("--build", required=True)
    w.add_argument("--cpu", choices=CPU_TARGETS, required=True)
    args = parser.parse_args(argv)
    # the frozen entry sets these before anything imports numba (its cache key holds the
    # CPU name and features); a run from the sources sets them here
    os.environ.setdefault("NUMBA_CPU_NAME", kernel_cpu(argv or sys.argv[1:]))
    os.environ.setdefault("NUMBA_CPU_FEATURES", "")
    os.environ.pop("NUMBA_CACHE_DIR", None)
    if args.command == "warm":
        return warm(args.kernels, args.build, args.cpu)
    return serve(args.fd, args.kernels, args.manifest, args.build)


if __name__ == "__main__":
    sys.exit(main())
