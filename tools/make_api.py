"""Write docs/api.md, the API reference, from the docstrings of the public API.

    .venv/bin/python tools/make_api.py            # rewrite docs/api.md
    .venv/bin/python tools/make_api.py --check    # exit 1 if docs/api.md is not current

``API`` below is the public face (what the README and docs/ use); everything else is
internal. tests/test_docs.py checks that docs/api.md is what this script writes, and that
every callable listed here has type hints.
"""
from __future__ import annotations

import argparse
import importlib
import inspect
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET = ROOT / "docs" / "api.md"

# module -> (what it is for, public names in the order shown)
API = {
    "rodfmu": ("A scene and its simulation: the classes most programs need.",
               ["Scene", "Rod", "Fluid", "End", "Loads", "Perturbation", "Numerics", "Outputs",
                "Simulation", "SolverError"]),
    "rodfmu.base_state": ("Stable buckled equilibria (base states), cached on disk.",
                          ["base_state", "BaseState", "secondary_bifurcation_slack"]),
    "rodfmu.analysis": ("Frequencies, growth rates, swirl and flip rates of recorded outputs.",
                        ["dominant_frequency", "growth_rate", "swirl_and_flip_rates",
                         "bisect_onset", "phase_portrait", "plot_limit_cycle",
                         "FrequencyEstimate", "GrowthRate", "SwirlFlipRates", "OnsetBracket",
                         "NoOscillationError"]),
    "rodfmu.onset": ("Static branches in the load, their folds and Hopf points.",
                     ["static_branch", "flapping_onset", "flutter_load", "Onset"]),
    "rodfmu.orbits": ("The stepper as a map, for periodic orbits and rotating waves.",
                      ["StepMap"]),
    "rodfmu.orbits.periodic": ("Periodic orbits by shooting, with Floquet multipliers.",
                               ["find_periodic_orbit", "guess_from_run", "PeriodicOrbit"]),
    "rodfmu.orbits.krylov": ("Matrix-free shooting: monodromy products over a recorded period, "
                             "Arnoldi for the leading multipliers.",
                             ["Period", "floquet_arnoldi"]),
    "rodfmu.orbits.rotating": ("Rotating waves (steady swirls and whirls) and their exponents.",
                               ["find_rotating_wave", "omega_guess", "RotatingWave"]),
    "rodfmu.orbits.branches": ("Orbits and waves followed in a load.",
                               ["orbit_branch", "wave_branch"]),
    "rodfmu.sweep": ("Parameter sweeps on dask (extra `[sweeps]`), one crash-safe HDF5 file.",
                     ["run_sweep", "run_sweep_file", "read_sweep", "SweepReport"]),
    "rodfmu.viz.animate": ("Movies and stills of a results file (extra `[movies]`).",
                           ["animate", "stills"]),
    "rodfmu.scenes": ("The example scenes shipped with the package.",
                      ["example_names", "example_text", "write_example"]),
    "rodfmu.errors": ("Errors for bad input.", ["ParameterError", "CliError"]),
    "rodfmu.extras": ("Optional dependencies and the extras that bring them.",
                      ["require", "MissingExtra"]),
    "rodfmu.notices": ("Announcements of long waits (numba's first compile, base states).",
                       ["set_sink", "notify"]),
    "rodfmu.io": ("The cache folder.", ["cache_root"]),
}


def public_callables():
    """(qualified name, object) of every function, class and public method in API."""
    out = []
    for module, (_, names) in API.items():
        mod = importlib.import_module(module)
        for name in names:
            obj = getattr(mod, name)
            out.append((f"{module}.{name}", obj))
            if inspect.isclass(obj):
                for attr, member in _methods(obj):
                    out.append((f"{module}.{name}.{attr}", member))
    return out


def _methods(cls):
    """Public methods defined on ``cls`` itself (not inherited), in source order."""
    found = []
    for attr, raw in vars(cls).items():
        if attr.startswith("_"):
            continue
        func = raw.__func__ if isinstance(raw, (classmethod, staticmethod)) else raw
        if isinstance(raw, classmethod):
            found.append((attr, getattr(cls, attr)))      # bound: its signature has no cls
        elif inspect.isfunction(func):
            found.append((attr, func))
        elif isinstance(raw, property) and raw.fget is not None:
            found.append((attr, raw))
    return found


LISTED_SECTIONS = ("Parameters", "Other Parameters", "Attributes", "Returns", "Yields", "Raises")


def _signature(name: str, obj) -> str:
    if isinstance(obj, property):
        return name
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return name
    text = str(sig).replace("'", "").replace('"', "")
    return f"{name}{text}"


def _docstring(obj) -> str:
    """The docstring as Markdown: numpydoc section headers bold, parameter lines listed."""
    doc = inspect.getdoc(obj.fget if isinstance(obj, property) else obj) or ""
    lines, out = doc.splitlines(), []
    i, listing, described = 0, False, False     # listing: in Parameters, Attributes, ...
    while i < len(lines):
        line = lines[i]
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        if line.strip() and re.fullmatch(r"-{3,}", nxt.strip()):
            out += ["", f"**{line.strip()}**", ""]
            listing = line.strip() in LISTED_SECTIONS
            i += 2
            continue
        param = re.fullmatch(r"(\w[\w, ]*?)\s*:\s*(.+)", line) if listing else None
        if param and not line.startswith(" "):
            out.append(f"- `{param.group(1)}` : {param.group(2)}")
            described = False
        elif line.startswith("    ") and out and out[-1].startswith("- "):
            out[-1] += (" " if described else " — ") + line.strip()
            described = True
        else:
            out.append(line)
        i += 1
    return "\n".join(out).strip()


def render() -> str:
    parts = ["# API reference", "",
             "Generated from the docstrings by `tools/make_api.py` (do not edit by hand; "
             "`tests/test_docs.py` checks that it is current). Units are SI.", ""]
    for module, (purpose, names) in API.items():
        parts += [f"## `{module}`", "", purpose, ""]
        mod = importlib.import_module(module)
        for name in names:
            obj = getattr(mod, name)
            kind = "class" if inspect.isclass(obj) else "function"
            parts += [f"### {kind} `{module}.{name}`", "", "```python",
                      _signature(name, obj), "```", "", _docstring(obj), ""]
            if inspect.isclass(obj):
                for attr, member in _methods(obj):
                    label = "property" if isinstance(member, property) else "method"
                    parts += [f"#### {label} `{name}.{attr}`", "", "```python",
                              _signature(attr, member), "```", "", _docstring(member), ""]
    return re.sub(r"\n{3,}", "\n\n", "\n".join(parts)).rstrip() + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if docs/api.md is not current")
    args = ap.parse_args(argv)
    text = render()
    if args.check:
        current = TARGET.read_text(encoding="utf-8") if TARGET.exists() else ""
        if current != text:
            print(f"{TARGET} is not current: run python tools/make_api.py", file=sys.stderr)
            return 1
        return 0
    TARGET.write_text(text, encoding="utf-8")
    print(f"wrote {TARGET}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
