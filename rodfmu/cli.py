"""Command line: ``rodfmu run | validate | base-state | sweep | orbit | schema`` (and the plots).

Each subcommand is one small function that calls only the public API
(:class:`~rodfmu.Scene`, :class:`~rodfmu.Simulation`, ``rodfmu.base_state``,
``rodfmu.sweep``). Bad input never shows a traceback: it is printed as one line
``rodfmu: error: <message>`` on stderr and the exit status is 2. A solver failure
during ``run`` saves what was computed and exits with status 1.

A scene file is the TOML of :meth:`rodfmu.Scene.from_dict`, plus one table
only the CLI reads::

    [base_state]
    slack = 0.3      # start from the stable base state at 1 - L_ee/L = 0.3, at rest

The schema (every key, unit, default and allowed range) is :func:`scene_schema`,
read from the dataclasses and their validators so that it cannot drift;
``rodfmu schema`` prints it as the Markdown table of ``docs/scenes.md``.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import signal
import sys
import threading
import time
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import numpy as np

from . import Rod, Scene, Simulation, SolverError, __version__
from .errors import CliError, ParameterError
from .extras import MissingExtra
from .simulation import Interrupted
from .scene import (BASE_STATE_ENDS, SECTIONS, SLACK_RANGE, check_base_state_ends, check_slack,
                    load_toml, set_key, taut_without_state)

# Fields of the dataclasses that TOML cannot express (callables).
PYTHON_ONLY = ("start.motion", "end.motion")

FIELD_HELP = {
    "ends": "shortcut for [start]/[end]: FF clamped–clamped, PF clamped–pinned, CF clamped–free, "
            "HF clamped–hinged",
    "rotary_inertia": "include the rotary inertia I_m of eq. (2)",
    "t_end": "time `rodfmu run` integrates to",
    "rod.EI": "bending stiffness",
    "rod.A": "torsional-to-bending stiffness ratio GJ/EI",
    "rod.m": "mass per unit length",
    "rod.L": "length",
    "rod.d": "diameter (Morison drag, rotary inertia of a solid circle)",
    "rod.EA": "axial stiffness: inf keeps the rod inextensible (the paper's), \"section\" "
              "the solid circle's (docs/stretch.md)",
    "rod.GA": "shear stiffness k G A: inf keeps the rod unshearable, \"section\" the solid "
              "circle's with Cowper's k",
    "fluid.drag": "drag law: none, morison (paper eq. 7) or linear (resistive force theory)",
    "fluid.rho_f": "fluid density (Morison drag)",
    "fluid.C_n": "Morison normal drag coefficient C⊥",
    "fluid.C_t": "Morison tangential drag coefficient C∥",
    "fluid.c_n": "linear normal drag per unit length and unit speed",
    "fluid.c_t": "linear tangential drag per unit length and unit speed",
    "start.kind": "condition at s = 0 ('driven' needs a motion: Python API only)",
    "end.kind": "condition at s = L ('driven' needs a motion: Python API only)",
    "loads.F": "follower force density, toward s = 0 for F > 0",
    "loads.P_tip": "force −P_tip a3 at s = L: follower at a free end, axial at a sliding end",
    "loads.gravity": "gravity, global frame (the straight rod lies along e3): weight less "
                     "buoyancy in the fluid (docs/dead_loads.md)",
    "loads.start_force": "world-fixed force on a free end at s = 0, global frame",
    "loads.end_force": "world-fixed force on a free end at s = L, global frame",
    "perturbation.amplitude": "peak of the kick amplitude·sin(πs/L)·sin²(πt/duration); 0 = none",
    "perturbation.plane": "in: along a1 (plane of a planar base state); out: along a2",
    "perturbation.duration": "length of the kick",
    "perturbation.angle": "turns the kick about a3, from the plane's director toward the next",
    "perturbation.lag": "delay of the kick's a2 component (a turning kick, e.g. to start a swirl)",
    "numerics.N": "number of cells",
    "numerics.dt": "time step",
    "numerics.rho_inf": "generalized-α high-frequency spectral radius (1: no numerical damping)",
    "numerics.newton_tol": "Newton tolerance on the scaled update",
    "numerics.max_newton": "Newton iterations per attempt before the step is halved",
    "numerics.min_dt_ratio": "smallest step the halving may reach, as a fraction of dt",
    "numerics.controller": "'constant' (fixed dt) or 'pi' (adaptive step on a local error estimate)",
    "numerics.rtol": "relative tolerance of the 'pi' controller",
    "numerics.atol": "absolute tolerance of the 'pi' controller, in the rod's characteristic scales",
    "numerics.dt_max": "largest step of the 'pi' controller (0: no limit)",
    "numerics.compatibility": "rows of eqs. (3)-(4): 'box', 'geometric' (exact derivatives of the "
                              "rebuilt geometry), 'conjugate' (geometric rows in a cell strain "
                              "with conjugate momentum rows: pose and energy exact together; "
                              "held in the step, generalized-alpha only) or 'auto' (geometric "
                              "for 'pi' or 'midpoint' with a far end held by the projection); "
                              "docs/supports.md",
    "numerics.scheme": "time integrator: 'generalized-alpha' (damping by rho_inf) or 'midpoint' "
                       "(energy-conserving, ignores rho_inf, constant steps); docs/hard_cases.md",
    "numerics.newton": "solver of a step: 'simplified' (keeps the factorization while it "
                       "contracts), 'full' (new Jacobian every iteration) or 'auto' (full for "
                       "'midpoint'); docs/performance.md",
    "numerics.supports": "how a held far end is held: 'step' (its pose rows inside every "
                         "step's Newton system), 'projection' (κ projected after each step) or "
                         "'auto' (step with a clamped start); docs/supports.md",
    "outputs.energies": "record E_bend, E_twist, E_strain, E_kin, work integrals, E_balance",
    "outputs.end_loads": "record the end loads F0, M0, FL, ML (global frame)",
    "outputs.omega3_mid": "record ω·a3 at mid-span",
    "outputs.follower_moment": "record Mf, the follower force's moment about the midpoint",
    "outputs.shape": "record centerline and quaternions (large files)",
    "outputs.state": "record the nodal state (κ, v, ω, f) per sample (large files; tension movies)",
    "outputs.every": "record one sample every `every` steps",
    "base_state.slack": "CLI only: start at rest from the stable base state at slack 1 − L_ee/L "
                        "(FF, PF or HF ends)",
}

EPILOG = """\
examples:
  rodfmu example cf_beck                              write cf_beck.toml here (--list: all)
  rodfmu validate cf_beck.toml                        check a scene, print it complete
  rodfmu run cf_beck.toml                             run it, write cf_beck.h5 in this folder
  rodfmu run ff_flapping.toml -o ff.h5 --t-end 5 --set numerics.N=48 --set loads.F=20
  rodfmu base-state --ends FF --slack 0.3             end loads of a buckled clamped-clamped rod
  rodfmu sweep sweep.toml --scheduler tcp://host:8786
  rodfmu schema > table.md                            every scene key, unit, default, range
  rodfmu animate cf_beck.h5 -o beck.mp4 --color curvature   a movie (outputs.shape = true)
  rodfmu plot cf_beck.h5                              energies + work, end loads, omega3_mid
  rodfmu export-xdmf cf_beck.h5                       cf_beck.xmf for ParaView / VisIt

'rodfmu <command> --help' shows the options of one command.
"""


# --- scene files -------------------------------------------------------------------------------
def read_toml(path) -> dict:
    """Parse a scene file (:func:`rodfmu.scene.load_toml`); an unreadable, malformed or
    empty file becomes a :class:`CliError`."""
    try:
        data = load_toml(path)
    except OSError as exc:
        raise CliError(f"cannot read {path}: {exc.strerror or exc}") from None
    except ValueError as exc:        # not UTF-8, not TOML: the message names the file
        raise CliError(str(exc)) from None
    if not data:                     # nothing but blanks and comments
        raise CliError(f"{path}: the file is empty (no keys); see `rodfmu schema` for the keys")
    return data


def parse_assignment(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of ``--set`` as (dotted key, value): the value is read as a TOML value
    (``48``, ``2.5e-3``, ``true``, ``"FF"``, ``[0.0, 1.0]``), a bare word as a string
    (``fluid.drag=linear``)."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise CliError(f"--set {text!r}: give KEY=VALUE, e.g. --set numerics.N=48 "
                       "(keys: `rodfmu schema`)")
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    try:
        return key, tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        return key, value.strip()


def load_scene_file(path, overrides: Sequence[str] = ()) -> tuple[Scene, Optional[float]]:
    """(scene, base-state slack or None) from a scene file with the ``--set KEY=VALUE``
    ``overrides`` applied (any key of ``rodfmu schema``); errors name the file and the key."""
    data = read_toml(path)
    for text in overrides:
        key, value = parse_assignment(text)
        try:
            set_key(data, key, value, where="--set ")
        except ParameterError as exc:
            raise CliError(str(exc)) from None
    base = data.pop("base_state", None)
    slack = None if base is None else _base_state_slack(base, path)
    try:
        scene = Scene.from_dict(data)
    except ValueError as exc:
        raise CliError(f"{path}: {exc}") from None
    if slack is not None:
        _base_state_ends(scene, path)
    else:
        taut = taut_without_state(scene)     # the rule Simulation applies: validate == run
        if taut:
            raise CliError(f"{path}: {taut}; add [base_state] slack = 0.3 (for example)")
    return scene, slack


def _base_state_slack(table: Any, path) -> float:
    if not isinstance(table, dict):
        raise CliError(f"{path}: [base_state] must be a table with slack = ..., got {table!r}")
    for key in table:
        if key != "slack":
            raise CliError(f"{path}: unknown key base_state.{key}; allowed: slack")
    if "slack" not in table:
        raise CliError(f"{path}: base_state.slack is missing (a number in "
                       f"[{SLACK_RANGE[0]}, {SLACK_RANGE[1]}], 1 - L_ee/L)")
    return _checked_slack(table["slack"], "base_state.slack", f"{path}: ")


def _checked_slack(value: Any, name: str, where: str = "") -> float:
    # the one rule of rodfmu.scene.check_slack (base_state() applies the same)
    try:
        return check_slack(value, name)
    except ParameterError as exc:
        raise CliError(f"{where}{exc} (slack = 1 - L_ee/L)") from None


def _base_state_ends(scene: Scene, path) -> str:
    try:
        return check_base_state_ends(scene.start.kind, scene.end.kind)
    except ParameterError as exc:
        raise CliError(f"{path}: [base_state]: {exc}") from None


def compute_base_state(ends: str, slack: float, rod, N: int, where: str = "",
                       compatibility: str = "box"):
    """The one place the CLI calls :func:`rodfmu.base_state.base_state` (imported here, when
    a command needs it: it brings scipy). ``where`` prefixes its errors (e.g. the file);
    ``compatibility`` the rows it is an equilibrium of (a scene's Numerics.base_state_rows)."""
    from .base_state import base_state
    try:
        return base_state(ends, slack, rod=rod, N=N, compatibility=compatibility)
    except ValueError as exc:
        raise CliError(f"{where}{exc}") from None


# --- the schema, read from the dataclasses and their validators --------------------------------
@dataclass(frozen=True)
class SchemaRow:
    """One key of a scene file."""
    key: str
    default: str
    unit: str
    allowed: str
    help: str


def _sections() -> list[tuple[str, type]]:
    """(name, class) of every table of Scene, in field order (rodfmu.scene.SECTIONS)."""
    return list(SECTIONS.items())


def _probe(key: str, build: Callable[[Any], Any]) -> tuple[str, str]:
    """(unit, allowed) of a field: the rule its validator states in the ParameterError it
    raises for a value no field accepts (NaN)."""
    try:
        build(math.nan)
    except ParameterError as err:
        return err.unit or "–", err.allowed
    raise RuntimeError(f"schema: the validator of {key} accepts NaN")


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def scene_schema() -> list[SchemaRow]:
    """Every key of a scene file with its default, unit, allowed range and meaning."""
    default = Scene()
    rows = [SchemaRow("ends", "(none: [start]/[end])", *_probe("ends", Scene.with_ends),
                      FIELD_HELP["ends"])]
    for f in fields(Scene):
        if f.default_factory is MISSING:
            unit, allowed = _probe(f.name, lambda v, n=f.name: Scene(**{n: v}))
            rows.append(SchemaRow(f.name, _toml_value(getattr(default, f.name)), unit, allowed,
                                  FIELD_HELP[f.name]))
    for section, cls in _sections():
        for g in fields(cls):
            key = f"{section}.{g.name}"
            if key in PYTHON_ONLY:
                continue
            unit, allowed = _probe(key, lambda v, c=cls, n=g.name: c(**{n: v}))
            value = _toml_value(getattr(getattr(default, section), g.name))
            rows.append(SchemaRow(key, value, unit, allowed, FIELD_HELP[key]))
    unit, allowed = _probe("base_state.slack", check_slack)
    rows.append(SchemaRow("base_state.slack", "(none: straight rod)", unit, allowed,
                          FIELD_HELP["base_state.slack"]))
    return rows


def schema_markdown() -> str:
    """The schema as the Markdown table of docs/scenes.md."""
    lines = ["| key | default | unit | allowed | meaning |", "|---|---|---|---|---|"]
    for r in scene_schema():
        lines.append(f"| `{r.key}` | `{r.default}` | {r.unit} | {r.allowed} | {r.help} |")
    return "\n".join(lines) + "\n"


def scene_toml(scene: Scene, slack: Optional[float] = None) -> str:
    """The scene as a complete TOML file (every key, unit comments): Scene.from_dict reads it."""
    units = {r.key: r for r in scene_schema()}
    lines = []
    for f in fields(Scene):
        if f.default_factory is MISSING:
            lines.append(_toml_line(f.name, getattr(scene, f.name), units[f.name]))
    for section, cls in _sections():
        lines.append(f"\n[{section}]")
        for g in fields(cls):
            key = f"{section}.{g.name}"
            if key not in PYTHON_ONLY:
                lines.append(_toml_line(g.name, getattr(getattr(scene, section), g.name),
                                        units[key]))
    if slack is not None:
        lines += ["\n[base_state]", _toml_line("slack", slack, units["base_state.slack"])]
    return "\n".join(lines) + "\n"


def _toml_line(name: str, value: Any, row: SchemaRow) -> str:
    return f"{name + ' = ' + _toml_value(value):<28} # [{row.unit}] {row.help}"


# --- subcommands -------------------------------------------------------------------------------
def cmd_run(args: argparse.Namespace) -> int:
    """Run a scene file to t_end with a progress bar; save HDF5; print a summary."""
    scene, slack = load_scene_file(args.scene, args.set)
    if args.t_end is not None:
        try:
            scene = scene.replace(t_end=args.t_end)
        except ValueError as exc:
            raise CliError(f"--t-end: {exc}") from None
    output = Path(args.output) if args.output else Path(Path(args.scene).stem + ".h5")
    _checked_output(output)              # before the run, not after it
    _checked_budget(scene, args.scene)
    state = rates = None
    if slack is not None:
        base = compute_base_state(_base_state_ends(scene, args.scene), slack, scene.rod,
                                  scene.numerics.N, where=f"{args.scene}: [base_state]: ",
                                  compatibility=scene.numerics.base_state_rows)
        state, rates = base.state, np.zeros_like(base.state)   # the base state is at rest
    sim = Simulation(scene, state=state, rates=rates)
    start = time.perf_counter()
    try:
        with _stop_on_signals(sim) as received:
            sim.run(progress=not args.quiet)
    except Interrupted:
        name = received[0] if received else "a stop request"
        _save_partial(sim, output, f"{name} at t = {sim.t:.9g} s")
        print(f"rodfmu: interrupted by {name}: results up to t = {sim.t:.6g} s (of t_end = "
              f"{scene.t_end:g} s) saved to {output}", file=sys.stderr)
        return 128 + _SIGNALS.get(name, signal.SIGINT)
    except SolverError as exc:
        _save_partial(sim, output)   # keep everything up to the failure
        print(f"rodfmu: error: {_one_line(exc)} (results up to t = {sim.t:.6g} s saved to "
              f"{output})", file=sys.stderr)
        return 1
    wall = time.perf_counter() - start
    sim.save(output)
    print(summary_table(sim, wall, output))
    return 0


_SIGNALS = {"SIGINT": signal.SIGINT, "SIGTERM": signal.SIGTERM}


@contextlib.contextmanager
def _stop_on_signals(sim):
    """SIGINT and SIGTERM ask ``sim`` to stop at the next step boundary (a second SIGINT
    interrupts at once); yields the list of the signal names received."""
    received: list = []

    def handler(signum, frame):
        name = signal.Signals(signum).name
        if received and signum == signal.SIGINT:
            raise KeyboardInterrupt
        received.append(name)
        sim.request_stop()

    if threading.current_thread() is not threading.main_thread():
        yield received
        return
    old = {s: signal.signal(s, handler) for s in _SIGNALS.values()}
    try:
        yield received
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _save_partial(sim, output, interrupted: str = "") -> None:
    from .io import save_simulation
    save_simulation(sim, output, interrupted=interrupted)


def _checked_output(output: Path) -> None:
    from .io import check_output_path
    try:
        check_output_path(output)
    except ValueError as exc:
        raise CliError(str(exc)) from None


def _checked_budget(scene: Scene, where) -> None:
    """The work, step and recording budget of a run to t_end (the rule Simulation.run applies)."""
    from .simulation import BudgetError, work_estimate
    try:
        work_estimate(scene, 0.0, scene.t_end)
    except BudgetError as exc:
        raise CliError(f"{where}: t_end = {scene.t_end:g} s: {exc}") from None


def summary_table(sim: Simulation, wall: float, output) -> str:
    """Counters and final energies of a finished run, one quantity per line."""
    steps = max(sim.n_steps, 1)
    rows = [("simulated time [s]", f"{sim.t:.6g}"),
            ("steps", f"{sim.n_steps}"),
            ("Newton iterations", f"{sim.n_newton}  ({sim.n_newton / steps:.2f} per step)"),
            ("step rejections", f"{sim.n_rejected}"),
            ("wall time [s]", f"{wall:.3g}  ({sim.n_steps / max(wall, 1e-12):.4g} steps/s)")]
    out = sim.outputs()
    for key in ("E_bend", "E_twist", "E_kin", "W_follower", "W_drag", "E_balance"):
        if key in out:
            rows.append((f"{key} [J]", f"{out[key]:.6g}"))
    rows.append(("results", str(output)))
    width = max(len(name) for name, _ in rows)
    return "\n".join(f"{name:<{width}}  {value}" for name, value in rows)


def cmd_validate(args: argparse.Namespace) -> int:
    """Parse a scene file; print it complete (defaults filled in), or the error."""
    scene, slack = load_scene_file(args.scene, args.set)
    _checked_budget(scene, args.scene)
    print(f"# {args.scene}: valid scene")
    print(scene_toml(scene, slack), end="")
    return 0


def cmd_base_state(args: argparse.Namespace) -> int:
    """Compute (or load from cache) a base state; print its branch and end loads."""
    slack = _checked_slack(args.slack, "--slack")
    try:
        rod = Rod(A=args.A)
    except ValueError as exc:
        raise CliError(f"--A: {exc}") from None
    base = compute_base_state(args.ends, slack, rod, args.N, compatibility=args.compatibility)
    print(base_state_table(base, args.ends, slack, rod, args.N))
    return 0


def base_state_table(base, ends: str, slack: float, rod, N: int) -> str:
    """Branch, compression and the four end loads (global frame) of a base state."""
    loads = base.end_loads
    P = -float(np.asarray(loads["F0"])[2])   # F0_z = -P for a compressed rod (README, Outputs)
    lines = [f"base state  ends {ends}  slack {slack:g}  A {rod.A:g}  N {N}",
             f"branch      {base.branch}",
             f"compression P = -F0_z = {P:.6g} N   (P L^2/EI = {P * rod.L ** 2 / rod.EI:.6g})",
             "",
             f"{'load':<10}{'x':>14}{'y':>14}{'z':>14}"]
    for key, unit in (("F0", "N"), ("M0", "N m"), ("FL", "N"), ("ML", "N m")):
        x, y, z = np.asarray(loads[key], dtype=float)
        lines.append(f"{key + ' [' + unit + ']':<10}{x:>14.6g}{y:>14.6g}{z:>14.6g}")
    stability = getattr(base, "stability", None) or {}
    if stability:
        lines.append("")
        lines += [f"stability   {k} = {_short(v)}" for k, v in stability.items()]
    return "\n".join(lines)


def _short(value: Any) -> str:
    """Numbers with 6 significant digits, arrays of them in brackets, anything else as is."""
    if isinstance(value, (bool, str, type(None))):
        return str(value)
    arr = np.asarray(value)
    if arr.dtype.kind not in "fiu":
        return str(value)
    if arr.ndim == 0:
        return f"{arr.item():.6g}"
    return "[" + ", ".join(f"{x:.6g}" for x in arr.ravel()) + "]"


def cmd_sweep(args: argparse.Namespace) -> int:
    """Hand a sweep file to rodfmu.sweep.run_sweep_file (local or on a dask scheduler)."""
    if not Path(args.sweep).is_file():
        raise CliError(f"cannot read {args.sweep}: no such file")
    from .sweep import run_sweep_file     # imported here: it brings h5py (and dask to compute)
    try:
        result = run_sweep_file(args.sweep, scheduler=args.scheduler, out=args.out,
                                n_workers=args.workers, retry_failed=args.retry_failed,
                                timeout=args.timeout, progress=not args.no_progress)
    except ValueError as exc:
        raise CliError(f"{args.sweep}: {exc}") from None
    # the counts of the file, not of this run: a resumed sweep that computed nothing still
    # reports the points that failed before, or are missing
    failed_in_file, missing = result.failed_in_file, result.missing
    print(f"sweep results: {result.path} ({result.n_points} points: {len(result.computed)} "
          f"computed now, {result.skipped} already done; in the file: "
          f"{result.n_points - len(failed_in_file) - len(missing)} ok, "
          f"{len(failed_in_file)} failed, {len(missing)} missing)")
    for index, error in failed_in_file:
        print(f"  point {index} failed: {error}", file=sys.stderr)
    for index, why in missing:
        print(f"  point {index} not computed ({why}): run the sweep again to compute it",
              file=sys.stderr)
    if failed_in_file:
        print("  `rodfmu sweep --retry-failed` computes the failed points again", file=sys.stderr)
    return 1 if failed_in_file or missing else 0


def cmd_schema(args: argparse.Namespace) -> int:
    """Print every scene key with default, unit, allowed range (the table of docs/scenes.md)."""
    print(schema_markdown(), end="")
    return 0


def cmd_example(args: argparse.Namespace) -> int:
    """Write one of the example scenes shipped in the package (rodfmu/scenes/*.toml)."""
    from .scenes import example_names, example_text, write_example
    if args.list:
        for name in example_names():
            print(f"{name:<14} {example_text(name).splitlines()[0].lstrip('# ')}")
        return 0
    if args.name is None:
        raise CliError("give an example name: one of " + ", ".join(example_names()))
    try:
        path = write_example(args.name, args.output, overwrite=args.force)
    except (ValueError, OSError) as exc:
        raise CliError(str(exc)) from None
    print(f"wrote {path}: `rodfmu run {path}` runs it, `rodfmu validate {path}` prints it "
          "complete")
    return 0


def cmd_fmu_build(args: argparse.Namespace) -> int:
    """Build RodFMU.fmu from the installed package (rodfmu.fmu.build; needs rodfmu[fmu])."""
    from .extras import require
    require("PyInstaller", "rodfmu fmu build")
    require("pythonfmu", "rodfmu fmu build")
    from .fmu import build
    argv = ["-o", args.output] + (["--if-stale"] if args.if_stale else []) \
        + (["--cache", args.cache] if args.cache else []) \
        + (["--rebuild-runtime"] if args.rebuild_runtime else [])
    return build.main(argv)


# --- argument parsing --------------------------------------------------------------------------
def _add_set_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one key of the scene file (any key of `rodfmu schema`, "
                   "e.g. numerics.N=48, loads.F=20, ends=PF, base_state.slack=0.4); repeatable")


def _subparser(sub, name: str, func, help: str, examples: str):
    p = sub.add_parser(name, help=help, description=help,
                       epilog="examples:\n" + examples,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.set_defaults(func=func)
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rodfmu", description="Nonlinear 3D dynamics of pre-stressed active Kirchhoff rods.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"rodfmu {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="command")

    p = _subparser(sub, "run", cmd_run, "run a scene file and write the results to HDF5",
                   "  rodfmu run cf_beck.toml                            writes cf_beck.h5\n"
                   "  rodfmu run ff_flapping.toml -o ff.h5 --t-end 5\n"
                   "  rodfmu run ff_flapping.toml --set numerics.N=48 --set loads.F=20\n"
                   "  rodfmu run scene.toml --quiet                      no progress bar\n")
    p.add_argument("scene", help="scene file (TOML, schema: docs/scenes.md)")
    p.add_argument("-o", "--output", help="HDF5 file to write (default: <scene name>.h5 here)")
    p.add_argument("--t-end", type=float, help="end time [s], overrides t_end of the file")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    _add_set_option(p)

    p = _subparser(sub, "validate", cmd_validate, "check a scene file and print it complete",
                   "  rodfmu validate ff_twisted.toml\n"
                   "  rodfmu validate my.toml > full.toml                every key, defaults in\n")
    p.add_argument("scene", help="scene file (TOML)")
    _add_set_option(p)

    p = _subparser(sub, "example", cmd_example, "write a shipped example scene file",
                   "  rodfmu example --list                              the names\n"
                   "  rodfmu example ff_flapping                         writes ff_flapping.toml\n"
                   "  rodfmu example cf_beck -o beck.toml\n")
    p.add_argument("name", nargs="?", help="example name (see --list)")
    p.add_argument("-o", "--output", help="file to write (default: <name>.toml here)")
    p.add_argument("--force", action="store_true", help="replace an existing file")
    p.add_argument("--list", action="store_true", help="list the examples and what each shows")

    p = _subparser(sub, "base-state", cmd_base_state,
                   "compute a stable buckled base state and print its end loads",
                   "  rodfmu base-state --ends FF --slack 0.3\n"
                   "  rodfmu base-state --ends FF --slack 0.65 --A 0.8 --N 128   twisted branch\n"
                   "  rodfmu base-state --ends PF --slack 0.5\n"
                   "  rodfmu base-state --ends HF --slack 0.5                    hinged far end\n")
    p.add_argument("--ends", choices=BASE_STATE_ENDS, required=True,
                   help="FF clamped-clamped, PF clamped-pinned, HF clamped-hinged")
    p.add_argument("--slack", type=float, required=True,
                   help=f"1 - L_ee/L, in [{SLACK_RANGE[0]:g}, {SLACK_RANGE[1]:g}]")
    p.add_argument("--A", type=float, default=0.8, help="GJ/EI (default 0.8); other rod "
                   "parameters are the paper's Table 1")
    p.add_argument("--N", type=int, default=64, help="number of cells (default 64)")
    p.add_argument("--compatibility", choices=("box", "conjugate"), default="box",
                   help="the rows it is an equilibrium of (default box; conjugate for scenes "
                        "with numerics.compatibility = 'conjugate', docs/supports.md)")

    p = _subparser(sub, "sweep", cmd_sweep, "run a parameter sweep file (rodfmu.sweep)",
                   "  rodfmu sweep sweep.toml                            local processes\n"
                   "  rodfmu sweep sweep.toml --scheduler tcp://10.0.0.5:8786\n"
                   "  rodfmu sweep sweep.toml --retry-failed --timeout 600\n")
    p.add_argument("sweep", help="sweep file (TOML)")
    p.add_argument("--scheduler", help="address of a running dask scheduler (tcp://host:port); "
                   "default: a local cluster")
    p.add_argument("--workers", type=int, help="workers of the local cluster (default 2)")
    p.add_argument("--out", help="HDF5 file (default: [output].path of the sweep file)")
    p.add_argument("--retry-failed", action="store_true",
                   help="compute the points recorded as failed again")
    p.add_argument("--timeout", type=float,
                   help="wall-clock limit of one point [s]; a point over it is recorded as "
                   "failed (default: none; the step budget still bounds every point)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    from .viz.commands import add_subcommands as add_viz_subcommands   # animate, plot, export-xdmf
    add_viz_subcommands(sub, _subparser)
    from .orbits.commands import add_subcommands as add_orbit_subcommands   # orbit
    add_orbit_subcommands(sub, _subparser)

    _subparser(sub, "schema", cmd_schema, "print every scene key: default, unit, allowed range",
               "  rodfmu schema > table.md\n")

    fmu = sub.add_parser("fmu", help="the FMI 2.0 co-simulation unit (RodFMU.fmu)",
                         description="the FMI 2.0 co-simulation unit (RodFMU.fmu)")
    fmu_sub = fmu.add_subparsers(dest="fmu_command", required=True, metavar="command")
    p = _subparser(fmu_sub, "build", cmd_fmu_build,
                   "build RodFMU.fmu, which carries its own runtime (about 3 min the first time, "
                   "seconds after)",
                   "  rodfmu fmu build -o RodFMU.fmu\n"
                   "  rodfmu fmu build -o RodFMU.fmu --if-stale          only if sources changed\n")
    p.add_argument("-o", "--output", default="RodFMU.fmu", help="the FMU to write "
                   "(default: RodFMU.fmu here)")
    p.add_argument("--if-stale", action="store_true",
                   help="do nothing if the FMU is already built from the installed sources")
    p.add_argument("--cache", help="folder of the frozen runtimes kept between builds "
                   "(default: $RODFMU_CACHE_DIR/fmu-runtime)")
    p.add_argument("--rebuild-runtime", action="store_true",
                   help="freeze the runtime and compile the kernels again")
    return parser


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of the ``rodfmu`` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (CliError, MissingExtra) as exc:   # MissingExtra: the message names the extra
        print(f"rodfmu: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:          # a full disk, a read-only folder: what was whole stays so
        name = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"rodfmu: error: {name}{_one_line(exc)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:       # before a run started (base state, cluster start-up)
        print("rodfmu: interrupted (files already written are whole; a sweep resumes where "
              "it stopped)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
