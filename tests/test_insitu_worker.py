"""The runner's analysis worker (LammpsRun.run(..., worker=...)): the same frames and results
as the callback mode, errors found in the worker stop LAMMPS and come back; serial and MPI."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.lammps

from conftest import skip_module_without_lammps  # noqa: E402

skip_module_without_lammps()

from dem_strain.bench.insitu import summary  # noqa: E402
from dem_strain.errors import LammpsError  # noqa: E402
from conftest import PREPARED_N  # noqa: E402
from dem_strain.protocols import LammpsRun, deck_path  # noqa: E402
from dem_strain.protocols.insitu import InSituTrajectory  # noqa: E402
from dem_strain.protocols.worker import AnalysisWorker  # noqa: E402

N = PREPARED_N  # the shared `prepared` fixture (conftest.py)
SRC = Path(__file__).resolve().parents[1] / "src"


def _shear(prepared, **variables) -> LammpsRun:
    return LammpsRun(deck_path("shear"), {"restart": prepared, "steps": 0, "gammadot": 0.05,
                                          **variables})


def _same_frames(a, b) -> None:
    assert [f.timestep for f in a] == [f.timestep for f in b] and len(a) > 1
    for fa, fb in zip(a, b):
        sa, sb = fa.snapshot, fb.snapshot
        assert np.array_equal(sa.cell.matrix, sb.cell.matrix)
        for x, y in ((sa.ids, sb.ids), (sa.positions, sb.positions), (sa.radii, sb.radii),
                     (sa.image, sb.image), (sa.contacts.id1, sb.contacts.id1),
                     (sa.contacts.id2, sb.contacts.id2), (sa.contacts.force, sb.contacts.force),
                     (sa.contacts.branch, sb.contacts.branch), (fa.pressure, fb.pressure),
                     (fa.atom_types, fb.atom_types)):
            assert np.array_equal(x, y)
        assert fa.kinetic_energy == fb.kinetic_energy and fa.bounds == fb.bounds
        assert fa.natoms == fb.natoms


def test_worker_frames_results_and_dumps_equal_the_callback_mode(prepared, tmp_path):
    # the same run twice from the same restart: once in the callback, once in the worker
    with _shear(prepared) as lr:
        inline = lr.run(60, analyze_every=10, dump_every=20, dump_dir=tmp_path / "a")
    with _shear(prepared) as lr:
        worked = lr.run(60, analyze_every=10, dump_every=20, dump_dir=tmp_path / "b",
                        worker=True)
    _same_frames(inline, worked)
    for name in ("atoms.dump", "contacts.dump"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    # an analysis with state: run in the callback, and in a worker kept over two runs
    here = InSituTrajectory()
    with _shear(prepared) as lr:
        lr.run(40, analyze_every=10, callback=here)
        lr.run(20, analyze_every=10, callback=here)
    with _shear(prepared) as lr, AnalysisWorker(InSituTrajectory()) as wk:
        lr.run(40, analyze_every=10, worker=wk)
        lr.run(20, analyze_every=10, worker=wk)
        there = wk.finish()
    a, b = summary(here), summary(there)
    assert here.threads == there.threads == 1  # the default: the analysis in one thread
    assert a.pop("analysis_s") > 0 and b.pop("analysis_s") > 0
    assert a == b and a["frames"] == 5 + 3
    # worker=True: the callback comes back after the run
    with _shear(prepared) as lr:
        lr.run(40, analyze_every=10, callback=InSituTrajectory(), worker=True)
        back = summary(lr.worker_callback)
    back.pop("analysis_s")
    first = InSituTrajectory()
    with _shear(prepared) as lr:
        lr.run(40, analyze_every=10, callback=first)
    ref = summary(first)
    ref.pop("analysis_s")
    assert back == ref


def test_worker_blowup_stops_the_run_with_the_critical_time_step(prepared):
    # a time step far above the contact time: found in the worker, a frame or two late
    with _shear(prepared, dt=0.05) as lr:
        start = lr.timestep
        with pytest.raises(LammpsError, match=r"blew up.*critical time step 2/omega = "
                                              r"[0-9.e-]+.*use dt <= 0\.00[0-9]+"):
            lr.run(2000, analyze_every=10, worker=True)
        assert lr.timestep < start + 2000
    # an overlap limit every state breaks, from the first frame on
    with LammpsRun(deck_path("shear"), {"restart": prepared, "steps": 0},
                   max_overlap=1e-9) as lr:
        start = lr.timestep
        with pytest.raises(LammpsError, match="run blew up: overlap"):
            lr.run(1000, analyze_every=1, worker=True)
        assert lr.timestep < start + 50


class FailAfter:
    """A picklable callback that fails on its fourth frame."""

    def __init__(self):
        self.seen = 0

    def __call__(self, frame):
        self.seen += 1
        if self.seen == 4:
            raise ValueError(f"analysis failed at {frame.timestep}")


def test_failing_callback_in_the_worker_stops_the_run_and_is_reraised(prepared):
    with _shear(prepared) as lr:
        start = lr.timestep
        with pytest.raises(ValueError, match=rf"analysis failed at {start + 3}\b"):
            lr.run(1000, analyze_every=1, worker=True, callback=FailAfter())
        # seen a few frames late (those in flight), not at the end of the run
        assert lr.timestep < start + 50
        # the runner is usable afterwards, in either mode
        assert len(lr.run(5, analyze_every=5, worker=True)) == 2
        assert len(lr.run(5, analyze_every=5)) == 2


def test_an_unpicklable_callback_is_a_clear_error(prepared):
    with _shear(prepared) as lr:
        with pytest.raises(LammpsError, match="the worker's callback must be picklable "
                                              r"\(a module-level function.*not a lambda"):
            lr.run(10, analyze_every=5, worker=True, callback=lambda frame: None)
        assert len(lr.run(5, analyze_every=5)) == 2


MPI_SCRIPT = textwrap.dedent("""
    import sys
    import numpy as np
    from dem_strain.protocols import LammpsRun, deck_path

    class FailAfter:
        def __init__(self):
            self.seen = 0
        def __call__(self, frame):
            self.seen += 1
            if self.seen == 3:
                raise ValueError("worker analysis failed")

    def main(restart, out):
        run = LammpsRun(deck_path("shear"), {"restart": restart, "steps": 0, "gammadot": 0.05})
        size = 1 if run.comm is None else run.comm.Get_size()
        frames = run.run(30, analyze_every=10, worker=True)
        assert (len(frames) == 4) if run.rank == 0 else (frames == [])
        if run.rank == 0:
            s = [f.snapshot for f in frames]
            np.savez(out, size=size, steps=[x.timestep for x in s],
                     ids=np.concatenate([x.ids for x in s]),
                     x=np.concatenate([x.positions for x in s]),
                     id1=np.concatenate([x.contacts.id1 for x in s]),
                     force=np.concatenate([x.contacts.force for x in s]),
                     branch=np.concatenate([x.contacts.branch for x in s]),
                     pressure=np.array([f.pressure for f in frames]))
        # an error in rank 0's worker stops every rank, and every rank raises
        start = run.timestep
        try:
            run.run(500, analyze_every=1, worker=True, callback=FailAfter())
        except ValueError as exc:
            assert run.rank == 0 and "worker analysis failed" in str(exc)
        except Exception as exc:
            assert run.rank != 0 and "worker analysis failed" in str(exc), exc
        else:
            raise SystemExit("the failing worker did not stop the run")
        assert run.timestep < start + 100
        run.close()

    if __name__ == "__main__":
        main(sys.argv[1], sys.argv[2])
""")


@pytest.mark.mpi
def test_mpi_worker_mode_gathers_to_rank_0_and_matches_serial(prepared, tmp_path):
    mpiexec = Path(sys.executable).parent / "mpiexec"
    if not mpiexec.exists():
        pytest.skip(f"no mpiexec beside {sys.executable}")
    pytest.importorskip("mpi4py")
    script = tmp_path / "mpi_worker.py"
    script.write_text(MPI_SCRIPT)
    env = dict(os.environ, PYTHONPATH=f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    results = {}
    for n in (1, 2):
        out = tmp_path / f"w{n}.npz"
        cmd = [str(mpiexec), "-n", str(n), sys.executable, str(script), str(prepared), str(out)]
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=180)
        assert proc.returncode == 0, proc.stderr[-3000:]
        results[n] = np.load(out)
    a, b = results[1], results[2]
    assert int(b["size"]) == 2
    assert np.array_equal(a["steps"], b["steps"])
    assert np.array_equal(a["ids"], b["ids"]) and np.array_equal(a["id1"], b["id1"])
    # the first frame (before any step) is the same state: equal to round-off; later frames
    # drift at round-off (LAMMPS sums forces in another order on 2 ranks)
    scale = np.abs(a["force"]).max()
    assert np.abs(a["force"] - b["force"]).max() <= 1e-9 * scale
    assert np.abs(a["x"] - b["x"]).max() <= 1e-9
    assert np.abs(a["pressure"] - b["pressure"]).max() <= 1e-9 * np.abs(a["pressure"]).max()


def test_the_in_situ_bench_times_its_callback_and_runs_the_fixes_alone(prepared):
    from dem_strain.bench.insitu import run
    full = run(str(prepared), 20, 10)
    assert full["frames"] == 3 and full["callback_s"] > full["analysis_s"] > 0.0
    fixes = run(str(prepared), 20, 10, fixes_only=True)  # the fixes, an empty callback
    assert fixes["frames"] == 0 and fixes["callback_s"] == 0.0 and fixes["fixes_only"]
    assert fixes["natoms"] == full["natoms"]
    with pytest.raises(ValueError, match="fixes_only"):
        run(str(prepared), 20, 0, fixes_only=True)


def test_the_alternating_in_situ_bench_puts_each_callback_segment_between_bare_ones(prepared):
    from dem_strain.bench.insitu import alternate
    out = alternate(str(prepared), 20, 10, 2)
    assert len(out["bare_s"]) == 3 and len(out["callback_segment_s"]) == 2
    # each callback segment against the mean of its two neighbours
    b, c = out["bare_s"], out["callback_segment_s"]
    assert out["ratios"] == pytest.approx([c[0] / (0.5 * (b[0] + b[1])),
                                           c[1] / (0.5 * (b[1] + b[2]))], rel=1e-12)
    # a frame at each segment's start, every 10 steps and at its end; the analysis carries
    # on over the bare segment between them (one trajectory)
    assert out["frames_per_segment"] == 3 and out["frames"] == 6
    assert out["callback_s"] > out["analysis_s"] > 0.0


def test_the_alternating_bench_also_times_the_overlap_between_the_same_bare_segments(prepared):
    from dem_strain.bench.insitu import alternate
    out = alternate(str(prepared), 20, 10, 2, overlap_too=True)
    assert out["segment_kinds"] == ["callback", "overlap"] * 2
    assert len(out["bare_s"]) == 5 and len(out["callback_segment_s"]) == 2
    b, c, o = out["bare_s"], out["callback_segment_s"], out["overlap_segment_s"]
    assert out["ratios"] == pytest.approx([c[0] / (0.5 * (b[0] + b[1])),
                                           c[1] / (0.5 * (b[2] + b[3]))], rel=1e-12)
    assert out["overlap_ratios"] == pytest.approx([o[0] / (0.5 * (b[1] + b[2])),
                                                   o[1] / (0.5 * (b[3] + b[4]))], rel=1e-12)
    assert out["frames"] == 12 and out["callback_s"] > 0.0 and out["overlap_callback_s"] > 0.0


def test_the_alternating_bench_also_times_the_frames_alone_between_the_same_bare_segments(
        prepared):
    from dem_strain.bench.insitu import alternate
    out = alternate(str(prepared), 20, 10, 2, extract_too=True)
    assert out["segment_kinds"] == ["callback", "extract"] * 2
    b, e = out["bare_s"], out["extract_segment_s"]
    assert out["extract_ratios"] == pytest.approx([e[0] / (0.5 * (b[1] + b[2])),
                                                   e[1] / (0.5 * (b[3] + b[4]))], rel=1e-12)
    # the frames are made in the callback and go nowhere: the analysis saw only the others
    assert out["extract_callback_s"] > 0.0 and out["frames"] == 6


def test_the_alternating_bench_also_times_the_network_in_a_second_thread(prepared):
    from dem_strain.bench.insitu import alternate
    out = alternate(str(prepared), 20, 10, 2, two_threads_too=True)
    assert out["segment_kinds"] == ["callback", "two"] * 2
    b, s = out["bare_s"], out["two_segment_s"]
    assert out["two_ratios"] == pytest.approx([s[0] / (0.5 * (b[1] + b[2])),
                                               s[1] / (0.5 * (b[3] + b[4]))], rel=1e-12)
    # one trajectory through every analysed segment, whichever thread built its networks
    assert out["frames"] == 12 and out["two_callback_s"] > 0.0


def test_the_in_situ_analysis_with_the_network_in_a_second_thread_is_the_same(prepared):
    """InSituTrajectory(threads=2), and None where a core is spare, in a LAMMPS run: the
    results of the one-thread analysis, to the bit."""
    one, two, auto = InSituTrajectory(), InSituTrajectory(threads=2), InSituTrajectory(threads=None)
    for analysis in (one, two, auto):
        with _shear(prepared) as lr:
            lr.run(40, analyze_every=10, callback=analysis)
    from dem_strain.protocols.insitu import spare_core_threads
    assert auto.threads == spare_core_threads() and two.threads == 2
    assert one.result.as_dict() == two.result.as_dict() == auto.result.as_dict()
