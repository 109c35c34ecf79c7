"""Movies, XDMF sidecars and plots of a results file (rodfmu.viz and its CLI commands).

Oracles: frames and pixels read back by imageio (an independent decoder), the XDMF read by
meshio (a third-party reader) against the HDF5 arrays, fields derived from the recorded frames
against the solver's own unknowns (κ, v of the final state), image files decoded again.
"""
import h5py
import imageio.v3 as iio
import numpy as np
import pytest

from rodfmu import Loads, Numerics, Outputs, Perturbation, Scene, Simulation
from rodfmu.cli import main
from rodfmu.viz.plots import DEFAULT_SETS
from rodfmu.viz.results import (Results, cell_curvature, curvature_vector, frame_indices,
                                nodal_field)

N = 12
T_END = 2.0


def _run(path, shape=True, every=2):
    scene = Scene.with_ends("CF", loads=Loads(P_tip=22.76), numerics=Numerics(N=N, dt=0.01),
                            perturbation=Perturbation(amplitude=2.0, plane="in", duration=0.5),
                            outputs=Outputs(shape=shape, every=every), t_end=T_END)
    sim = Simulation(scene)
    sim.run()
    sim.save(path)
    return sim


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("viz") / "run.h5"
    sim = _run(path)
    return path, sim


def test_frame_times_follow_fps_speed_and_window():
    t = np.linspace(0.0, 10.0, 501)
    idx = frame_indices(t, fps=10.0, speed=2.0, t_start=1.0, t_end=5.0)
    assert len(idx) == 21                                  # 4 s / (2 / 10 s) + 1
    assert np.allclose(t[idx], 1.0 + 0.2 * np.arange(21))


@pytest.mark.parametrize("suffix,size", [(".mp4", (640, 720)), (".gif", (320, 360))])
def test_movie_has_the_expected_frames_and_size(recorded, tmp_path, suffix, size):
    path, _ = recorded
    out = tmp_path / f"movie{suffix}"
    rc = main(["animate", str(path), "-o", str(out), "--fps", "10", "--color", "curvature",
               "--size", f"{size[0]}x{size[1]}", "--panel", "E_kin,F0.z,speed", "-q"])
    assert rc == 0
    frames = list(iio.imiter(out))
    assert len(frames) == int(T_END * 10) + 1                # one frame per 0.1 s, both ends
    assert frames[0].shape[:2] == (size[1], size[0])
    # the rod moves: first and last frames differ, and each frame is a real picture
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).max() > 50
    assert len(np.unique(frames[-1].reshape(-1, frames[-1].shape[-1]), axis=0)) > 20


def test_movie_needs_the_shape(tmp_path, capsys):
    path = tmp_path / "noshape.h5"
    _run(path, shape=False)
    assert not path.with_suffix(".xmf").exists()           # no shape: no sidecar, no cost
    assert main(["animate", str(path), "-o", str(tmp_path / "m.mp4"), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rodfmu: error:") and "outputs.shape" in err and "E_kin" in err


def test_xdmf_is_read_by_meshio_and_points_at_the_hdf5_arrays(recorded):
    meshio = pytest.importorskip("meshio")
    path, _ = recorded
    xmf = path.with_suffix(".xmf")
    assert xmf.exists()                                     # written by Simulation.save
    with h5py.File(path, "r") as fh:
        centerline, t = fh["results/centerline"][()], fh["results/t"][()]
        assert fh["xdmf/centerline/000001"].is_virtual       # a view, not a copy
    with meshio.xdmf.TimeSeriesReader(xmf) as reader:
        points, cells = reader.read_points_cells()
        assert reader.num_steps == len(t)
        assert np.array_equal(points, centerline[0])
        assert cells[0].type == "line"
        assert np.array_equal(cells[0].data, np.c_[np.arange(N), np.arange(1, N + 1)])
        for k in range(reader.num_steps):
            tk, point_data, _ = reader.read_data(k)
            assert tk == t[k]
            assert np.array_equal(point_data["position"], centerline[k])
        assert point_data["curvature"].shape == (N + 1, 3)


def test_export_xdmf_rewrites_the_sidecar(recorded, tmp_path):
    path, _ = recorded
    out = tmp_path / "again.xmf"
    assert main(["export-xdmf", str(path), "-o", str(out)]) == 0
    with Results.open(path) as res:
        assert out.read_text().count("<Time ") == len(res.t)


def test_fields_from_the_recorded_shape_match_the_solver_unknowns(recorded):
    path, sim = recorded
    with Results.open(path) as res:
        quats = res["quaternions"][-1]             # the frames at the last sample
        speed = nodal_field(res, "speed")[-1]      # from the centerline, one-sided in time
        kappa_nodes = curvature_vector(res)[-1]
    y = sim.y                                      # the final state: κ, v per node
    scale = np.abs(y[:, 0:3]).max()
    assert scale > 0.05                            # 1/m: the rod is bent
    kappa = cell_curvature(quats, 8.0 / N)         # each cell's rotation, from the frames
    assert np.abs(kappa - 0.5 * (y[1:, 0:3] + y[:-1, 0:3])).max() < 1e-2 * scale
    assert np.abs(kappa_nodes - y[:, 0:3]).max() < 0.1 * scale     # node values: O(ds²)
    v = np.linalg.norm(y[:, 3:6], axis=1)
    assert np.abs(speed - v).max() < 0.05 * v.max()


@pytest.mark.parametrize("args", [["--set", key] for key in DEFAULT_SETS]
                         + [[], ["E_kin", "F0.z"], ["--phase", "r_mid.x"],
                            ["--phase", "r_mid.x", "E_kin"]],
                         ids=list(DEFAULT_SETS) + ["all", "names", "phase1", "phase2"])
def test_plot_writes_an_image(recorded, tmp_path, args):
    path, _ = recorded
    out = tmp_path / "plot.png"
    assert main(["plot", str(path), *args, "-o", str(out)]) == 0
    img = iio.imread(out)
    assert img.shape[0] > 200 and img.shape[1] > 200
    assert len(np.unique(img.reshape(-1, img.shape[-1]), axis=0)) > 10   # not blank


def test_plot_svg(recorded, tmp_path):
    path, _ = recorded
    out = tmp_path / "plot.svg"
    assert main(["plot", str(path), "--set", "energies", "-o", str(out)]) == 0
    assert out.read_text().lstrip().startswith("<?xml") and "<path" in out.read_text()


@pytest.mark.parametrize("name", ["E_nope", "F0[7]", "centerline"])
def test_plot_bad_name_lists_what_the_file_holds(recorded, tmp_path, capsys, name):
    path, _ = recorded
    assert main(["plot", str(path), name, "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rodfmu: error:") and "\n" not in err
    for held in ("E_kin", "F0[3]", "omega3_mid", "r_mid[3]"):
        assert held in err
    assert not (tmp_path / "x.png").exists()


def test_tension_needs_and_uses_the_recorded_nodal_state(tmp_path, recorded, capsys):
    plain, _ = recorded
    assert main(["animate", str(plain), "--color", "tension", "-o", str(tmp_path / "a.mp4"),
                 "-q"]) == 2
    err = capsys.readouterr().err
    assert "results/state" in err and "outputs.state = true" in err
    scene = Scene.with_ends("CF", loads=Loads(P_tip=22.76), numerics=Numerics(N=N, dt=0.01),
                            perturbation=Perturbation(amplitude=2.0, plane="in"),
                            outputs=Outputs(shape=True, every=5, state=True), t_end=0.5)
    sim = Simulation(scene)
    sim.run()
    sim.save(tmp_path / "state.h5")
    with Results.open(tmp_path / "state.h5") as res:
        assert res.shape_of("state") == (len(res.t), N + 1, 12)
        f3 = nodal_field(res, "tension")
    assert np.array_equal(f3[-1], sim.y[:, 11])
    assert abs(f3[-1, -1] + 22.76) < 1e-9         # the free end carries the tip load −P a3
    out = tmp_path / "tension.mp4"
    assert main(["animate", str(tmp_path / "state.h5"), "--color", "tension", "-o", str(out),
                 "-q", "--fps", "10"]) == 0
    assert len(list(iio.imiter(out))) == 6
