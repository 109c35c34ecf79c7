"""Nothing unbounded, nothing written without looking: reads, outputs and results files.

Oracles: the bytes of a file before and after a refused write (unchanged), a FIFO no
writer ever opens (a blocking read would hang the test: it is refused at once), the
checksum against a file changed by one byte, and the numbers a budget names.
"""
from __future__ import annotations

import errno
import os

import h5py
import numpy as np
import pytest

from rodfmu import Numerics, Outputs, Scene, Simulation
from rodfmu.cli import main
from rodfmu.io import NoSpaceError, atomic_h5
from rodfmu.viz.results import Results, ResultsError

SCENE = 'ends = "CF"\nt_end = 0.02\n[numerics]\nN = 8\ndt = 0.01\n'


def _error_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.fixture
def results(tmp_path):
    """A small results file with the shape recorded (and its XDMF views)."""
    sim = Simulation(Scene.with_ends("CF", numerics=Numerics(N=8, dt=0.01), t_end=0.05,
                                     outputs=Outputs(shape=True)))
    sim.run()
    path = tmp_path / "run.h5"
    sim.save(path)
    return path


# --- outputs -----------------------------------------------------------------------------------
def _make(kind, tmp_path):
    target = tmp_path / "victim.h5"
    target.write_bytes(b"precious")
    if kind == "symlink":
        link = tmp_path / "link.h5"
        link.symlink_to(target)
        return link, "symbolic link"
    if kind == "fifo":
        fifo = tmp_path / "fifo.h5"
        os.mkfifo(fifo)
        return fifo, "FIFO"
    if kind == "device":
        return "/dev/full", "device"
    if kind == "nul":
        return str(tmp_path / "a\x00b.h5"), "NUL"
    return str(tmp_path / ("x" * 300 + ".h5")), "more than 255"


KINDS = ["symlink", "fifo", "device", "nul", "long name"]


@pytest.mark.parametrize("kind", KINDS)
def test_run_refuses_an_output_that_is_not_a_new_name_or_a_regular_file(tmp_path, capsys, kind):
    out, reason = _make(kind, tmp_path)
    scene = tmp_path / "s.toml"
    scene.write_text(SCENE)
    assert main(["run", str(scene), "-q", "-o", str(out)]) == 2
    assert reason in _error_line(capsys)
    assert (tmp_path / "victim.h5").read_bytes() == b"precious"
    assert not (os.path.exists("/dev/full") and os.path.isfile("/dev/full"))


@pytest.mark.parametrize("kind", ["symlink", "fifo", "device"])
def test_plot_refuses_to_write_through_a_link_or_onto_a_special_file(results, tmp_path, capsys,
                                                                      kind):
    out, reason = _make(kind, tmp_path)
    out = str(out).replace(".h5", ".png") if kind != "device" else out
    if kind == "symlink":
        os.remove(tmp_path / "link.h5")
        (tmp_path / "link.png").symlink_to(tmp_path / "victim.h5")
    elif kind == "fifo":
        os.remove(tmp_path / "fifo.h5")
        os.mkfifo(out)
    status = main(["plot", str(results), "-o", str(out)])
    assert status == 2 and (reason in _error_line(capsys) or kind == "device")
    assert (tmp_path / "victim.h5").read_bytes() == b"precious"


def test_a_full_disk_keeps_the_previous_file_and_says_no_space_left(tmp_path, monkeypatch):
    """The disk fills while the temporary is flushed (ENOSPC from fsync, as NFS reports it):
    the previous file is byte for byte intact and no temporary is left."""
    import rodfmu.io as rio
    target = tmp_path / "out.h5"
    with atomic_h5(target) as fh:
        fh["a"] = np.arange(3.0)
    before = target.read_bytes()

    def full(path, directory=False):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
    monkeypatch.setattr(rio, "_fsync_path", full)
    with pytest.raises(NoSpaceError, match="no space left"):
        with atomic_h5(target) as fh:
            fh["a"] = np.arange(1000.0)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["out.h5"]


def test_views_are_built_inside_the_one_rename(results, tmp_path, monkeypatch):
    """A failure while the XDMF views are added leaves the previous results file whole."""
    import rodfmu.viz.xdmf as xdmf
    before = results.read_bytes()

    def broken(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(xdmf, "_virtual_rows", broken)
    with pytest.raises(NoSpaceError):
        xdmf.write_xdmf(results)
    assert results.read_bytes() == before


# --- reads -------------------------------------------------------------------------------------
@pytest.mark.parametrize("command", ["validate", "run"])
def test_a_fifo_or_a_device_as_scene_is_refused_at_once(tmp_path, capsys, command):
    fifo = tmp_path / "scene.toml"
    os.mkfifo(fifo)
    for path in (fifo, "/dev/zero"):
        assert main([command, str(path)] + (["-q", "-o", str(tmp_path / "o.h5")]
                                            if command == "run" else [])) == 2
        assert "not a regular file" in _error_line(capsys)


def test_a_scene_file_over_the_limit_and_a_deep_one_are_one_line_errors(tmp_path, capsys):
    big = tmp_path / "big.toml"
    big.write_bytes(b"# " + b"x" * (1 << 20) + b"\n")
    assert main(["validate", str(big)]) == 2
    assert "larger than 1048576 bytes" in _error_line(capsys)
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 100_000 + "]" * 100_000 + "\n")
    assert main(["validate", str(deep)]) == 2
    assert "nested too deeply" in _error_line(capsys)


# --- results files -------------------------------------------------------------------------------
def test_a_results_file_carries_the_checksum_of_its_data(results):
    with Results.open(results) as res:                          # verified
        assert res.t.shape == (6,)
    with h5py.File(results, "r+") as fh:                        # 1 KiB of garbage
        c = fh["results/centerline"]
        flat = c[()].reshape(-1)
        flat[:128] = np.frombuffer(os.urandom(1024), dtype=np.float64)
        c[...] = flat.reshape(c.shape)
    with pytest.raises(ResultsError, match="do not match their checksum"):
        Results.open(results)
    Results.open(results, verify=False).close()                  # --no-verify


def test_the_cli_refuses_a_damaged_results_file_unless_no_verify(results, tmp_path, capsys):
    with h5py.File(results, "r+") as fh:
        fh["results/E_kin"][0] += 1.0
    out = tmp_path / "e.png"
    assert main(["plot", str(results), "E_kin", "-o", str(out)]) == 2
    assert "checksum" in _error_line(capsys) and not out.exists()
    assert main(["plot", str(results), "E_kin", "-o", str(out), "--no-verify"]) == 0
    assert out.stat().st_size > 0


def _crafted(tmp_path, how) -> str:
    path = tmp_path / f"{how}.h5"
    outside = tmp_path / "outside.bin"
    outside.write_bytes(np.arange(6.0).tobytes())
    with h5py.File(path, "w") as fh:
        grp = fh.create_group("results")
        if how == "external storage":
            grp.create_dataset("t", shape=(6,), dtype="<f8", external=[(str(outside), 0, 48)])
        elif how == "external link":
            with h5py.File(tmp_path / "other.h5", "w") as other:
                other["t"] = np.arange(6.0)
            grp["t"] = h5py.ExternalLink(str(tmp_path / "other.h5"), "/t")
        elif how == "virtual":
            layout = h5py.VirtualLayout(shape=(6,), dtype="<f8")
            layout[:] = h5py.VirtualSource(str(tmp_path / "missing.h5"), "t", shape=(6,))
            grp.create_virtual_dataset("t", layout, fillvalue=0.0)
        elif how == "declared shape":
            grp["t"] = np.arange(6.0)
            grp.create_dataset("centerline", shape=(10 ** 8, 9, 3), dtype="<f8",
                               chunks=(1, 9, 3))
        elif how == "strings":
            grp["t"] = np.array([b"0", b"1"])
    return str(path)


@pytest.mark.parametrize("how, reason", [
    ("external storage", "external files"), ("external link", "ExternalLink"),
    ("virtual", "virtual dataset"), ("declared shape", "GiB"), ("strings", "dtype"),
])
def test_results_files_that_are_not_their_own_bytes_are_refused(tmp_path, capsys, how, reason):
    path = _crafted(tmp_path, how)
    with pytest.raises(ResultsError, match=reason):
        Results.open(path, verify=False)
    assert main(["export-xdmf", path, "--no-verify"]) == 2
    assert reason in _error_line(capsys)


def test_chunks_that_were_never_written_are_not_read_as_zeros(tmp_path):
    path = tmp_path / "holes.h5"
    with h5py.File(path, "w") as fh:
        fh["results/t"] = np.arange(6.0)
        fh["results"].create_dataset("E_kin", shape=(6,), dtype="<f8", chunks=(2,))
    with pytest.raises(ResultsError, match="would read as fill values"):
        Results.open(path, verify=False)


# --- memory-hungry requests ------------------------------------------------------------------------
def test_a_movie_of_too_many_frames_is_refused_with_the_number(results, tmp_path, capsys):
    assert main(["animate", str(results), "-o", str(tmp_path / "m.mp4"), "--speed", "1e-9",
                 "-q"]) == 2
    line = _error_line(capsys)
    assert "1.25e+09 frames" in line and "90000" in line


@pytest.mark.parametrize("size, dpi, reason", [("100000x100000", 100, "3.815e+04 MiB of pixels"),
                                               ("640x720", 10 ** 6, "--dpi must be in")])
def test_a_frame_over_the_pixel_budget_is_refused(results, tmp_path, capsys, size, dpi, reason):
    """100000 × 100000 px × 4 bytes = 38147 MiB; text scales with dpi (1e6 dpi: GB glyphs)."""
    assert main(["animate", str(results), "-o", str(tmp_path / "m.mp4"), "--size", size,
                 "--dpi", str(dpi), "-q"]) == 2
    assert reason in _error_line(capsys)


def test_a_fifo_in_the_base_state_cache_is_replaced_not_read(tmp_path):
    import warnings

    from rodfmu import Rod
    from rodfmu.base_state import base_state
    first = base_state("FF", 0.3, rod=Rod(), N=8, cache=tmp_path)
    (path,) = (tmp_path / "base_states").glob("*.h5")
    path.unlink()
    os.mkfifo(path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        again = base_state("FF", 0.3, rod=Rod(), N=8, cache=tmp_path)
    assert any("FIFO" in str(w.message) for w in caught)
    assert path.is_file() and np.allclose(again.state, first.state, rtol=1e-9, atol=1e-12)


def _peer(reply):
    """A TCP server on a free port that accepts one connection and then says nothing
    (``reply`` None), closes at once (b""), or sends ``reply``."""
    import socket
    import threading
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)

    def serve():
        conn, _ = srv.accept()
        if reply:
            conn.sendall(reply)
        if reply is None:
            conn.recv(1)                  # until the client gives up
        conn.close()
        srv.close()
    threading.Thread(target=serve, daemon=True).start()
    return f"tcp://127.0.0.1:{srv.getsockname()[1]}"


@pytest.mark.parametrize("reply, reason", [
    (None, "sent no dask handshake within 0.5 s"),
    (b"", "closed the connection before a dask handshake"),
    (b"\xff" * 7 + b"\x2f" + b"garbage", "announces 3458764513820540927 bytes"),
])
def test_a_peer_that_does_not_speak_dask_is_refused_within_the_wait(reply, reason):
    from rodfmu.sweep import SchedulerUnreachable, _check_reachable
    with pytest.raises(SchedulerUnreachable, match=reason):
        _check_reachable(_peer(reply), wait=0.5)


def test_sweep_at_a_garbage_scheduler_is_a_one_line_error(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text('[scene]\nends = "CF"\n[grid]\n"loads.F" = [1.0]\n')
    assert main(["sweep", str(spec), "--scheduler", _peer(b"HTTP/1.1 400 Bad\r\n\r\n"),
                 "--out", str(tmp_path / "o.h5")]) == 2
    assert "does not speak dask's protocol" in _error_line(capsys)


def test_a_flipped_bit_anywhere_is_refused_or_reads_the_same_data(results):
    """40 random single-bit flips (seeded): each is refused with a ResultsError (damaged
    metadata included: no KeyError or RuntimeError of h5py) or changes no byte of the data
    read (a flip in unused bytes or in the derived xdmf views)."""
    import random
    rng = random.Random(5)
    pristine = results.read_bytes()
    with h5py.File(results, "r") as fh:
        reference = {k: fh["results"][k][()] for k in fh["results"]}
    outcomes = set()
    for _ in range(40):
        data = bytearray(pristine)
        bit = rng.randrange(len(data) * 8)
        data[bit // 8] ^= 1 << (bit % 8)
        results.write_bytes(bytes(data))
        try:
            with Results.open(results) as res:
                assert all(np.array_equal(res[k], v) for k, v in reference.items())
            outcomes.add("same")
        except ResultsError:
            outcomes.add("refused")
    assert "refused" in outcomes


@pytest.mark.parametrize("command", ["run", "plot", "export-xdmf"])
def test_a_read_only_folder_is_a_one_line_error(results, tmp_path, capsys, monkeypatch, command):
    """EROFS from every new file (a read-only mount; root ignores modes, so it is injected)."""
    import tempfile

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))
    scene = tmp_path / "s.toml"
    scene.write_text(SCENE)
    before = results.read_bytes()
    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    args = {"run": ["run", str(scene), "-q", "-o", str(tmp_path / "o.h5")],
            "plot": ["plot", str(results), "-o", str(tmp_path / "p.png")],
            "export-xdmf": ["export-xdmf", str(results)]}[command]
    assert main(args) in (1, 2)
    assert "Read-only file system" in _error_line(capsys)
    assert results.read_bytes() == before
