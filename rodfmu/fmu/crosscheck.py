"""The files that go with RodFMU.fmu: its ``documentation/index.html`` and an FMI cross-check
submission folder for its default experiment.

    python -m rodfmu.fmu.crosscheck [--fmu build/RodFMU.fmu] [--dest build/cross-check]

writes ``<dest>/fmus/2.0/cs/<platform>/rodfmu/<version>/RodFMU/`` with the FMU,
``RodFMU_ref.csv`` (at most 10 signals of the default experiment, simulated by fmpy),
``RodFMU_ref.opt``, ``RodFMU_in.csv`` (the inputs loads.F and loads.P_tip at their start values) and a
ReadMe, then checks the folder with ``fmpy.cross_check.validate_vendor_repo`` (as
``python -m fmpy.cross_check.validate_vendor_repo <dest>`` does) and prints the problems.

``documentation/index.html`` is generated from the FMU's own modelDescription.xml (so it
lists exactly what the FMU declares); :mod:`rodfmu.fmu.build` adds it to every FMU it builds.
"""
from __future__ import annotations

import argparse
import html
import shutil
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

DOC_PATH = "documentation/index.html"
MODEL = "RodFMU"
TOOL = "rodfmu"
# what the cross-check reference records (at most 10 signals): the mid-span motion, the
# clamp loads, the energies and the twist rate
REF_SIGNALS = ("r_mid_x", "r_mid_y", "r_mid_z", "M0_y", "F0_z", "E_strain", "E_kin",
               "W_follower", "omega3_mid")
REL_TOL = 1e-4    # RodFMU_ref.opt's RelTol; unused by the FMU at its default numerics.controller

STATUSES = (
    ("fmi2OK", "normal operation; a fixed parameter set again to its current value"),
    ("fmi2Discard", "fmi2DoStep: Newton failed below the smallest allowed internal step, or the "
                    "doStep is over the work budget of one call (10^6 internal steps, 10^10 "
                    "node-steps; the message gives the numbers); the rod stays at its last "
                    "accepted internal step (fmi2LastSuccessfulTime), the message gives the time "
                    "(and Newton's residual); roll back with fmi2SetFMUstate and retry with a "
                    "shorter communication step, or change dt or N"),
    ("fmi2Error", "a parameter or input out of its range (the message names the variable, its "
                  "range and unit), a fixed parameter changed after initialization, "
                  "fmi2SetReal on an output, a call out of order; the instance can still be "
                  "freed or reset and the process goes on. Also when the model process ends "
                  "(killed, out of memory) or gives no answer within RODFMU_CALL_TIMEOUT s: "
                  "fmi2Reset then starts a new one"),
    ("fmi2Fatal", "only where the process state is unknown (never for a failure of the rod)"),
)


# --- documentation/index.html -----------------------------------------------------------------
def _rows(root):
    """(name, causality, variability, type, declared type, attrs, description) per variable."""
    for sv in root.find("ModelVariables"):
        child = next(iter(sv))
        yield (sv.get("name"), sv.get("causality"), sv.get("variability"), child.tag,
               child.attrib, sv.get("description") or "")


def documentation_html(model_description: bytes, glibc: str = "2.36") -> str:
    """The FMU's documentation page, from its modelDescription.xml (``glibc``: the oldest
    C library its binaries run on)."""
    root = ET.fromstring(model_description)
    e = html.escape
    enums = {}
    for simple in root.iter("SimpleType"):
        items = simple.find("Enumeration")
        if items is not None:
            enums[simple.get("name")] = [(i.get("value"), i.get("name"), i.get("description"))
                                         for i in items]
    ex = root.find("DefaultExperiment")

    def table(rows, header):
        head = "".join(f"<th>{e(h)}</th>" for h in header)
        body = "\n".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
        return f"<table>\n<tr>{head}</tr>\n{body}\n</table>"

    def rng(a):
        lo, hi = a.get("min"), a.get("max")
        if lo is None and hi is None:
            return ""
        return f"[{e(lo or '−∞')}, {e(hi or '∞')}]"

    def value(a, declared):
        start = a.get("start", "")
        for v, name, _ in enums.get(declared, ()):
            if v == start:
                return f"{e(start)} ({e(name)})"
        return e(start)

    variables, outputs = [], []
    for name, causality, variability, tag, a, text in _rows(root):
        declared = a.get("declaredType")
        kind = f"Enumeration {e(declared)}" if declared else e(tag)
        if causality == "output":
            outputs.append((f"<code>{e(name)}</code>", kind, e(a.get("unit", "")), e(text)))
        else:
            variables.append((f"<code>{e(name)}</code>", e(causality), e(variability), kind,
                              value(a, declared), rng(a), e(a.get("unit", "")), e(text)))
    enum_rows = [(f"<code>{e(t)}</code>", e(v), f"<code>{e(n)}</code>", e(d or ""))
                 for t, items in enums.items() for v, n, d in items]
    return f"""<!DOCTYPE html>
<html lang="en">
<head><meta charset="utf-8"><title>RodFMU {e(root.get("version", ""))}</title>
<style>body{{font-family:sans-serif;max-width:70em;margin:auto}} td,th{{border:1px solid #bbb;
padding:2px 6px;vertical-align:top}} table{{border-collapse:collapse}} code{{white-space:nowrap}}</style>
</head>
<body>
<h1>RodFMU {e(root.get("version", ""))}: a pre-stressed active Kirchhoff rod (FMI 2.0 co-simulation)</h1>
<p>{e(root.get("description", ""))}</p>
<p>The rod is inextensible and unshearable, of length <code>rod.L</code>, bending stiffness
<code>rod.EI</code>, torsional stiffness <code>rod.A·rod.EI</code> and mass <code>rod.m</code> per length, in a
fluid (Morison or linear drag). It is held at s = 0 (clamped) and at s = L as <code>ends</code>
says, pre-stressed to its buckled base state (<code>base_state.slack</code> = 1 − L<sub>ee</sub>/L), and
driven by a follower force density <code>loads.F</code> along its tangent (and, for a cantilever, a
tip follower force <code>loads.P_tip</code>). A kick (<code>perturbation.…</code>) breaks the
symmetry: with <code>perturbation.lag</code> &gt; 0 it turns about the rod's axis and can start
a swirl. All quantities in SI units; outputs are in the global frame, loads are "exerted by the
rod on its support". Each <code>fmi2DoStep</code> takes internal steps of at most
<code>numerics.dt</code>; inputs are constant over a communication step and act from the next
<code>fmi2DoStep</code> on (no direct feedthrough).</p>

<h2>Default experiment</h2>
<p>{e(ex.get("startTime", "0") if ex is not None else "0")} s to
{e(ex.get("stopTime", "") if ex is not None else "")} s in steps of
{e(ex.get("stepSize", "") if ex is not None else "")} s: the rod flaps in three dimensions.
What the numerical settings cost and buy is said with <code>numerics.N</code>, <code>numerics.dt</code> and
<code>numerics.controller</code> below and in the model description.</p>

<h2>Inputs and parameters</h2>
{table(variables, ("name", "causality", "variability", "type", "start", "range [min, max]", "unit", "meaning"))}
<p>Fixed parameters are set before <code>fmi2ExitInitializationMode</code>; afterwards setting one
to its current value is accepted and changing it is refused with <code>fmi2Error</code>
(<code>fmi2Reset</code>, set, initialize again).</p>

<h2>Enumerations</h2>
{table(enum_rows, ("type", "value", "item", "meaning"))}

<h2>Outputs</h2>
{table(outputs, ("name", "type", "unit", "meaning"))}
<p>Energy balance on outputs alone: <code>E_strain + E_kin − E0 − W_follower − W_drag −
W_applied</code> ≈ 0 (E0: the energy at the start), second order in <code>numerics.dt</code>.</p>

<h2>Statuses</h2>
{table([(f"<code>{e(s)}</code>", e(t)) for s, t in STATUSES], ("status", "when"))}
<p>Every warning and error reaches the host's logger, with its category
(<code>logStatusError</code>, …), whether or not logging is on.</p>

<h2>What the host needs</h2>
<ul>
<li>Linux on x86-64 with glibc {e(glibc)} or newer, and nothing else: no Python, no
packages, no compiler. The FMU carries its runtime (<code>resources/runtime/</code>: its own
CPython, numpy and numba) and the rod's compiled kernels (<code>resources/kernels/</code>,
checked against their checksums before use). Each instance runs in a model process of its own,
started by the FMU's binary; whatever the host's Python is, it is not used.</li>
<li>The folder the FMU is extracted to must let the runtime be executed (the binary sets its
executable bit if unzipping dropped it).</li>
<li>Nothing is written into the FMU's own folder. The FMU can get, set and serialize its state.</li>
</ul>
</body>
</html>
"""


def add_documentation(files: dict, glibc: str) -> None:
    """Add ``documentation/index.html`` to ``files`` (FMU path -> bytes)."""
    files[DOC_PATH] = documentation_html(files["modelDescription.xml"], glibc).encode()


# --- the cross-check folder ---------------------------------------------------------------------
def platform_folder() -> str:
    """The cross-check platform name of this machine (linux64, win64, darwin64)."""
    name = {"linux": "linux", "darwin": "darwin", "win32": "win"}.get(sys.platform, sys.platform)
    return name + ("64" if sys.maxsize > 2 ** 32 else "32")


def _write_csv(path: Path, names, columns) -> None:
    with open(path, "w") as fh:
        fh.write(",".join(names) + "\n")
        for row in zip(*columns):
            fh.write(",".join(repr(float(x)) for x in row) + "\n")


def write_cross_check(fmu: Path, dest: Path) -> Path:
    """Write the cross-check submission folder for ``fmu`` under ``dest``; returns the model
    folder. The reference is the FMU's default experiment run by fmpy with the inputs of
    ``RodFMU_in.csv``."""
    import numpy as np
    from fmpy import read_model_description, simulate_fmu

    md = read_model_description(fmu)
    ex = md.defaultExperiment
    start, stop, step = float(ex.startTime), float(ex.stopTime), float(ex.stepSize)
    folder = (Path(dest) / "fmus" / "2.0" / "cs" / platform_folder() / TOOL /
              (md.version or "0") / MODEL)
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    shutil.copy(fmu, folder / f"{MODEL}.fmu")
    inputs = [v for v in md.modelVariables if v.causality == "input"]
    signal = np.array([(start, *[float(v.start) for v in inputs]),
                       (stop, *[float(v.start) for v in inputs])],
                      dtype=[("time", float)] + [(v.name, float) for v in inputs])
    _write_csv(folder / f"{MODEL}_in.csv", signal.dtype.names,
               [signal[n] for n in signal.dtype.names])
    with open(folder / f"{MODEL}_ref.opt", "w") as fh:
        fh.write(f"StartTime, {start!r}\nStopTime, {stop!r}\nStepSize, {step!r}\n"
                 f"RelTol, {REL_TOL!r}\n")
    result = simulate_fmu(folder / f"{MODEL}.fmu", start_time=start, stop_time=stop,
                          output_interval=step, relative_tolerance=REL_TOL, input=signal,
                          output=list(REF_SIGNALS))
    if result["time"][-1] < stop - 1e-9:
        raise RuntimeError(f"the default experiment stopped at t = {result['time'][-1]} s")
    _write_csv(folder / f"{MODEL}_ref.csv", ("time", *REF_SIGNALS),
               [result["time"], *[result[n] for n in REF_SIGNALS]])
    (folder / "ReadMe.txt").write_text(
        f"{MODEL} {md.version}: a pre-stressed active Kirchhoff rod (rodfmu).\n"
        "Reference: the default experiment (FF rod, follower force F = 25 N/m, a kick),\n"
        "simulated with fmpy from RodFMU_in.csv. Needs Linux x86-64 and nothing else\n"
        "(the FMU carries its runtime); see documentation/index.html inside the FMU.\n")
    return folder


def validate(dest: Path) -> tuple[int, list]:
    """(number of FMUs found, problems) of fmpy's vendor-repository check on ``dest``."""
    from fmpy.cross_check.validate_vendor_repo import validate_repo
    fmu_count, _, problems = validate_repo(str(dest))
    return fmu_count, problems


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu", type=Path, default=Path("build") / "RodFMU.fmu")
    parser.add_argument("--dest", type=Path, default=Path("build") / "cross-check")
    args = parser.parse_args(argv)
    from .build import ensure_fmu
    fmu = ensure_fmu(args.fmu)
    folder = write_cross_check(fmu, args.dest)
    count, problems = validate(args.dest)
    # the repository limits an FMU to 10 MB; one that carries its runtime is about 100 MiB
    size = [p for p in problems if "larger than 10 MB" in p]
    problems = [p for p in problems if p not in size]
    print(f"{folder}: {count} FMU, {len(problems)} problems"
          + (" (and the repository's 10 MB limit, which an FMU that carries its runtime "
             "exceeds)" if size else ""))
    for problem in problems:
        print("  " + problem)
    return 1 if problems or count != 1 else 0


if __name__ == "__main__":
    sys.exit(main())
