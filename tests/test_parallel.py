"""Trajectories in parallel: every backend gives the serial result bit for bit.

One small scene (a periodic contact network with random contact forces) deformed by a known
cell gradient over several frames, written as a multi-frame dump, gzipped, and one frame
per file. Each backend (processes, Dask on a LocalCluster, MPI under the wheel's mpiexec)
must give the same JSON (frames, increments, total) and the same CSV tables as the serial
engine, and the serial engine must give the cell's deformation to round-off.
"""

from __future__ import annotations

import gzip
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dem_strain import analyze
from dem_strain.cli import main
from dem_strain.errors import InputError
from dem_strain.scenes import disordered_lattice
from dem_strain.parallel import ParallelTrajectory, chunk_size_for, make_plan
from dem_strain.readers import index_frames, read_dump_custom, read_dump_local, split_frames
from dem_strain.testing import assert_strain_matches_cell, deformed
from dem_strain.writers import write_dump_custom, write_dump_local

BIN = Path(sys.executable).parent
N_FRAMES = 9


def _gradient(k: int, n_frames: int) -> np.ndarray:
    # biaxial compression plus simple shear, growing with the frame number to ~1 %
    return k / (n_frames - 1) * np.array([[0.006, 0.008], [0.0, -0.008]])


def _scene(n_frames: int, n: int = 150, seed: int = 3):
    """A disordered, loaded periodic network (rattlers and dangling chains included) in a
    cell deformed by a known gradient, with a non-affine fluctuation, frame by frame."""
    s0 = disordered_lattice(n, seed=seed)
    if s0.image is None:
        s0 = replace(s0, image=np.zeros((s0.n_particles, 2), np.int64), _cache={})
    return [s0] + [deformed(s0, _gradient(k, n_frames), fluctuation=0.01, seed=k,
                            timestep=100 * k) for k in range(1, n_frames)]


def _write(folder: Path, snaps, contact_snaps=None) -> dict:
    """The atoms of ``snaps`` and the contacts of ``contact_snaps`` (default: the same
    frames) as one dump each, gzipped, and one file per frame."""
    contact_snaps = snaps if contact_snaps is None else contact_snaps
    folder.mkdir(parents=True, exist_ok=True)
    a, c = folder / "atoms.dump", folder / "contacts.dump"
    write_dump_custom(a, snaps)
    write_dump_local(c, contact_snaps)
    for p in (a, c):
        with open(p, "rb") as src, gzip.open(f"{p}.gz", "wb") as dst:
            shutil.copyfileobj(src, dst)
    per = folder / "per-frame"
    per.mkdir()
    for s in snaps:
        write_dump_custom(per / f"atoms.{s.timestep}.dump", [s])
    for s in contact_snaps:
        write_dump_local(per / f"contacts.{s.timestep}.dump", [s])
    return {"plain": (str(a), str(c)), "gzip": (f"{a}.gz", f"{c}.gz"),
            "per-frame": (str(per / "atoms.*.dump"), str(per / "contacts.*.dump"))}


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    snaps = _scene(N_FRAMES)
    inputs = _write(tmp_path_factory.mktemp("parallel"), snaps)
    ref = analyze(*inputs["plain"], keep_contacts=True)
    return {"snaps": snaps, "inputs": inputs, "ref": ref,
            "ref_json": json.dumps(ref.as_dict())}


@pytest.fixture(scope="module")
def dask_client():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        yield client


def _same(result, scene) -> None:
    assert json.dumps(result.as_dict()) == scene["ref_json"]


def test_the_serial_reference_is_the_cells_deformation(scene):
    ref, snaps = scene["ref"], scene["snaps"]
    assert len(ref.frames) == N_FRAMES and len(ref.increments) == N_FRAMES - 1
    assert_strain_matches_cell(ref)  # per increment and composed, to 1e-10 relative
    F_cell = snaps[-1].cell.matrix @ np.linalg.inv(snaps[0].cell.matrix)
    np.testing.assert_allclose(ref.deformation_gradient, F_cell, rtol=0, atol=1e-13)
    np.testing.assert_allclose(F_cell, np.eye(2) + _gradient(N_FRAMES - 1, N_FRAMES), atol=1e-14)
    assert np.abs(np.asarray(ref.frames[3].stress)).max() > 0  # forces are not all zero
    assert ref.frames[0].n_rattlers > 0


@pytest.mark.parametrize("kind", ["plain", "gzip", "per-frame"])
@pytest.mark.parametrize("chunk", [None, 1, 3])
def test_processes_equal_serial_bit_for_bit(scene, kind, chunk):
    r = analyze(*scene["inputs"][kind], backend="multiprocessing", n_workers=2,
                chunk_size=chunk)
    _same(r, scene)


@pytest.mark.parametrize("kind", ["gzip", "per-frame"])
def test_serial_backend_on_streams_and_file_lists(scene, kind):
    _same(analyze(*scene["inputs"][kind], backend="serial"), scene)


@pytest.mark.parametrize("kind", ["plain", "gzip", "per-frame"])
def test_dask_equals_serial_bit_for_bit(scene, dask_client, kind):
    r = analyze(*scene["inputs"][kind], backend="dask", client=dask_client, chunk_size=2)
    _same(r, scene)


def test_per_contact_tables_come_back_in_frame_order(scene):
    r = analyze(*scene["inputs"]["plain"], backend="multiprocessing", n_workers=2,
                chunk_size=2, keep_contacts=True)
    a, b = r.contacts_table(), scene["ref"].contacts_table()
    assert len(a) == len(b) > 0
    assert a.equals(b)


def test_on_frame_is_called_here_in_frame_order(scene):
    seen = []
    analyze(*scene["inputs"]["plain"], backend="multiprocessing", n_workers=2, chunk_size=1,
            on_frame=lambda f, inc: seen.append((f.frame, None if inc is None else inc.end)))
    assert seen == [(k, None if k == 0 else 100 * k) for k in range(N_FRAMES)]


def test_chunks_overlap_by_one_frame(scene):
    from dem_strain.parallel import chunk_jobs, Settings
    plan = make_plan(*scene["inputs"]["plain"])
    jobs = list(chunk_jobs(plan, Settings(), 3))
    assert [(j.first, j.n_frames, j.emit_first) for j in jobs] == \
        [(0, 4, True), (3, 4, False), (6, 3, False)]
    assert chunk_size_for(97, 2) == 24 and chunk_size_for(2, 8) == 1
    assert chunk_size_for(10 ** 5, 2) == 32


# ---------------------------------------------------------------------------------------
# reading in parallel
# ---------------------------------------------------------------------------------------

def test_index_gives_each_frame_its_offset_and_line(scene):
    atoms, contacts = scene["inputs"]["plain"]
    full = list(read_dump_custom(atoms))
    idx = index_frames(atoms, "ATOMS")
    assert [e.timestep for e in idx] == [f.timestep for f in full]
    text = Path(atoms).read_bytes()
    for e in idx:
        assert text[e.start.offset:].startswith(b"ITEM: TIMESTEP")
        assert text[:e.start.offset].count(b"\n") == e.start.line
        f = next(read_dump_custom(atoms, start=e.start))
        assert f.frame == e.start.frame
        assert np.array_equal(f.positions, full[e.start.frame].positions)
    for (t, start), e in zip(split_frames(contacts + ".gz", "ENTRIES"),
                             index_frames(contacts, "ENTRIES")):
        assert t == e.timestep and start.line == e.start.line
        assert start.data == Path(contacts).read_bytes()[e.start.offset:][:len(start.data)]


def test_index_handles_units_time_items_and_empty_frames(tmp_path):
    p = tmp_path / "local.dump"
    frame = ("ITEM: UNITS\nlj\nITEM: TIME\n0.5\nITEM: TIMESTEP\n{t}\nITEM: NUMBER OF "
             "ENTRIES\n{n}\nITEM: BOX BOUNDS pp pp pp\n0 1\n0 1\n-0.5 0.5\n"
             "ITEM: ENTRIES a b\n{rows}")
    p.write_text(frame.format(t=0, n=2, rows="1 2\n3 4\n") + frame.format(t=5, n=0, rows="")
                 + frame.format(t=9, n=1, rows="5 6\n"))
    idx = index_frames(p, "ENTRIES")
    assert [(e.timestep, e.count) for e in idx] == [(0, 2), (5, 0), (9, 1)]
    serial = list(read_dump_local(p))
    for e, f in zip(idx, serial):
        g = next(read_dump_local(p, start=e.start))
        assert g.timestep == f.timestep and g.first_line == f.first_line
        assert np.array_equal(g["b"], f["b"])


def test_a_bad_frame_is_named_as_the_serial_run_names_it(scene, tmp_path):
    atoms, contacts = scene["inputs"]["plain"]
    lines = Path(atoms).read_text().splitlines(keepends=True)
    starts = [i for i, ln in enumerate(lines) if ln.startswith("ITEM: TIMESTEP")]
    bad = lines.copy()
    row = starts[6] + 9 + 4  # a data row of frame 6
    bad[row] = bad[row].replace(" ", " x", 1)
    p = tmp_path / "atoms.dump"
    p.write_text("".join(bad))
    with pytest.raises(InputError) as serial:
        analyze(p, contacts)
    assert "frame 6" in str(serial.value)
    for chunk in (1, 4):
        with pytest.raises(InputError) as par:
            analyze(p, contacts, backend="multiprocessing", n_workers=2, chunk_size=chunk)
        assert str(par.value) == str(serial.value)
    # two bad frames: the earliest is reported, as the serial run reports it
    bad[starts[2] + 9 + 1] = "1 1 nan\n"
    p.write_text("".join(bad))
    with pytest.raises(InputError) as serial:
        analyze(p, contacts)
    with pytest.raises(InputError) as par:
        analyze(p, contacts, backend="multiprocessing", n_workers=2, chunk_size=1)
    assert "frame 2" in str(serial.value) and str(par.value) == str(serial.value)


def test_unpaired_timesteps_are_refused_before_any_work(scene, tmp_path):
    atoms, contacts = scene["inputs"]["plain"]
    short = tmp_path / "contacts.dump"
    text = Path(contacts).read_text()
    short.write_text(text[:text.rindex("ITEM: TIMESTEP")])
    with pytest.raises(InputError) as serial:
        analyze(atoms, short)
    for where in (short, f"{short}.gz"):
        if str(where).endswith(".gz"):
            with open(short, "rb") as src, gzip.open(where, "wb") as dst:
                shutil.copyfileobj(src, dst)
        with pytest.raises(InputError) as par:
            analyze(atoms, where, backend="multiprocessing", n_workers=2, chunk_size=2)
        assert str(par.value) == str(serial.value).replace(str(short), str(where))


def test_interrupt_keeps_the_finished_frames_in_order(scene, monkeypatch):
    import dem_strain.parallel as par
    emitted = []
    original = par.ParallelTrajectory._emit

    def emit_then_interrupt(self, res):
        original(self, res)
        emitted.append(res.number)
        if len(emitted) == 2:
            raise KeyboardInterrupt
    monkeypatch.setattr(par.ParallelTrajectory, "_emit", emit_then_interrupt)
    t = ParallelTrajectory(backend="multiprocessing", n_workers=2, chunk_size=2)
    with pytest.raises(KeyboardInterrupt):
        t.compute(*scene["inputs"]["plain"])
    ref = scene["ref"].as_dict()
    got = t.result.as_dict()
    assert len(got["frames"]) == 5 and got["frames"] == ref["frames"][:5]
    assert got["increments"] == ref["increments"][:4]


def test_bad_arguments(scene):
    with pytest.raises(InputError, match="unknown backend"):
        analyze(*scene["inputs"]["plain"], backend="threads")
    with pytest.raises(InputError, match="on_increment"):
        analyze(*scene["inputs"]["plain"], backend="multiprocessing",
                on_increment=lambda a, b: None)
    with pytest.raises(InputError, match="n_workers"):
        analyze(*scene["inputs"]["plain"], backend="multiprocessing", n_workers=0)
    with pytest.raises(InputError, match="picklable"):
        analyze(*scene["inputs"]["plain"], backend="multiprocessing", n_workers=2,
                walls=lambda frame: None)


# ---------------------------------------------------------------------------------------
# the command line
# ---------------------------------------------------------------------------------------

def _cli_outputs(folder: Path) -> tuple[dict, dict]:
    data = json.loads((folder / "out.json").read_text())
    tables = {name: (folder / "csv" / name).read_bytes()
              for name in ("frames.csv", "increments.csv", "contacts.csv", "particles.csv")}
    return {k: data[k] for k in ("frames", "increments", "total")}, tables


@pytest.fixture(scope="module")
def cli_reference(scene, tmp_path_factory):
    out = tmp_path_factory.mktemp("cli-serial")
    atoms, contacts = scene["inputs"]["plain"]
    assert main(["--quiet", "analyze", "--atoms", atoms, "--contacts", contacts,
                 "--json", str(out / "out.json"), "--csv", str(out / "csv")]) == 0
    return _cli_outputs(out)


@pytest.mark.parametrize("kind", ["plain", "gzip", "per-frame"])
def test_cli_workers_write_the_serial_json_and_csv(scene, cli_reference, tmp_path, kind):
    atoms, contacts = scene["inputs"][kind]
    assert main(["--quiet", "analyze", "--atoms", atoms, "--contacts", contacts,
                 "--json", str(tmp_path / "out.json"), "--csv", str(tmp_path / "csv"),
                 "--workers", "2", "--chunk", "2"]) == 0
    data, tables = _cli_outputs(tmp_path)
    assert data == cli_reference[0]
    assert tables == cli_reference[1]  # byte for byte, rows in frame order
    par = json.loads((tmp_path / "out.json").read_text())["parallel"]
    assert (par["backend"], par["n_workers"], par["chunk_size"]) == ("multiprocessing", 2, 2)


def test_cli_scheduler_address(scene, cli_reference, dask_client, tmp_path):
    atoms, contacts = scene["inputs"]["gzip"]
    address = dask_client.scheduler.address
    assert main(["--quiet", "analyze", "--atoms", atoms, "--contacts", contacts,
                 "--json", str(tmp_path / "out.json"), "--csv", str(tmp_path / "csv"),
                 "--scheduler", address]) == 0
    data, tables = _cli_outputs(tmp_path)
    assert data == cli_reference[0] and tables == cli_reference[1]


def test_cli_failing_worker_exits_2_and_writes_nothing(scene, tmp_path, capsys):
    atoms, contacts = scene["inputs"]["plain"]
    text = Path(atoms).read_text()
    cut = tmp_path / "atoms.dump"
    cut.write_text(text[:text.rindex("ITEM: TIMESTEP") + 400])  # the last frame truncated
    rc = main(["analyze", "--atoms", str(cut), "--contacts", contacts, "--json",
               str(tmp_path / "out.json"), "--workers", "2", "--chunk", "2"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and not (tmp_path / "out.json").exists()
    assert len(err) == 1 and f"frame {N_FRAMES - 1}" in err[0] and "truncated" in err[0]


def test_cli_scheduler_needs_dask_backend(scene, tmp_path, capsys):
    atoms, contacts = scene["inputs"]["plain"]
    rc = main(["analyze", "--atoms", atoms, "--contacts", contacts, "--json",
               str(tmp_path / "o.json"), "--scheduler", "tcp://x:1", "--backend", "mpi"])
    assert rc == 2 and "--scheduler" in capsys.readouterr().err


def _env() -> dict:
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[1] / "src")
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.mark.mpi
@pytest.mark.parametrize("kind", ["plain", "gzip", "per-frame"])
def test_mpiexec_two_ranks_write_the_serial_json_and_csv(scene, cli_reference, tmp_path,
                                                         kind):
    pytest.importorskip("mpi4py")
    mpiexec = BIN / "mpiexec"
    if not mpiexec.exists():
        pytest.skip("no mpiexec in the environment")
    atoms, contacts = scene["inputs"][kind]
    proc = subprocess.run([str(mpiexec), "-n", "2", str(BIN / "dem-strain"), "--quiet",
                           "analyze", "--atoms", atoms, "--contacts", contacts, "--json",
                           str(tmp_path / "out.json"), "--csv", str(tmp_path / "csv"),
                           "--backend", "mpi", "--chunk", "2"],
                          capture_output=True, text=True, env=_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr
    data, tables = _cli_outputs(tmp_path)
    assert data == cli_reference[0] and tables == cli_reference[1]
    par = json.loads((tmp_path / "out.json").read_text())["parallel"]
    assert (par["backend"], par["n_workers"], par["chunk_size"]) == ("mpi", 2, 2)


@pytest.mark.mpi
def test_mpiexec_bad_frame_exits_nonzero_naming_it(scene, tmp_path):
    pytest.importorskip("mpi4py")
    atoms, contacts = scene["inputs"]["plain"]
    text = Path(atoms).read_text()
    cut = tmp_path / "atoms.dump"
    cut.write_text(text[:text.rindex("ITEM: TIMESTEP") + 400])
    proc = subprocess.run([str(BIN / "mpiexec"), "-n", "2", str(BIN / "dem-strain"),
                           "analyze", "--atoms", str(cut), "--contacts", contacts, "--json",
                           str(tmp_path / "out.json"), "--backend", "mpi", "--chunk", "1"],
                          capture_output=True, text=True, env=_env(), timeout=300)
    assert proc.returncode != 0 and not (tmp_path / "out.json").exists()
    assert f"frame {N_FRAMES - 1}" in proc.stderr and "truncated" in proc.stderr


@pytest.fixture(scope="module")
def long_scene(tmp_path_factory):
    # long enough (about a second on 2 workers) that the stop lands mid-run on a loaded
    # machine too: the bar is redrawn at most every 0.1 s, so it lags the workers (with the
    # compiled kernel a 400-disk frame takes ~6 ms: 120 frames ended before SIGINT at load 3)
    n = 300
    atoms, contacts = _write(tmp_path_factory.mktemp("long"), _scene(n, n=400))["plain"]
    return n, atoms, contacts, analyze(atoms, contacts).as_dict()


@pytest.mark.parametrize("how", ["SIGTERM", "SIGINT to the process group"])
def test_signal_keeps_every_finished_frame(long_scene, tmp_path, how):
    """A run on a terminal (a pty: the bar shows) is stopped once the one bar across the
    workers shows a few frames done; the JSON then holds the frames up to the first
    unfinished one, each the serial frame."""
    import pty
    n, atoms, contacts, ref = long_scene
    import fcntl
    import struct
    import termios
    master, slave = pty.openpty()
    # a terminal of 24 x 100 (a fresh pty has no size, and the bar then prints nothing)
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    out = tmp_path / "out.json"
    proc = subprocess.Popen([str(BIN / "dem-strain"), "analyze", "--atoms", atoms,
                             "--contacts", contacts, "--json", str(out), "--workers", "2",
                             "--chunk", "1"], stdout=subprocess.PIPE, stderr=slave,
                            env=_env(), start_new_session=True)
    os.close(slave)
    seen, text = 0, b""
    deadline = time.monotonic() + 120
    while seen < 6 and time.monotonic() < deadline:
        try:
            text += os.read(master, 4096)
        except OSError:
            break
        found = re.findall(rb"(\d+)/%d" % n, text)
        seen = int(found[-1]) if found else 0
    assert 6 <= seen < n, text[-500:]
    if how == "SIGTERM":
        proc.send_signal(signal.SIGTERM)
    else:
        os.killpg(proc.pid, signal.SIGINT)  # as Ctrl-C on a terminal: every process
    rc = proc.wait(timeout=120)
    try:
        text += os.read(master, 1 << 16)
    except OSError:
        pass
    os.close(master)
    signame = "SIGTERM" if how == "SIGTERM" else "SIGINT"
    assert rc == 128 + getattr(signal, signame), text[-800:]
    data = json.loads(out.read_text())
    assert data["interrupted"] is True and data["signal"] == signame
    k = len(data["frames"])
    assert seen <= k < n  # the bar counts the frames finished in order
    assert data["frames"] == ref["frames"][:k]
    assert data["increments"] == ref["increments"][:k - 1]


def test_a_stopped_process_pool_lets_its_workers_end_their_chunks(long_scene, monkeypatch):
    # terminated at once, a worker could die while sending a result, and the part of a
    # message left in the pipe hung the executor's thread (and the interpreter's exit)
    import multiprocessing.process
    from concurrent.futures import wait
    from dem_strain.parallel import Settings, _ProcessPool, chunk_jobs
    terminated = []
    real_terminate = multiprocessing.process.BaseProcess.terminate
    monkeypatch.setattr(multiprocessing.process.BaseProcess, "terminate",
                        lambda self: terminated.append(self.pid) or real_terminate(self))
    n, atoms, contacts, _ = long_scene
    pool = _ProcessPool(2)
    jobs = list(chunk_jobs(make_plan(atoms, contacts), Settings(), 20))
    handles = [pool.submit(job) for job in jobs]
    wait(handles[:1])
    pool.stop()
    pool.close()
    assert all(h.done() for h in handles)
    results = [h.result() for h in handles if not h.cancelled()]
    # asked, they ended their chunks at a frame's end (the chunk ahead in the queue too)
    assert any(r.stopped for r in results), [(r.number, len(r.frames)) for r in results]
    assert len(results) < len(jobs)  # the others were never begun
    assert terminated == []  # and none was terminated
    # (their exit codes are not asked here: the executor's own thread joins them too, and
    # two threads reading a fork-server child's status race for it)


def test_a_signal_while_waiting_for_chunks_is_raised_outside_the_executor(long_scene):
    # raised inside concurrent.futures.wait, it once left the lock of the wait's event held:
    # the executor's thread blocked on it for ever when the next chunk finished
    from concurrent.futures import Future
    from dem_strain import interrupts
    from dem_strain.parallel import _ProcessPool
    import threading
    import traceback
    previous = interrupts.install()
    main_thread = threading.main_thread().ident
    timer = threading.Timer(0.3, signal.pthread_kill, (main_thread, signal.SIGTERM))
    try:
        never = Future()
        timer.start()
        with pytest.raises(interrupts.Interrupted) as caught:
            _ProcessPool.wait(object.__new__(_ProcessPool), [never])
    finally:
        timer.cancel()
        interrupts.restore(previous)
    files = [f.filename for f in traceback.extract_tb(caught.value.__traceback__)]
    assert files[-1].endswith("interrupts.py")
    assert not any("concurrent" in f or f.endswith("threading.py") for f in files), files
    setter = threading.Thread(target=never.set_result, args=(None,))
    setter.start()
    setter.join(5)  # what the executor's thread does when a chunk finishes: not blocked
    assert not setter.is_alive()


# --- common timesteps: dumps written at different intervals, or a run stopped between ------
@pytest.fixture(scope="module")
def uneven(scene, tmp_path_factory):
    snaps = scene["snaps"]
    # atoms lack frame 5; contacts lack 2, 7 and the last (a run stopped before writing it)
    no_atoms, no_contacts = {5}, {2, 7, len(snaps) - 1}
    atoms = [s for k, s in enumerate(snaps) if k not in no_atoms]
    contacts = [s for k, s in enumerate(snaps) if k not in no_contacts]
    common = [s for k, s in enumerate(snaps) if k not in no_atoms | no_contacts]
    root = tmp_path_factory.mktemp("uneven")
    inputs = _write(root / "uneven", atoms, contacts)
    common_plain = _write(root / "common", common)["plain"]
    ref = analyze(*common_plain)
    return {"inputs": inputs, "ref_json": json.dumps(ref.as_dict()), "n": len(common),
            "common": common_plain}


@pytest.mark.parametrize("kind", ["plain", "gzip", "per-frame"])
@pytest.mark.parametrize("backend, chunk", [("serial", None), ("multiprocessing", 1),
                                            ("multiprocessing", 2)])
def test_common_timesteps_analyse_the_frames_both_dumps_hold(uneven, kind, backend, chunk):
    import warnings
    from dem_strain.errors import DemStrainWarning
    atoms, contacts = uneven["inputs"][kind]
    with pytest.raises(InputError, match="timestep 200 is in .*atoms.* but not in .*contacts"):
        analyze(atoms, contacts, backend=backend, n_workers=2, chunk_size=chunk)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = analyze(atoms, contacts, backend=backend, n_workers=2, chunk_size=chunk,
                         timesteps="common")
    assert len(result.frames) == uneven["n"] == 5
    assert json.dumps(result.as_dict()) == uneven["ref_json"]  # bit for bit
    said = [str(w.message) for w in caught if issubclass(w.category, DemStrainWarning)]
    assert len(said) == 1 and "timestep 200: not in" in said[0], said  # once, the first


def test_common_timesteps_warn_once_with_workers_too(uneven, tmp_path):
    atoms, contacts = uneven["inputs"]["plain"]
    proc = subprocess.run([str(BIN / "dem-strain"), "--quiet", "analyze", "--atoms", atoms,
                           "--contacts", contacts, "--common-timesteps", "--workers", "2",
                           "--chunk", "1", "--json", str(tmp_path / "o.json")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    warned = [ln for ln in proc.stderr.splitlines() if "skipped, as is every timestep" in ln]
    assert len(warned) == 1 and "timestep 200: not in" in warned[0], proc.stderr


def test_common_timesteps_from_the_cli(uneven, tmp_path, capsys):
    atoms, contacts = uneven["inputs"]["plain"]
    out = tmp_path / "o.json"
    assert main(["--quiet", "analyze", "--atoms", atoms, "--contacts", contacts,
                 "--json", str(out)]) == 2
    assert "but not in" in capsys.readouterr().err and not out.exists()
    assert main(["--quiet", "analyze", "--atoms", atoms, "--contacts", contacts,
                 "--common-timesteps", "--json", str(out)]) == 0
    record = json.loads(out.read_text())
    reference = json.loads(uneven["ref_json"])
    assert {k: record[k] for k in reference} == reference
    with pytest.raises(InputError, match="timesteps must be one of paired, common"):
        analyze(atoms, contacts, timesteps="some")


@pytest.mark.parametrize("timesteps", ["paired", "common"])
def test_per_frame_files_have_their_header_read_once(uneven, monkeypatch, timesteps):
    from dem_strain.readers import sources
    atoms, contacts = uneven["inputs"]["per-frame"]
    read = []
    real = sources.first_timestep
    monkeypatch.setattr(sources, "first_timestep", lambda p: read.append(p) or real(p))
    if timesteps == "paired":
        with pytest.raises(InputError, match="but not in"):
            make_plan(atoms, contacts)
    else:
        plan = make_plan(atoms, contacts, timesteps)
        assert plan.n_frames == uneven["n"]
    assert sorted(read) == sorted(set(read)) and len(read) == len(
        sources.expand_sources(atoms)) + len(sources.expand_sources(contacts))


def test_compare_takes_common_timesteps_too(uneven, tmp_path, capsys):
    # the refusal names --common-timesteps: compare must take it as analyze does
    atoms, contacts = uneven["inputs"]["plain"]
    out, ref_out = tmp_path / "c.json", tmp_path / "ref.json"
    args = ["--quiet", "compare", "--atoms", atoms, "--contacts", contacts,
            "--methods", "kruyt-rothenburg,bagi", "--json", str(out)]
    assert main(args) == 2
    assert "--common-timesteps" in capsys.readouterr().err and not out.exists()
    assert main(args + ["--common-timesteps"]) == 0
    assert "timestep 200: not in" in capsys.readouterr().err
    assert main(["--quiet", "compare", "--atoms", uneven["common"][0], "--contacts",
                 uneven["common"][1], "--methods", "kruyt-rothenburg,bagi",
                 "--json", str(ref_out)]) == 0
    got, want = json.loads(out.read_text()), json.loads(ref_out.read_text())
    assert got["n_increments"] == want["n_increments"] == uneven["n"] - 1
    assert got["reference"] == want["reference"]
    for name in ("kruyt-rothenburg", "bagi"):
        g, w = got["methods"][name], want["methods"][name]
        assert [i["displacement_gradient"] for i in g["increments"]] \
            == [i["displacement_gradient"] for i in w["increments"]]
        assert g["max_error"] == w["max_error"] and g["max_error"] < 1e-10


def test_common_timesteps_on_dask_skip_the_same_frames(uneven, dask_client):
    atoms, contacts = uneven["inputs"]["plain"]
    result = analyze(atoms, contacts, backend="dask", client=dask_client, chunk_size=2,
                     timesteps="common")
    assert json.dumps(result.as_dict()) == uneven["ref_json"]


@pytest.mark.mpi
def test_common_timesteps_under_mpiexec_skip_the_same_frames(uneven, tmp_path):
    pytest.importorskip("mpi4py")
    mpiexec = BIN / "mpiexec"
    if not mpiexec.exists():
        pytest.skip("no mpiexec in the environment")
    atoms, contacts = uneven["inputs"]["plain"]
    proc = subprocess.run([str(mpiexec), "-n", "2", str(BIN / "dem-strain"), "--quiet",
                           "analyze", "--atoms", atoms, "--contacts", contacts,
                           "--common-timesteps", "--backend", "mpi", "--chunk", "1",
                           "--json", str(tmp_path / "out.json")],
                          capture_output=True, text=True, env=_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr
    record = json.loads((tmp_path / "out.json").read_text())
    reference = json.loads(uneven["ref_json"])
    assert {k: record[k] for k in reference} == reference
