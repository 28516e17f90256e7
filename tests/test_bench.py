"""The benchmark machinery works (tiny sizes; nothing here is timed)."""

from __future__ import annotations

import json
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest

from dem_strain.bench import report, runner, scenes, tasks
from dem_strain.plots.bench import plot_benchmarks
from dem_strain.scenes import deformed, disordered_lattice
from dem_strain.cli import main
from dem_strain.network import ContactNetwork
from dem_strain.strain import Increment, identity_residual


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DEM_STRAIN_BENCH_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_disordered_lattice_is_a_valid_periodic_network():
    s = disordered_lattice(400, seed=3).validated()
    assert 350 < s.n_particles < 450
    net = ContactNetwork().compute(s)
    assert identity_residual(net) < 1e-12
    assert net.n_rattlers > 0  # 30 % of the bonds removed leaves some
    r = s.radii
    assert r.min() >= 0.4 and r.max() <= 0.6


def test_deformed_copy_gives_the_cell_increment_exactly():
    s = disordered_lattice(300).validated()
    grad = [[1e-3, 2e-4], [0.0, -1e-3]]
    cur = deformed(s, grad, 0.01, seed=1, image_flags=False).validated()
    inc = Increment(ContactNetwork().compute(s)).compute(cur)
    np.testing.assert_allclose(np.asarray(inc.displacement_gradient), grad, atol=1e-13)


def test_scene_cache_round_trip(cache):
    a = scenes.scene("lattice", 200)
    assert any(cache.glob("lattice-200-0.npz"))
    b = scenes.scene("lattice", 200)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.contacts.branch, b.contacts.branch)
    assert scenes.scene("delaunay", 100).n_particles == 100


def test_snapshot_and_reference_tasks_in_process():
    a = Namespace(kind="lattice", n=300, seed=0, frames=5)
    out = tasks.task_snapshot(a)
    assert out["increment_vs_cell"] < 1e-13 and out["identity_residual"] < 1e-12
    assert set(out["parts_s"]) == {"validate", "network", "stress+identity", "increment"}
    # the first frame apart, frames 1 and 3 from scratch, 2 and 4 reusing the previous
    # network (the next frame has the scene's contacts)
    assert out["frames"] == 5 and out["steady_frames"] == 2 and len(out["all_cpu_s"]) == 5
    assert out["first_frame"]["cpu_s"] == out["all_cpu_s"][0]
    cpu = out["all_cpu_s"]
    assert min(cpu[1], cpu[3]) <= out["cpu_s"] <= max(cpu[1], cpu[3])
    reuse = out["reuse"]
    assert reuse["frames"] == 2 and reuse["all_reused"]
    assert min(cpu[2], cpu[4]) <= reuse["cpu_s"] <= max(cpu[2], cpu[4])
    assert reuse["increment_vs_cell"] < 1e-13 and reuse["identity_residual"] < 1e-12
    assert out["half_edge_argsort_cpu_s"] >= 0.0
    ref = tasks.task_reference(a)
    assert ref["max_polygon_vector_difference"] < 1e-12


def test_child_reports_json_time_and_peak_memory():
    out = runner.task("make-scene", "--n", "100")
    assert out["n_particles"] > 50
    assert out["process_peak_mb"] > 10 and out["process_wall_s"] > 0
    if Path("/proc/stat").exists():  # the hypervisor's share of the run, both cores
        assert 0 <= out["process_steal_s"] <= 2 * out["process_wall_s"] + 0.05
    with pytest.raises(runner.ChildError):
        runner.child([runner.PY, "-c", "raise SystemExit(3)"])


def test_dump_pair_and_file_tasks(tmp_path):
    a1, c1 = runner.dump_pair(200, 1)
    p = tasks.task_pandas(Namespace(atoms=str(a1), contacts=str(c1)))
    assert p["rows"] > 3 * 150  # particles + contacts of the one frame
    atoms, contacts = runner.dump_pair(200, 3)
    f = tasks.task_analyze_frames(Namespace(atoms=str(atoms), contacts=str(contacts)))
    assert f["frames"] == 3
    np.testing.assert_allclose(f["F"], f["F_cell"], atol=1e-12)


def _fake_results():
    row = {"n_particles": 1000000, "n_contacts": 2000000, "cpu_s": 0.45, "wall_s": 0.5,
           "process_peak_mb": 900.0, "identity_residual": 1e-15, "increment_vs_cell": 1e-17,
           "parts_s": {"validate": 0.5, "network": 1.5, "stress+identity": 0.1,
                       "increment": 0.4},
           "reuse": {"cpu_s": 0.55, "wall_s": 0.56, "frames": 2, "all_reused": True,
                     "parts_cpu_s": {"validate": 0.1, "network": 0.3, "stress+identity": 0.1,
                                     "increment": 0.05}}}
    small = dict(row, n_particles=10000, cpu_s=0.02, wall_s=0.03, process_peak_mb=110.0)
    return {
        "machine": {"cpu": "X", "cores": 2, "ram_gb": 1.0, "platform": "p",
                    "versions": {k: "1" for k in ("python", "numpy", "scipy", "pandas",
                                                  "lammps", "mpi4py", "ovito", "networkx",
                                                  "shapely")},
                    "load_at_start": [1, 1, 1], "load_at_end": [1, 1, 1], "date_utc": "d"},
        "quick": False, "params": dict(runner.FULL), "bench_wall_s": 60.0,
        "scale": {"lattice": [small, row], "delaunay": [small],
                  "lattice_fit": {"exponent": 1.0, "prefactor": 2e-6, "from_n": 10000}},
        "files": {"n": 200000, "steady_runs": 10, "scenes": {kind: {
            "n_particles": 200000, "n_contacts": 400000,
            "files": {"atoms_mb": 14, "contacts_mb": 40},
            "analyze_process": {"process_wall_s": 0.5, "process_cpu_s": 0.45,
                                "process_sys_s": 0.05, "process_peak_mb": 300, "runs": 10,
                                "all_process_wall_s": [0.5] * 9 + [0.7],
                                "all_process_sys_s": [0.05] * 10,
                                "all_reported_to_host_mb": [0.0, 80.0] + [0.0] * 7 + [96.0]},
            "pandas_process": {"process_wall_s": 0.42, "process_cpu_s": 0.5,
                               "process_peak_mb": 200, "wall_s": 0.12, "import_s": 0.25},
            "api_process": {"process_wall_s": 0.5, "process_cpu_s": 0.45,
                            "process_peak_mb": 300, "wall_s": 0.3, "import_s": 0.15},
            "pandas_fastest_s": 0.4, "pandas_fastest_cpu_s": 0.48, "ratio_pandas": 1.25,
            "ratio_pandas_cpu": 0.94, "steady": 1.4, "steady_host": 1.35,
            "host_at_slowest": 1.3, "ovito_why": "not installed"}
            for kind in ("lattice", "delaunay")}},
        "ovito": {"available": False, "why": "not installed"},
        "reference": [{"n_particles": 100000, "n_contacts": 200000, "fast_s": 0.5,
                       "reference_s": 100.0, "speedup": 200.0, "runs": 1,
                       "max_polygon_vector_difference": 1e-14}],
        "streaming": [{"frames": 2, "peak_mb": 100, "wall_s": 1, "file_mb": 10},
                      {"frames": 8, "peak_mb": 101, "wall_s": 2, "file_mb": 40}],
    }


BIG = ("10^6 disks from memory, one core: CPU time per frame of a trajectory whose contacts "
       "changed since the frame before (the network from scratch) (median of frames 2 and 4 "
       "of 5)")


def test_report_marks_targets_and_writes_figures(tmp_path):
    r = _fake_results()
    targets = {t["target"]: t for t in report._targets(r)}
    assert targets[BIG]["met"] is True and targets[BIG]["limit"] == 0.5
    reuse = next(t for n, t in targets.items() if n.startswith("the same, the contacts of"))
    assert reuse["met"] is False and reuse["measured"] == 0.55  # each row its own verdict
    assert targets["fast / reference speed-up at 10^5"]["met"] is True
    steady = targets["steady: slowest / median of 10 `analyze` runs, delaunay"]
    assert steady["met"] is False
    # the host's own speed before each run, to read the spread against
    assert "slowest / median 1.35x, before the slowest run 1.30x its median" in steady["text"]
    # the VM's free page reporting, beside the slow runs
    assert ("over the runs 176 MB, in 2 of the 10 runs' windows; of the 1 runs slower than "
            "1.2x the median, 1 had a report in their window or the next run's, against 1 of "
            "the other 9 in their own") in steady["text"]
    name = ("`analyze` / fastest pandas parse `sep=' '` of both files, whole processes, "
            "200000 disks, lattice")
    assert targets[name]["met"] is True
    assert targets["`analyze` / OVITO, whole processes, lattice"]["met"] is None
    figs = plot_benchmarks(r, tmp_path / "bench")
    assert "scale.png" in figs and (tmp_path / "bench" / "scale.png").stat().st_size > 1000
    text = report.markdown(r, figs, "b.json")
    assert f"| {BIG} | 0.45 s" in text
    assert "analyze / pandas **1.25x**" in text and "files.png" in figs
    assert "not installed" in text and "Growth law" in text
    # the frames each median is of, as many as the task ran
    big = next(row for row in r["scale"]["lattice"] if row["n_particles"] == 1000000)
    big["frames"] = 9
    names = [t["target"] for t in report._targets(r)]
    assert BIG.replace("2 and 4 of 5", "2, 4, 6 and 8 of 9") in names
    assert any(n.endswith("median of frames 3, 5, 7 and 9)") for n in names)


def test_bench_cli_report_only(tmp_path, capsys):
    path = tmp_path / "docs" / "bench" / "b.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(_fake_results()))
    (path.parent / "notes.md").write_text("hand-written notes")
    assert main(["bench", "--report-only", "--json", str(path)]) == 0
    doc = (tmp_path / "docs" / "benchmarks.md").read_text()
    assert "hand-written notes" in doc and "# Benchmarks" in doc
    assert main(["bench", "--only", "nonsense", "--json", str(path)]) == 2
