"""The Scene rejects every bad input with a ValueError that names the field and its range.

One parametrized case per rejected input, built both through the dataclasses
(Python API) and through TOML files (Scene.from_toml). The accepted edges of
every range are checked too, so a range that is too tight fails as well.
The defaults are checked against the reference paper's Table 1.
"""
import math
from dataclasses import MISSING, fields

import pytest

from rodfmu import End, Fluid, Loads, Numerics, Outputs, Perturbation, Rod, Scene
from rodfmu import scene as scene_module
from rodfmu.errors import ParameterError
from rodfmu.scene import (BASE_STATE_ENDS, END_CODES, SECTIONS, base_state_ends,
                          check_base_state_ends, check_slack)

NAN, INF = float("nan"), float("inf")
END_KINDS = "'clamped', 'pinned', 'free', 'sliding', 'driven'"

def _motion(t):
    return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)


# (id, build, substrings the message must contain: the field and the allowed range)
REJECTED = [
    ("rod.EI nan", lambda: Rod(EI=NAN), ["rod.EI", "finite", "N m^2"]),
    ("rod.EI inf", lambda: Rod(EI=INF), ["rod.EI", "finite"]),
    ("rod.EI -inf", lambda: Rod(EI=-INF), ["rod.EI", "finite"]),
    ("rod.EI zero", lambda: Rod(EI=0.0), ["rod.EI", "> 0", "N m^2"]),
    ("rod.EI negative", lambda: Rod(EI=-29.231), ["rod.EI", "> 0"]),
    ("rod.EI string", lambda: Rod(EI="29.231"), ["rod.EI", "number"]),
    ("rod.EI bool", lambda: Rod(EI=True), ["rod.EI", "number"]),
    ("rod.A zero", lambda: Rod(A=0.0), ["rod.A", "> 0"]),
    ("rod.A negative", lambda: Rod(A=-0.8), ["rod.A", "> 0"]),
    ("rod.m zero", lambda: Rod(m=0.0), ["rod.m", "> 0", "kg/m"]),
    ("rod.m negative", lambda: Rod(m=-1.0), ["rod.m", "> 0"]),
    ("rod.L zero", lambda: Rod(L=0.0), ["rod.L", "> 0", "[m]"]),
    ("rod.L nan", lambda: Rod(L=NAN), ["rod.L", "finite"]),
    ("rod.d zero", lambda: Rod(d=0.0), ["rod.d", "> 0", "[m]"]),
    ("rod.d negative", lambda: Rod(d=-0.01), ["rod.d", "> 0"]),
    ("fluid.drag unknown", lambda: Fluid(drag="stokes"),
     ["fluid.drag", "'none', 'morison', 'linear'"]),
    ("fluid.drag case", lambda: Fluid(drag="Morison"), ["fluid.drag", "'morison'"]),
    ("fluid.rho_f negative", lambda: Fluid(rho_f=-1.0), ["fluid.rho_f", ">= 0", "kg/m^3"]),
    ("fluid.C_n negative", lambda: Fluid(C_n=-0.1), ["fluid.C_n", ">= 0"]),
    ("fluid.C_t negative", lambda: Fluid(C_t=-0.01), ["fluid.C_t", ">= 0"]),
    ("fluid.c_n negative", lambda: Fluid(c_n=-1.0), ["fluid.c_n", ">= 0", "N s/m^2"]),
    ("fluid.c_t negative", lambda: Fluid(c_t=-0.5), ["fluid.c_t", ">= 0", "N s/m^2"]),
    ("fluid.C_n nan", lambda: Fluid(C_n=NAN), ["fluid.C_n", "finite"]),
    ("end kind unknown", lambda: End("welded"), ["kind", END_KINDS]),
    ("driven end without motion", lambda: End("driven"), ["driven", "motion"]),
    ("driven end, motion not callable", lambda: End("driven", motion=(0, 0)), ["motion"]),
    ("motion on a clamped end", lambda: End("clamped", motion=_motion), ["motion", "driven"]),
    ("loads.F nan", lambda: Loads(F=NAN), ["loads.F", "finite", "N/m"]),
    ("loads.F inf", lambda: Loads(F=INF), ["loads.F", "finite"]),
    ("loads.P_tip inf", lambda: Loads(P_tip=-INF), ["loads.P_tip", "finite", "[N]"]),
    ("P_tip at a clamped end", lambda: Scene.with_ends("FF", loads=Loads(P_tip=1.0)),
     ["loads.P_tip", "'free' or 'sliding'"]),
    ("P_tip at a pinned end", lambda: Scene.with_ends("PF", loads=Loads(P_tip=-1.0)),
     ["loads.P_tip", "'free' or 'sliding'"]),
    ("P_tip with the free end at s = 0",
     lambda: Scene(start=End("free"), end=End("clamped"), loads=Loads(P_tip=1.0)),
     ["loads.P_tip", "s = L"]),
    ("both ends free", lambda: Scene(start=End("free"), end=End("free")),
     ["both ends free", "clamp or pin"]),
    ("perturbation.plane unknown", lambda: Perturbation(plane="up"),
     ["perturbation.plane", "'in', 'out'"]),
    ("perturbation.amplitude nan", lambda: Perturbation(amplitude=NAN),
     ["perturbation.amplitude", "finite", "N/m"]),
    ("perturbation.duration zero", lambda: Perturbation(duration=0.0),
     ["perturbation.duration", "> 0", "[s]"]),
    ("numerics.N < 4", lambda: Numerics(N=3), ["numerics.N", "integer", "[4, "]),
    ("numerics.N zero", lambda: Numerics(N=0), ["numerics.N", "[4, "]),
    ("numerics.N non-integer", lambda: Numerics(N=8.5), ["numerics.N", "integer"]),
    ("numerics.N string", lambda: Numerics(N="64"), ["numerics.N", "integer"]),
    ("numerics.N bool", lambda: Numerics(N=True), ["numerics.N", "integer"]),
    ("numerics.N nan", lambda: Numerics(N=NAN), ["numerics.N", "integer"]),
    ("numerics.dt zero", lambda: Numerics(dt=0.0), ["numerics.dt", "> 0", "[s]"]),
    ("numerics.dt negative", lambda: Numerics(dt=-1e-3), ["numerics.dt", "> 0"]),
    ("numerics.dt inf", lambda: Numerics(dt=INF), ["numerics.dt", "finite"]),
    ("numerics.rho_inf below 0", lambda: Numerics(rho_inf=-0.1),
     ["numerics.rho_inf", "[0.0, 1.0]"]),
    ("numerics.rho_inf above 1", lambda: Numerics(rho_inf=1.5),
     ["numerics.rho_inf", "[0.0, 1.0]"]),
    ("numerics.rho_inf nan", lambda: Numerics(rho_inf=NAN), ["numerics.rho_inf", "finite"]),
    ("numerics.newton_tol zero", lambda: Numerics(newton_tol=0.0),
     ["numerics.newton_tol", "[1e-15, 0.01]"]),
    ("numerics.newton_tol too loose", lambda: Numerics(newton_tol=0.1),
     ["numerics.newton_tol", "[1e-15, 0.01]"]),
    ("numerics.max_newton zero", lambda: Numerics(max_newton=0),
     ["numerics.max_newton", "[1, 100]"]),
    ("numerics.max_newton float", lambda: Numerics(max_newton=2.5),
     ["numerics.max_newton", "integer"]),
    ("numerics.min_dt_ratio zero", lambda: Numerics(min_dt_ratio=0.0),
     ["numerics.min_dt_ratio", "[1e-12, 1.0]"]),
    ("numerics.min_dt_ratio above 1", lambda: Numerics(min_dt_ratio=2.0),
     ["numerics.min_dt_ratio", "[1e-12, 1.0]"]),
    ("outputs.every zero", lambda: Outputs(every=0), ["outputs.every", "integer", "[1, "]),
    ("outputs.every float", lambda: Outputs(every=1.5), ["outputs.every", "integer"]),
    ("outputs.energies int", lambda: Outputs(energies=1), ["outputs.energies", "true or false"]),
    ("outputs.end_loads string", lambda: Outputs(end_loads="yes"),
     ["outputs.end_loads", "true or false"]),
    ("outputs.omega3_mid None", lambda: Outputs(omega3_mid=None),
     ["outputs.omega3_mid", "true or false"]),
    ("outputs.follower_moment 0", lambda: Outputs(follower_moment=0),
     ["outputs.follower_moment", "true or false"]),
    ("outputs.shape float", lambda: Outputs(shape=1.0), ["outputs.shape", "true or false"]),
    ("rotary_inertia int", lambda: Scene(rotary_inertia=1), ["rotary_inertia", "true or false"]),
    ("perturbation.angle nan", lambda: Perturbation(angle=NAN),
     ["perturbation.angle", "finite", "rad"]),
    ("perturbation.lag negative", lambda: Perturbation(lag=-0.1),
     ["perturbation.lag", ">= 0", "[s]"]),
    ("t_end negative", lambda: Scene(t_end=-1.0), ["t_end", ">= 0", "[s]"]),
    ("t_end nan", lambda: Scene(t_end=NAN), ["t_end", "finite"]),
    ("section of the wrong type", lambda: Scene(rod=Fluid()), ["rod", "Rod"]),
    ("end of the wrong type", lambda: Scene(end="free"), ["end", "End"]),
    ("unknown end code", lambda: Scene.with_ends("FC"), ["ends", "'FF', 'PF', 'CF'"]),
    ("replace re-validates", lambda: Scene().replace(t_end=-1.0), ["t_end", ">= 0"]),
]


@pytest.mark.parametrize("build, expected", [pytest.param(b, e, id=i) for i, b, e in REJECTED])
def test_rejected(build, expected):
    with pytest.raises(ValueError) as info:
        build()
    for text in expected:
        assert text in str(info.value)


# --- TOML: the same rules through Scene.from_toml --------------------------------------------
REJECTED_TOML = [
    ("unknown key", "[rod]\nE = 1.0\n", ["rod.E", "EI"]),
    ("unknown section", "[solver]\ndt = 1e-3\n", ["solver", "numerics"]),
    ("unknown top-level key", "tend = 1.0\n", ["tend", "t_end"]),
    ("string where a number is expected", '[rod]\nEI = "29.231"\n', ["rod.EI", "number"]),
    ("table where a number is expected", "[rod.EI]\nvalue = 29.231\n", ["rod.EI", "number"]),
    ("array where a number is expected", "[numerics]\nN = [64]\n", ["numerics.N", "integer"]),
    ("bool where a number is expected", "[numerics]\ndt = true\n", ["numerics.dt", "number"]),
    ("string where a bool is expected", '[outputs]\nshape = "true"\n',
     ["outputs.shape", "true or false"]),
    ("number where a table is expected", "rod = 3.0\n", ["rod", "table"]),
    ("top-level number as a string", 't_end = "10 s"\n', ["t_end", "number"]),
    ("negative stiffness", "[rod]\nEI = -29.231\n", ["rod.EI", "> 0"]),
    ("N below 4", "[numerics]\nN = 2\n", ["numerics.N", "[4, "]),
    ("rho_inf above 1", "[numerics]\nrho_inf = 2.0\n", ["numerics.rho_inf", "[0.0, 1.0]"]),
    ("nan", "[loads]\nF = nan\n", ["loads.F", "finite"]),
    ("inf", "[rod]\nL = inf\n", ["rod.L", "finite"]),
    ("unknown drag law", '[fluid]\ndrag = "quadratic"\n', ["fluid.drag", "'morison'"]),
    ("unknown ends code", 'ends = "FX"\n', ["ends", "'FF', 'PF', 'CF'"]),
    ("ends and [start] together", 'ends = "FF"\n[start]\nkind = "clamped"\n', ["ends", "start"]),
    ("motion is Python-only", '[start]\nkind = "driven"\nmotion = "sin"\n', ["start.motion"]),
    ("P_tip without a free end", 'ends = "FF"\n[loads]\nP_tip = 5.0\n', ["loads.P_tip", "'free'"]),
    ("both ends free", '[start]\nkind = "free"\n[end]\nkind = "free"\n', ["both ends free"]),
    ("outputs.every zero", "[outputs]\nevery = 0\n", ["outputs.every", "[1, "]),
    ("unknown start kind", '[start]\nkind = "glued"\n', ["start.kind", END_KINDS]),
    ("unknown end kind", '[end]\nkind = "glued"\n', ["end.kind", END_KINDS]),
    ("driven end from TOML", '[end]\nkind = "driven"\n', ["end.kind", "motion"]),
]


def _toml_params():
    for name, text, expected, *marks in REJECTED_TOML:
        yield pytest.param(text, expected, id=name, marks=marks)


@pytest.mark.parametrize("text, expected", list(_toml_params()))
def test_rejected_toml(tmp_path, text, expected):
    path = tmp_path / "scene.toml"
    path.write_text(text)
    with pytest.raises(ValueError) as info:
        Scene.from_toml(path)
    for piece in expected:
        assert piece in str(info.value)


def test_malformed_toml_is_a_value_error(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text("[rod\nEI = 1\n")
    with pytest.raises(ValueError):
        Scene.from_toml(path)


# --- accepted edges of every range: the ranges are inclusive where the docs say so -------------
ACCEPTED = [
    ("rho_inf 0", lambda: Numerics(rho_inf=0.0), lambda s: s.rho_inf == 0.0),
    ("rho_inf 1", lambda: Numerics(rho_inf=1.0), lambda s: s.rho_inf == 1.0),
    ("N 4", lambda: Numerics(N=4), lambda s: s.N == 4),
    ("N given as 8.0", lambda: Numerics(N=8.0), lambda s: s.N == 8 and type(s.N) is int),
    ("EI given as an int", lambda: Rod(EI=29), lambda s: s.EI == 29.0 and type(s.EI) is float),
    ("zero drag coefficients", lambda: Fluid(rho_f=0.0, C_n=0.0, C_t=0.0, c_n=0.0, c_t=0.0),
     lambda s: s.C_n == 0.0),
    ("negative follower force", lambda: Loads(F=-2.0), lambda s: s.F == -2.0),
    ("min_dt_ratio 1", lambda: Numerics(min_dt_ratio=1.0), lambda s: s.min_dt_ratio == 1.0),
    ("t_end 0", lambda: Scene(t_end=0), lambda s: s.t_end == 0.0),
    ("P_tip at a free end", lambda: Scene.with_ends("CF", loads=Loads(P_tip=9.0)),
     lambda s: s.loads.P_tip == 9.0),
    ("P_tip at a sliding end", lambda: Scene(end=End("sliding"), loads=Loads(P_tip=9.0)),
     lambda s: s.end.kind == "sliding"),
    ("driven end with motion", lambda: End("driven", motion=_motion),
     lambda s: s.motion is _motion),
    ("every 1", lambda: Outputs(every=1), lambda s: s.every == 1),
    ("kick along a2 at angle 0 is exactly a2", lambda: Perturbation(plane="out"),
     lambda s: s.direction == (0.0, 1.0)),
    ("kick turned by 90 degrees from a1 is a2", lambda: Perturbation(angle=math.pi / 2),
     lambda s: abs(s.direction[0]) < 1e-16 and s.direction[1] == 1.0),
    ("kick turned by 90 degrees from a2 is -a1",
     lambda: Perturbation(plane="out", angle=math.pi / 2),
     lambda s: s.direction[0] == -1.0 and abs(s.direction[1]) < 1e-15),
    ("lag 0", lambda: Perturbation(lag=0.0), lambda s: s.lag == 0.0),
]


@pytest.mark.parametrize("build, check", [pytest.param(b, c, id=i) for i, b, c in ACCEPTED])
def test_accepted_edges(build, check):
    assert check(build())


def test_scene_is_immutable():
    scene = Scene()
    with pytest.raises(AttributeError):
        scene.t_end = 2.0


# --- defaults: the paper's Table 1 -----------------------------------------------------------
TABLE_1 = [  # (attribute path, value in the paper's Table 1, SI units)
    ("rod.EI", 29.231),      # N m^2
    ("rod.m", 0.2019),       # kg/m
    ("rod.L", 8.0),          # m
    ("rod.d", 0.0096),       # m
    ("fluid.C_n", 0.1),      # C_perp
    ("fluid.C_t", 0.01),     # C_par
    ("fluid.rho_f", 1000.0),  # kg/m^3, water
]


@pytest.mark.parametrize("path, value", TABLE_1, ids=[p for p, _ in TABLE_1])
def test_defaults_are_table_1(path, value):
    section, name = path.split(".")
    assert getattr(getattr(Scene(), section), name) == value


def test_default_torsional_stiffness_is_table_1():
    # Table 1 gives GJ = 23.385 N m^2 (three decimals); A = GJ/EI = 0.8 reproduces it.
    assert round(Scene().rod.GJ, 3) == 23.385


def test_default_drag_is_morison():
    # The paper's fluid is water with the Morison drag of eq. (7).
    assert Scene().fluid.drag == "morison"


@pytest.mark.parametrize("code, kinds", [("FF", ("clamped", "clamped")),
                                         ("PF", ("clamped", "pinned")),
                                         ("CF", ("clamped", "free"))])
def test_end_codes(code, kinds):
    scene = Scene.with_ends(code)
    assert (scene.start.kind, scene.end.kind) == kinds
    assert Scene.from_dict({"ends": code}) == scene


def test_toml_equals_python(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text('ends = "CF"\nt_end = 2\n[rod]\nA = 1.0\n[numerics]\nN = 16\n'
                    '[loads]\nP_tip = 9.0\n')
    expected = Scene.with_ends("CF", rod=Rod(A=1.0), numerics=Numerics(N=16),
                               loads=Loads(P_tip=9.0), t_end=2.0)
    assert Scene.from_toml(path) == expected


# --- structured errors: what a host reads without parsing the message ---------------------------
STRUCTURED = [  # (id, build, field, allowed, unit, low, high, choices)
    ("positive", lambda: Rod(EI=-1.0), "rod.EI", "> 0", "N m^2", 0.0, None, None),
    ("positive, nan", lambda: Rod(L=NAN), "rod.L", "> 0", "m", 0.0, None, None),
    ("non-negative", lambda: Fluid(rho_f=-1.0), "fluid.rho_f", ">= 0", "kg/m^3", 0.0, None, None),
    ("range", lambda: Numerics(rho_inf=2.0), "numerics.rho_inf", "[0.0, 1.0]", "1", 0.0, 1.0,
     None),
    ("integer", lambda: Numerics(N=2), "numerics.N", "integer in [4, 100000]", "1", 4, 100000,
     None),
    ("any number", lambda: Loads(F="x"), "loads.F", "any finite number", "N/m", None, None, None),
    ("choice", lambda: Fluid(drag="stokes"), "fluid.drag", "one of 'none', 'morison', 'linear'",
     "", None, None, ("none", "morison", "linear")),
    ("flag", lambda: Outputs(shape=1), "outputs.shape", "true or false", "", None, None,
     (True, False)),
    ("top level", lambda: Scene(t_end=-1.0), "t_end", ">= 0", "s", 0.0, None, None),
    ("slack", lambda: check_slack(0.9, "base_state.slack"), "base_state.slack", "[0.0001, 0.7]",
     "1", 1e-4, 0.7, None),
    ("TOML end kind", lambda: Scene.from_dict({"end": {"kind": "glued"}}), "end.kind",
     "one of " + ", ".join(map(repr, scene_module.END_KINDS)), "", None, None, None),
    ("TOML unknown key", lambda: Scene.from_dict({"rod": {"E": 1.0}}), "rod.E",
     "a field of the section", "", None, None, None),
    ("P_tip rule", lambda: Scene.with_ends("FF", loads=Loads(P_tip=1.0)), "loads.P_tip",
     "0 unless end.kind is 'free' or 'sliding'", "N", None, None, None),
]


@pytest.mark.parametrize("build, field, allowed, unit, low, high, choices",
                         [pytest.param(*c[1:], id=c[0]) for c in STRUCTURED])
def test_errors_carry_field_and_rule(build, field, allowed, unit, low, high, choices):
    with pytest.raises(ParameterError) as info:
        build()
    err = info.value
    assert (err.field, err.allowed, err.unit, err.low, err.high) == (field, allowed, unit, low, high)
    if choices is not None:
        assert err.choices == choices
    assert field in str(err)          # the message names the field too


def test_every_scene_error_is_a_parameter_error():
    # the FMU and the CLI read .field: no validator may raise a bare ValueError
    for _, build, _ in REJECTED:
        with pytest.raises(ParameterError):
            build()


def test_sections_are_the_tables_of_scene():
    tables = [(f.name, type(f.default_factory())) for f in fields(Scene)
              if f.default_factory is not MISSING]
    assert list(SECTIONS.items()) == tables


def test_base_state_codes_are_end_codes_between_held_ends():
    for code in BASE_STATE_ENDS:
        start, end = END_CODES[code]
        assert base_state_ends(start, end) == code
    with pytest.raises(ParameterError) as info:
        check_base_state_ends("clamped", "free")
    assert info.value.field == "ends" and "base_state.slack" in str(info.value)
