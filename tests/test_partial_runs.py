"""A run that fails mid-way keeps what it analysed; a frame where the method fails is recorded
and the run goes on; a previous run's results are never left beside a new run's dumps.

Real LAMMPS runs of the session's 150-disk packing (conftest ``prepared``), a few hundred
steps each.
"""

from __future__ import annotations

import json

import pytest

from conftest import skip_module_without_lammps
from dem_strain.cli import main
from dem_strain.errors import NetworkError

pytestmark = pytest.mark.lammps

skip_module_without_lammps()

from dem_strain.protocols import verify  # noqa: E402

STRAIN = ["--strain", "0.0002", "--analyze-every", "100"]  # 1000 steps, 11 frames


def strict_load(path):
    def refuse(name):
        raise AssertionError(f"non-standard JSON constant {name}")
    return json.loads(path.read_text(), parse_constant=refuse)


def _first_step(out) -> int:
    """The restart's step: the run's first frame."""
    return int((out / "verification.csv").read_text().splitlines()[1].split(",")[0])


@pytest.fixture
def fail_at(monkeypatch):
    """Make the network fail (as a network that stops percolating does) on chosen frames,
    counted from 0 in the order the analysis sees them."""
    from dem_strain.network import ContactNetwork
    real = ContactNetwork.compute
    seen = [0]

    def install(frames, error=NetworkError):
        def compute(self, snapshot, *a, **k):
            k_frame = seen[0]
            seen[0] += 1
            if k_frame in frames:
                raise error("a face wraps the cell: the network does not percolate "
                            "(simulated)")
            return real(self, snapshot, *a, **k)
        monkeypatch.setattr(ContactNetwork, "compute", compute)
    return install


def test_a_failing_frame_is_recorded_and_the_run_goes_on(prepared, tmp_path, fail_at, capsys):
    fail_at({4, 5})
    out = tmp_path / "run"
    assert main(["run", "shear", "--out", str(out), "--restart", str(prepared), *STRAIN]) == 0
    record = strict_load(out / "results.json")
    assert record["complete"] is True
    assert len(record["frames"]) == 9 and len(record["increments"]) == 8
    record = record["verification"]
    assert record["n_frames"] == 9 and record["n_failed_frames"] == 2
    t0 = _first_step(out)
    assert [f["timestep"] - t0 for f in record["failed_frames"]] == [400, 500]
    assert "does not percolate" in record["failed_frames"][0]["error"]
    # the increment across the failed frames (300 -> 600) is still exact: micro = cell
    assert record["max_increment_error"] <= 1e-10 and record["total_strain_error"] <= 1e-10
    assert f"2 of 11 frame(s) failed (first at step {t0 + 400}" in capsys.readouterr().out
    # the run's own results are complete (exit 0), but a verification with failed frames
    # covers only part of the run: it is not called PASS
    assert record["passed"] is False


def test_stop_on_failure_keeps_the_frames_before_it_with_the_error_and_step(
        prepared, tmp_path, fail_at, capsys):
    fail_at({4})
    out = tmp_path / "run"
    rc = main(["run", "shear", "--out", str(out), "--restart", str(prepared), *STRAIN,
               "--stop-on-failure", "--dump-every", "100"])
    assert rc == 2
    err = capsys.readouterr().err
    t0 = _first_step(out)
    assert f"timestep {t0 + 400}" in err and "does not percolate" in err
    record = strict_load(out / "results.json")
    assert record["complete"] is False and record["error_step"] == t0 + 400
    assert "does not percolate" in record["error"]
    assert len(record["frames"]) == 4          # steps 0, 100, 200, 300
    assert len(record["verification"]["frames"]) == 4
    for name in ("frames.csv", "verification.csv"):
        assert len((out / name).read_text().splitlines()) == 5


def test_any_analysis_error_mid_run_keeps_the_analysed_frames(prepared, tmp_path, monkeypatch):
    from dem_strain.errors import InputError
    from dem_strain import trajectory
    real = trajectory.stress_boundary
    calls = [0]

    def fails_on_the_sixth(snapshot, *area):
        calls[0] += 1
        if calls[0] == 6:
            raise InputError("something late went wrong (simulated)")
        return real(snapshot, *area)
    monkeypatch.setattr(trajectory, "stress_boundary", fails_on_the_sixth)
    out = tmp_path / "run"
    assert main(["--quiet", "run", "shear", "--out", str(out), "--restart", str(prepared),
                 *STRAIN]) == 2
    record = strict_load(out / "results.json")
    assert record["complete"] is False and len(record["frames"]) == 5
    assert "simulated" in record["error"] and record["error_step"] == _first_step(out) + 400


@pytest.mark.parametrize("worker", [False, True])
def test_a_blow_up_mid_run_keeps_the_analysed_frames(prepared, tmp_path, monkeypatch, worker):
    real = verify.run_protocol

    def hot(*a, **k):
        # a time step ten times the critical one: the packing blows up within the run
        return real(*a, **{**k, "variables": {"dt": 0.2}})
    monkeypatch.setattr(verify, "run_protocol", hot)  # the CLI imports it at call time
    out = tmp_path / "run"
    rc = main(["--quiet", "run", "shear", "--out", str(out), "--restart", str(prepared),
               "--strain", "0.001", "--analyze-every", "10"] + (["--worker"] if worker else []))
    assert rc == 2
    record = strict_load(out / "results.json")
    assert record["complete"] is False and "blew up" in record["error"]
    assert isinstance(record["error_step"], int) and record["error_step"] > 0
    assert len(record["frames"]) >= 1


def test_a_previous_runs_results_are_refused_or_overwritten(prepared, tmp_path, capsys):
    out = tmp_path / "run"
    cmd = ["run", "shear", "--out", str(out), "--restart", str(prepared), *STRAIN,
           "--dump-every", "500"]
    assert main(["--quiet", *cmd]) == 0
    first = (out / "results.json").read_text()
    assert main(cmd) == 2
    line = capsys.readouterr().err.strip()
    assert "holds a previous run's results" in line and "--overwrite" in line
    assert (out / "results.json").read_text() == first        # untouched
    assert main(["--quiet", *cmd, "--overwrite"]) == 0
    assert strict_load(out / "results.json")["complete"] is True


def test_a_run_that_fails_at_once_leaves_no_empty_out_folder(tmp_path, capsys):
    bad = tmp_path / "bad.restart"
    bad.write_text("not a restart file")
    out = tmp_path / "new" / "run"
    assert main(["run", "shear", "--out", str(out), "--restart", str(bad), *STRAIN]) == 2
    assert "Invalid LAMMPS restart file" in capsys.readouterr().err
    assert not out.exists()
    assert not (tmp_path / "new").exists()
