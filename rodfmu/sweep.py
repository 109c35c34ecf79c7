"""Parameter sweeps: a grid of scenes run on dask.distributed, results in one crash-safe HDF5 file.

A sweep file (TOML) has four tables::

    [scene]                      # a scene, as for Scene.from_dict / a scene TOML file
    ends = "CF"
    t_end = 5.0
    [scene.numerics]
    N = 32

    [base_state]                 # optional; slack > 0 starts from rodfmu.base_state (FF, PF)
    slack = 0.0

    [grid]                       # dotted field -> list of values: the Cartesian product is run
    "loads.F" = [40.0, 60.0, 80.0]
    "numerics.N" = [16, 32]      # any scene field ("rod.A", "t_end", "ends", ...)
    "base_state.slack" = [0.1]   # or the slack of the base state

    [output]
    path = "sweep.h5"            # relative to the current folder (or `rodfmu sweep --out`)
    final = ["E_kin", "r_mid"]   # outputs at t_end
    frequency = ["omega3_mid", "r_mid[0]"]  # analysis.dominant_frequency of these outputs
    growth = ["r_mid[0]"]        # analysis.growth_rate
    swirl = false                # analysis.swirl_and_flip_rates of omega3_mid (and r_mid)
    series = ["omega3_mid"]      # whole time series ("t" is added)
    t_start = 0.0                # the analyses ignore t < t_start [s]
    t_stop = 1e9                 # growth_rate ignores t > t_stop [s] (fit the linear phase)

File layout: ``/points/<key>`` is one group per grid point, ``key`` a hash of everything that
determines the point (scene, base state, output request), so a point already in the file is
never recomputed. A group holds attributes ``index``, ``status`` ("ok" or "failed"),
``error``, ``error_field`` (the dotted input a ParameterError names, if any), ``traceback``,
``started``/``finished`` [unix s], ``elapsed`` [s], ``host``, ``pid``, ``run`` (which run
of the sweep computed it), solver counters, and ``complete`` (written last);
a subgroup ``params`` with the grid values; ``final/``, ``series/`` datasets; ``frequency/<q>``,
``growth/<q>``, ``swirl`` groups of attributes (or an ``error`` attribute if the analysis
found nothing to measure).

Crash safety: workers only compute; the client process alone writes. Each finished point
is first written atomically to its own small file in the sidecar folder ``<path>.parts/``, then
copied into the main file, which is closed (flushed) after every point. On start, leftover
sidecar files are merged (or the main file is rebuilt from them if a crash left it
unreadable); the sidecar folder is removed once every point of the sweep is in the main file.
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import logging
import math
import os
import re
import shutil
import socket
import struct
import time
import traceback
import uuid
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Callable, Mapping, Optional

import h5py
import numpy as np

from .errors import ParameterError
from .extras import require
from .notices import notify
from .scene import check_base_state_ends, check_slack, load_toml, set_key, split_key

FORMAT = "rodfmu-sweep/1"
N_WORKERS = 2
SPEC_TABLES = ("scene", "base_state", "grid", "output")
OUTPUT_KEYS = ("path", "final", "frequency", "growth", "swirl", "series", "t_start", "t_stop")
_QUANTITY = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")


@dataclass(frozen=True)
class SweepReport:
    """What :func:`run_sweep` did and what the file holds.

    ``computed``: keys computed in this run; ``skipped``: points already in the file;
    ``failed``: (index, error) of the points that failed in this run; ``lost``: (index,
    reason) of points the infrastructure lost in this run (a worker or the scheduler died,
    a future was cancelled): they are not results and are not written, a resume computes
    them. ``failed_in_file`` and ``missing`` are the file's counts after the run: every
    point recorded as failed (this run or before), every point not in the file."""
    path: Path
    n_points: int
    computed: list = field(default_factory=list)
    skipped: int = 0
    failed: list = field(default_factory=list)
    lost: list = field(default_factory=list)
    failed_in_file: list = field(default_factory=list)
    missing: list = field(default_factory=list)

    @property
    def complete(self) -> bool:
        """True if every point is in the file and none failed."""
        return not self.failed_in_file and not self.missing


class SchedulerUnreachable(ValueError):
    """The dask scheduler given cannot be reached (refused, no route, timed out)."""


# --- the spec -----------------------------------------------------------------------------
def load_sweep_file(path) -> dict:
    """Read a sweep TOML file. ``[output].path`` (default: the file's name with suffix .h5)
    is relative to the current folder, where the user runs the command, not to the sweep
    file: a sweep of ``examples/sweeps/`` does not write into the source tree."""
    path = Path(path)
    spec = load_toml(path)
    spec.setdefault("output", {})
    spec["output"]["path"] = str(Path(spec["output"].get("path", path.with_suffix(".h5").name)))
    return spec


def expand_grid(spec: Mapping[str, Any]) -> list[dict]:
    """Validate a sweep spec and list its points, in grid order (last grid key fastest).

    Each point is a dict: ``index``, ``key`` (hash), ``params`` (grid values by dotted name),
    ``scene`` (nested dict for Scene.from_dict), ``base_state`` (dict) and ``output``.
    Raises ValueError naming the offending table or key. Scenes are built on the workers, so
    a grid value the scene rejects fails only its own points.
    """
    if not isinstance(spec, Mapping):
        raise ValueError(f"a sweep spec must be a table, got {type(spec).__name__}")
    for key in spec:
        if key not in SPEC_TABLES:
            raise ParameterError(key, spec[key], "a sweep table", choices=SPEC_TABLES,
                                 message=f"unknown sweep table [{key}]; allowed: "
                                         f"{', '.join(SPEC_TABLES)}")
    scene = _table(spec, "scene", required=True)
    base = dict(_table(spec, "base_state"))
    for key in base:
        if key != "slack":
            raise ParameterError(f"base_state.{key}", base[key], "slack", choices=("slack",),
                                 message=f"unknown key base_state.{key}; allowed: slack")
    output = _checked_output(_table(spec, "output"))
    grid = _table(spec, "grid")
    for name, values in grid.items():
        _check_grid_key(name)
        if not isinstance(values, list) or not values:
            raise ParameterError(f"grid.{name}", values, "a non-empty list of values",
                                 message=f"grid.{name!r} must be a non-empty list of values, "
                                         f"got {values!r}")
    names = list(grid)
    points = []
    for index, combo in enumerate(itertools.product(*(grid[n] for n in names))):
        sc, bs = copy.deepcopy(dict(scene)), dict(base)
        for name, value in zip(names, combo):
            _assign(sc, bs, name, value)
        request = {k: v for k, v in output.items() if k != "path"}
        blob = json.dumps({"scene": sc, "base_state": bs, "output": request}, sort_keys=True,
                          default=str)
        points.append({"index": index, "key": hashlib.sha256(blob.encode()).hexdigest()[:20],
                       "params": dict(zip(names, combo)), "scene": sc, "base_state": bs,
                       "output": request})
    return points


def _table(spec, name, required=False) -> Mapping:
    value = spec.get(name)
    if value is None:
        if required:
            raise ParameterError(name, None, "a table", message=f"a sweep needs a [{name}] table")
        return {}
    if not isinstance(value, Mapping):
        raise ParameterError(name, value, "a table",
                             message=f"[{name}] must be a table, got {value!r}")
    return value


def _checked_output(out: Mapping) -> dict:
    out = dict(out)
    for key in out:
        if key not in OUTPUT_KEYS:
            raise ParameterError(f"output.{key}", out[key], "a key of [output]",
                                 choices=OUTPUT_KEYS, message=f"unknown key output.{key}; "
                                 f"allowed: {', '.join(OUTPUT_KEYS)}")
    for key in ("final", "frequency", "growth", "series"):
        names = out.setdefault(key, [])
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise ParameterError(f"output.{key}", names, "a list of output names")
        for n in names:
            if key in ("frequency", "growth") and not _QUANTITY.match(n):
                raise ParameterError(f"output.{key}", n, "output names or name[i]",
                                     message=f"output.{key}: {n!r} is not an output name or "
                                             "name[i]")
    if not isinstance(out.setdefault("swirl", False), bool):
        raise ParameterError("output.swirl", out["swirl"], "true or false", choices=(True, False))
    for key, default in (("t_start", 0.0), ("t_stop", math.inf)):
        value = out.setdefault(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
            raise ParameterError(f"output.{key}", value, "a number >= 0", "s", low=0.0)
    if not out["t_stop"] > out["t_start"]:
        raise ParameterError("output.t_stop", out["t_stop"], "> output.t_start", "s",
                             low=out["t_start"], message=f"output.t_stop must be > "
                             f"output.t_start, got {out['t_stop']!r} <= {out['t_start']!r}")
    return out


def _check_grid_key(name: str) -> None:
    split_key(name, where="grid.")


def _assign(scene: dict, base: dict, name: str, value) -> None:
    # a grid key of the scene table, or base_state.slack of the [base_state] table
    if name == "base_state.slack":
        base["slack"] = value
    else:
        set_key(scene, name, value, where="scene.")


# --- one point, on a worker ---------------------------------------------------------------
def run_point(point: Mapping[str, Any], timeout: Optional[float] = None) -> dict:
    """Simulate one grid point and summarise it; never raises (a failure is a record).

    ``timeout`` [s]: wall-clock limit of the time stepping; past it the point stops at a
    step boundary and is recorded as failed ("Timeout: ..."). The step budget of
    :meth:`rodfmu.Simulation.advance_to` bounds every point in any case.

    Returns ``{"attrs": {...}, "datasets": {path: array}, "groups": {path: {attr: value}}}``,
    paths relative to the point's group.
    """
    attrs = {"index": point["index"], "key": point["key"], "started": time.time(),
             "host": socket.gethostname(), "pid": os.getpid(), "status": "ok", "error": ""}
    rec = {"attrs": attrs, "datasets": {}, "groups": {"params": dict(point["params"])}}
    try:
        from .scene import Scene
        from .simulation import Simulation
        scene = Scene.from_dict(point["scene"])
        sim = Simulation(scene, state=initial_state(scene, point["base_state"]))
        _run_with_timeout(sim, timeout)
        attrs.update(t_final=sim.t, n_steps=sim.n_steps, n_newton=sim.n_newton,
                     n_rejected=sim.n_rejected)
        _summarise(sim, point["output"], rec)
    except Exception as exc:  # recorded, the sweep goes on
        attrs.update(status="failed", error=f"{type(exc).__name__}: {exc}",
                     traceback=traceback.format_exc())
        if isinstance(exc, ParameterError):      # which input: for a program reading the file
            attrs["error_field"] = exc.field
    attrs["finished"] = time.time()
    attrs["elapsed"] = attrs["finished"] - attrs["started"]
    return rec


def _run_with_timeout(sim, timeout: Optional[float]) -> None:
    from .simulation import Interrupted
    if timeout is None:
        sim.run()
        return
    import threading
    timer = threading.Timer(timeout, sim.request_stop)
    timer.daemon = True
    timer.start()
    try:
        sim.run()
    except Interrupted:
        raise TimeoutError(f"the point ran longer than its timeout of {timeout:g} s and was "
                           f"stopped at t = {sim.t:.6g} s of t_end = {sim.scene.t_end:g} s"
                           ) from None
    finally:
        timer.cancel()


def initial_state(scene, base: Mapping[str, Any]) -> Optional[np.ndarray]:
    """Initial state of a point: None (straight rod at rest) for slack 0, else the base state
    of :func:`rodfmu.base_state.base_state` for the scene's ends, rod, N and rows."""
    slack = base.get("slack", 0.0) if base else 0.0
    if slack == 0.0 and not isinstance(slack, bool):
        return None
    slack = check_slack(slack, "base_state.slack")     # the one rule (CLI, API, FMU)
    code = check_base_state_ends(scene.start.kind, scene.end.kind)
    from .base_state import base_state                 # here: it brings scipy
    return base_state(code, slack, rod=scene.rod, N=scene.numerics.N,
                      compatibility=scene.numerics.base_state_rows).state


def _summarise(sim, request: Mapping[str, Any], rec: dict) -> None:
    from . import analysis
    res = sim.results
    final = sim.outputs()
    t, t_start = res["t"], request.get("t_start", 0.0) or None
    for name in request.get("final", []):
        if name not in final:
            rec["groups"][f"final_errors/{name}"] = {"error": _missing(name, final)}
        else:
            rec["datasets"][f"final/{name}"] = np.asarray(final[name])
    for name in request.get("series", []):
        if name not in res:
            rec["groups"][f"series_errors/{name}"] = {"error": _missing(name, res)}
        else:
            rec["datasets"][f"series/{name}"] = res[name]
    if request.get("series"):
        rec["datasets"]["series/t"] = t
    t_stop = request.get("t_stop", math.inf)
    t_stop = None if math.isinf(t_stop) else t_stop
    for name in request.get("frequency", []):
        rec["groups"][f"frequency/{name}"] = _analyse(analysis.dominant_frequency, t, res, name,
                                                      t_start=t_start)
    for name in request.get("growth", []):
        rec["groups"][f"growth/{name}"] = _analyse(analysis.growth_rate, t, res, name,
                                                   t_start=t_start, t_stop=t_stop)
    if request.get("swirl"):
        rec["groups"]["swirl"] = _swirl(res, t_start)


def _missing(name, available) -> str:
    return (f"output {name!r} is not recorded by this scene (switch it on in [scene.outputs]); "
            f"recorded: {', '.join(sorted(available))}")


def _signal(res, name):
    m = _QUANTITY.match(name)
    base, comp = m.group(1), m.group(2)
    if base not in res:
        raise KeyError(_missing(base, res))
    x = np.asarray(res[base])
    if comp is None:
        if x.ndim != 1:
            raise KeyError(f"output {base!r} has {x.shape[1:]} components: name one, "
                           f"e.g. {base}[0]")
        return x
    if x.ndim != 2 or int(comp) >= x.shape[1]:
        raise KeyError(f"output {base!r} has no component {comp} (shape {x.shape[1:]})")
    return x[:, int(comp)]


def _analyse(func, t, res, name, **window) -> dict:
    try:
        est = func(t, _signal(res, name), **window)
    except (KeyError, ValueError) as exc:   # NoOscillationError is a ValueError
        return {"error": f"{type(exc).__name__}: {exc.args[0] if exc.args else exc}"}
    return {f.name: getattr(est, f.name) for f in fields(est)
            if np.ndim(getattr(est, f.name)) == 0}


def _swirl(res, t_start) -> dict:
    from .analysis import swirl_and_flip_rates
    try:
        out = swirl_and_flip_rates(res["t"], _signal(res, "omega3_mid"), r_mid=res.get("r_mid"),
                                   t_start=t_start)
    except (KeyError, ValueError) as exc:
        return {"error": f"{type(exc).__name__}: {exc.args[0] if exc.args else exc}"}
    return {"omega1": out.omega1, "omega1_geometric": out.omega1_geometric,
            "omega2": out.omega2, "n_flips": out.n_flips, "flip_times": out.flip_times,
            "flip_directions": out.flip_directions,
            "mean_flip_interval": out.mean_flip_interval, "hysteresis": out.hysteresis}


# --- the file -----------------------------------------------------------------------------
def _parts_dir(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


def _set_attrs(attrs, values: Mapping[str, Any]) -> None:
    for k, v in values.items():
        if v is None:
            continue
        attrs[k] = v.item() if isinstance(v, np.generic) else v


def _write_record(grp, rec: dict) -> None:
    _set_attrs(grp.attrs, rec["attrs"])
    for path, data in rec["datasets"].items():
        grp.create_dataset(path, data=data)
    for path, values in rec["groups"].items():
        _set_attrs(grp.require_group(path).attrs, values)


def _write_point(out: Path, rec: dict, root_attrs: Mapping[str, Any]) -> None:
    """Sidecar file first (atomic), then the main file (closed, hence flushed, at once)."""
    from .io import atomic_h5
    part = _parts_dir(out) / f"{rec['attrs']['key']}.h5"
    with atomic_h5(part) as fh:
        _write_record(fh, rec)
    _merge(out, part, root_attrs)


def _merge(out: Path, part: Path, root_attrs: Mapping[str, Any]) -> None:
    key = part.stem
    with h5py.File(out, "a") as fh, h5py.File(part, "r") as src:
        _set_attrs(fh.attrs, root_attrs)
        points = fh.require_group("points")
        if key in points:
            del points[key]
        src.copy(src["/"], points, name=key)
        points[key].attrs["complete"] = True


def _complete_points(out: Path) -> dict:
    """{key: status} of the complete groups of the main file; an unreadable main file (a
    crash while it was being written) is moved aside and counts as empty."""
    if not out.exists():
        return {}
    from .io import check_regular_input
    check_regular_input(out, "sweep file")      # a FIFO would block, a device never end
    try:
        with h5py.File(out, "r") as fh:
            if "points" not in fh:
                return {}
            return {k: str(g.attrs.get("status", "")) for k, g in fh["points"].items()
                    if g.attrs.get("complete", False) and not _infrastructure_record(g.attrs)}
    except OSError as exc:
        aside = out.with_name(f"{out.name}.unreadable-{int(time.time())}")
        os.replace(out, aside)
        logging.getLogger(__name__).warning("sweep file %s was unreadable (%s); moved to %s and "
                                            "rebuilt from %s", out, exc, aside, _parts_dir(out))
        return {}


def _infrastructure_record(attrs) -> bool:
    """A failure record without a worker traceback: an older rodfmu wrote a lost future
    (scheduler or worker died: "NoneType: None", KilledWorker) as a point failure. Such a
    record is not a result; the point is computed again."""
    return str(attrs.get("status", "")) != "ok" and "traceback" not in attrs


def _file_counts(out: Path, points) -> tuple[list, list]:
    """(failed, missing) of the file: (index, error) of the points recorded as failed,
    (index, reason) of the points not in it."""
    done = _complete_points(out)
    failed, missing = [], []
    errors = {}
    if out.exists():
        with h5py.File(out, "r") as fh:
            grp = fh.get("points", {})
            errors = {k: str(grp[k].attrs.get("error", "")) for k in done if done[k] != "ok"}
    for p in points:
        if p["key"] not in done:
            missing.append((p["index"], "not computed yet"))
        elif done[p["key"]] != "ok":
            failed.append((p["index"], errors.get(p["key"], "")))
    return failed, missing


def _recover(out: Path, root_attrs: Mapping[str, Any]) -> dict:
    """Merge sidecar files the main file lacks (a crash between the two writes); return the
    complete points {key: status}."""
    done = _complete_points(out)
    parts = _parts_dir(out)
    if parts.is_dir():
        for tmp in parts.glob(".tmp-*"):         # an atomic write that never finished
            tmp.unlink()
        for part in sorted(parts.glob("*.h5")):
            if part.stem not in done:
                _merge(out, part, root_attrs)
        done = _complete_points(out)
    return done


def _run_counter(out: Path) -> int:
    """Number of this run: one more than any before (the points' ``run`` attributes count
    too, since a main file rebuilt from sidecars has lost its own counter)."""
    if not out.exists():
        return 1
    with h5py.File(out, "r") as fh:
        runs = [int(fh.attrs.get("runs", 0))]
        runs += [int(g.attrs.get("run", 0)) for g in fh.get("points", {}).values()]
    return max(runs) + 1


# --- the client ---------------------------------------------------------------------------
def run_sweep(spec: Mapping[str, Any], out_path: str | os.PathLike, scheduler: Optional[str] = None, *,
              n_workers: int = N_WORKERS, processes: bool = True, progress: bool = True,
              retry_failed: bool = False, timeout: Optional[float] = None,
              on_point: Optional[Callable[[dict], None]] = None) -> SweepReport:
    """Run every grid point of ``spec`` not yet in ``out_path``; write each as it finishes.

    Parameters
    ----------
    spec : mapping
        The sweep tables (see the module docstring); ``[output].path`` is not used here.
    out_path : path
        The HDF5 file (created, or resumed if it exists).
    scheduler : str, optional
        Address of a running dask scheduler ("tcp://host:port"); default: a LocalCluster of
        ``n_workers`` single-threaded workers (processes, or threads with processes=False).
        An address that cannot be reached raises :class:`SchedulerUnreachable` at once.
    progress : bool
        Show a tqdm progress bar (points done / total).
    retry_failed : bool
        Recompute points recorded as failed (default: a failure is a result and is kept).
    timeout : float, optional
        Wall-clock limit of one point [s] (recorded as failed past it).
    on_point : callable, optional
        Called in the client after each point is written, with the point's attributes
        (index, key, status, error, ...). An exception it raises stops the sweep (the
        points already written stay); tests use it to interrupt a sweep.

    Returns
    -------
    SweepReport (points lost by the infrastructure are in ``lost`` and not in the file;
    ``failed_in_file``/``missing`` count the whole file)
    """
    points = expand_grid(spec)
    if timeout is not None and not (isinstance(timeout, (int, float)) and timeout > 0
                                    and math.isfinite(timeout)):
        raise ParameterError("timeout", timeout, "> 0", "s", low=0.0)
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    root = {"format": FORMAT, "sweep": json.dumps(spec, sort_keys=True, default=str)}
    done = _recover(out, root)
    root["runs"] = _run_counter(out)
    todo = [p for p in points if p["key"] not in done
            or (retry_failed and done[p["key"]] != "ok")]
    report = SweepReport(path=out, n_points=len(points), skipped=len(points) - len(todo))
    if todo:
        _compute(todo, out, root, report, scheduler, n_workers, processes, progress, on_point,
                 timeout)
    failed, missing = _file_counts(out, points)
    report.failed_in_file.extend(failed)
    report.missing.extend((i, why) for i, why in missing)
    lost = dict(report.lost)
    report.missing[:] = [(i, lost.get(i, why)) for i, why in report.missing]
    if not missing:
        shutil.rmtree(_parts_dir(out), ignore_errors=True)
    return report


def _compute(todo, out, root, report, scheduler, n_workers, processes, progress, on_point,
             timeout=None):
    as_completed = require("distributed", "a sweep (dask.distributed)").as_completed
    from tqdm import tqdm
    with _quiet_reconnects(), _client(scheduler, n_workers, processes) as client:
        futures = {client.submit(run_point, p, timeout, pure=False,
                                 key=f"rodfmu-point-{p['index']}-{uuid.uuid4().hex[:8]}"): p
                   for p in todo}
        bar = tqdm(total=report.n_points, initial=report.skipped, unit="point", desc="sweep",
                   disable=not progress)
        seen = set()
        try:
            try:
                for fut in as_completed(futures):
                    seen.add(fut.key)
                    rec = _record_of(fut, futures[fut])
                    if rec is None:            # lost by the infrastructure: not a result
                        report.lost.append((futures[fut]["index"], _lost_reason(fut)))
                        continue
                    rec["attrs"]["run"] = root["runs"]
                    _write_point(out, rec, root)
                    report.computed.append(rec["attrs"]["key"])
                    if rec["attrs"]["status"] != "ok":
                        report.failed.append((rec["attrs"]["index"], rec["attrs"]["error"]))
                    bar.update(1)
                    bar.set_postfix(failed=len(report.failed), refresh=False)
                    if on_point is not None:
                        on_point(dict(rec["attrs"]))
            except (OSError, TimeoutError) as exc:      # the scheduler went away
                logging.getLogger(__name__).warning("dask connection lost: %s", exc)
            for fut, p in futures.items():
                if fut.key not in seen:
                    report.lost.append((p["index"], "the dask connection was lost"))
        finally:
            bar.close()
            try:
                client.cancel(list(futures))
            except Exception:       # the scheduler is gone: nothing left to cancel
                pass


class _quiet_reconnects:
    """dask logs a traceback for every failed reconnect to a dead scheduler; the report says
    which points were lost, so these are kept to CRITICAL while the sweep runs."""
    NAMES = ("distributed.client", "distributed.utils", "distributed.comm", "distributed.core")

    def __enter__(self):
        self.levels = {n: logging.getLogger(n).level for n in self.NAMES}
        for n in self.NAMES:
            logging.getLogger(n).setLevel(logging.CRITICAL)

    def __exit__(self, *exc):
        for n, level in self.levels.items():
            logging.getLogger(n).setLevel(level)
        return False


def _record_of(fut, point) -> Optional[dict]:
    """The worker's record, or None if dask itself failed (a worker or the scheduler died,
    the future was cancelled): run_point never raises, so any error is the infrastructure's."""
    if fut.status != "finished":
        return None
    try:
        rec = fut.result(timeout=60)
    except Exception:
        return None
    if not isinstance(rec, dict) or "attrs" not in rec:
        return None
    return rec


def _lost_reason(fut) -> str:
    try:
        exc = fut.exception(timeout=1) if fut.status == "error" else None
    except Exception:
        exc = None
    return (f"{type(exc).__name__}: {exc}" if exc is not None
            else f"the future was {fut.status} (a worker or the scheduler went away)")


def _check_reachable(address: str, wait: float = 5.0) -> None:
    """Refuse at once an address no scheduler listens on (dask would retry for 30 s)."""
    if "://" in address and not address.startswith(("tcp://", "tls://")):
        return                  # another transport (ucx://, inproc://): dask's own timeout
    m = re.match(r"^(?:tcp|tls)://\[?([^\]/]+?)\]?:(\d+)/?$", address)
    if m is None:
        raise SchedulerUnreachable(f"scheduler address {address!r} is not tcp://host:port")
    try:
        sock = socket.create_connection((m.group(1), int(m.group(2))), timeout=wait)
    except OSError as exc:
        raise SchedulerUnreachable(f"cannot reach the dask scheduler at {address}: "
                                   f"{exc.strerror or exc} (is `dask scheduler` running "
                                   "there? omit --scheduler for a local cluster)") from None
    with sock:
        if address.startswith("tcp://"):
            _check_handshake(sock, address, wait)


MAX_HANDSHAKE = 1 << 20       # bytes of a dask handshake (a few hundred in practice)


def _check_handshake(sock, address: str, wait: float) -> None:
    """A dask scheduler speaks first: on accepting a connection it sends its handshake, a
    message framed by its length (8 bytes, distributed.comm.tcp). Refuse, within ``wait``
    seconds, a peer that says nothing (dask would wait forever) or announces a length no
    handshake has (dask would try to allocate it: exabytes for garbage)."""
    header = b""
    try:
        while len(header) < 8:
            chunk = sock.recv(8 - len(header))
            if not chunk:
                break
            header += chunk
    except OSError as exc:           # socket.timeout included
        raise SchedulerUnreachable(f"{address} accepts connections but sent no dask handshake "
                                   f"within {wait:g} s ({exc or 'timed out'}): is it a dask "
                                   "scheduler?") from None
    if len(header) < 8:
        raise SchedulerUnreachable(f"{address} closed the connection before a dask handshake "
                                   f"({len(header)} bytes): is it a dask scheduler?")
    (size,) = struct.unpack("<Q", header)
    if not 0 < size <= MAX_HANDSHAKE:
        raise SchedulerUnreachable(f"{address} does not speak dask's protocol: its first "
                                   f"message announces {size} bytes (a handshake has at most "
                                   f"{MAX_HANDSHAKE}); is it a dask scheduler?")


class _client:
    """Context manager: a Client on ``scheduler``, or on a LocalCluster it owns."""

    def __init__(self, scheduler, n_workers, processes):
        if scheduler is not None and not isinstance(scheduler, str):
            raise ParameterError("scheduler", scheduler, "an address 'tcp://host:port'")
        if n_workers is None:
            n_workers = N_WORKERS
        if int(n_workers) < 1:
            raise ParameterError("n_workers", n_workers, ">= 1", "1", low=1)
        self.scheduler, self.n_workers, self.processes = scheduler, int(n_workers), processes
        self.cluster = None

    def __enter__(self):
        distributed = require("distributed", "a sweep (dask.distributed)")
        Client, LocalCluster = distributed.Client, distributed.LocalCluster
        if self.scheduler is not None:
            _check_reachable(self.scheduler)
            try:
                self.client = Client(self.scheduler, timeout=10)
            except (OSError, TimeoutError) as exc:
                raise SchedulerUnreachable(f"cannot connect to the dask scheduler at "
                                           f"{self.scheduler}: {exc}") from None
        else:
            plural = "s" if self.n_workers > 1 else ""
            notify(f"starting a local dask cluster of {self.n_workers} worker{plural} (a few "
                   "seconds; up to 20 s on a busy machine)", once="cluster")
            self.cluster = LocalCluster(n_workers=self.n_workers, threads_per_worker=1,
                                        processes=self.processes, dashboard_address=None,
                                        silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
        return self.client

    def __exit__(self, *exc):
        try:
            self.client.close(timeout=10)
        except Exception:       # a dead scheduler: the client is closed as far as it can be
            pass
        if self.cluster is not None:
            self.cluster.close()
        return False


def run_sweep_file(path: str | os.PathLike, scheduler: Optional[str] = None,
                   out: Optional[str | os.PathLike] = None, **kwargs: Any) -> SweepReport:
    """Run the sweep file ``path`` (TOML) into ``out`` (default: its ``[output].path``);
    see :func:`run_sweep`."""
    spec = load_sweep_file(path)
    return run_sweep(spec, out or spec["output"]["path"], scheduler=scheduler, **kwargs)


def read_sweep(path: str | os.PathLike) -> list[dict]:
    """The complete points of a sweep file, sorted by index, as flat dicts: grid values by
    name, the point's attributes, ``final.<name>`` arrays, ``<analysis>.<quantity>.<field>``."""
    from .io import check_h5_structure, check_regular_input
    rows = []
    with h5py.File(check_regular_input(path, "sweep file"), "r") as fh:
        check_h5_structure(fh, path)             # its own bytes only, within the budget
        for grp in fh.get("points", {}).values():
            if not grp.attrs.get("complete", False):
                continue
            row = {k: v for k, v in grp.attrs.items() if k != "traceback"}
            row.update(grp["params"].attrs.items() if "params" in grp else {})

            def visit(name, obj, row=row):
                if name == "params":
                    return
                if isinstance(obj, h5py.Dataset):
                    row[name.replace("/", ".")] = obj[()]
                for k, v in obj.attrs.items():
                    row[f"{name.replace('/', '.')}.{k}"] = v
            grp.visititems(visit)
            rows.append(row)
    return sorted(rows, key=lambda r: r["index"])
