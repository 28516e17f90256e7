"""Every script in examples/ runs, as a user would run it (subprocess, small sizes)."""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from lammps_scene import COLUMNS, make_scene, read_virial

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, f"{args} failed:\n{proc.stdout}\n{proc.stderr}"
    return proc


def test_examples_folder_holds_the_three_scripts():
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == [
        "analyse_your_dump.py", "drive_lammps.py", "test_reference_checks.py"]


@pytest.mark.lammps
def test_a_analyse_your_own_dump(tmp_path):
    scene = make_scene(tmp_path / "scene", n=10, steps=300, every=100)
    proc = _run(str(EXAMPLES / "analyse_your_dump.py"), str(scene / "atoms.dump"),
                str(scene / "contacts.dump"), COLUMNS, str(tmp_path))
    assert "total deformation gradient" in proc.stdout
    # the printed component that compares with LAMMPS's pxy is s_yx (pxy = -s_yx), and says so
    lines = proc.stdout.splitlines()
    head = next(i for i, ln in enumerate(lines) if ln.split()[:2] == ["timestep", "coordination"])
    assert "compare with s_xx, s_yy, s_yx" in lines[head - 2]
    frames = pd.read_csv(io.StringIO("\n".join(lines[head:lines.index("", head)])), sep=r"\s+")
    virial = read_virial(scene / "virial.txt")
    for _, row in frames.iterrows():
        pxx, pyy, pxy = virial[int(row["timestep"])]
        assert row["s_yx"] == pytest.approx(-pxy, rel=1e-5)   # printed to 6 digits
        assert row["s_xx"] == pytest.approx(-pxx, rel=1e-5)
    assert (frames["s_xy"] - frames["s_yx"]).abs().max() > 1e-3 * frames["s_yx"].abs().max()
    table = pd.read_csv(tmp_path / "contacts.csv")
    for col in ("from", "to", "id1", "id2", "lx", "ly", "hx", "hy", "fx", "fy", "dlx", "dly",
                "nax", "nay"):
        assert col in table.columns
    assert sorted(set(table["from"])) == [0, 100, 200]


@pytest.mark.lammps
def test_b_drive_lammps_in_situ():
    proc = _run(str(EXAMPLES / "drive_lammps.py"), "--particles", "150", "--steps", "1000",
                "--every", "500", timeout=300)  # ~3 s alone; a loaded machine is slower
    assert proc.stdout.count("dtheta_yy") == 2
    assert "total F (composed exactly)" in proc.stdout


def test_c_reference_checks_in_your_own_tests():
    proc = _run("-m", "pytest", "-q", "-p", "no:cacheprovider",
                str(EXAMPLES / "test_reference_checks.py"))
    assert "4 passed" in proc.stdout


@pytest.mark.parametrize("value, ok", [("1e-9", True), ("1e-1O", False), ("-1", False)])
def test_the_plugin_reads_its_ini_tolerance_or_names_it(tmp_path, value, ok):
    (tmp_path / "pytest.ini").write_text(f"[pytest]\ndem_strain_rtol = {value}\n")
    (tmp_path / "test_mine.py").write_text(
        "def test_rtol(dem_strain_rtol):\n    assert dem_strain_rtol == 1e-9\n")
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           str(tmp_path)], capture_output=True, text=True, cwd=tmp_path,
                          timeout=120)
    if ok:
        assert proc.returncode == 0 and "1 passed" in proc.stdout, proc.stdout
    else:
        assert proc.returncode != 0
        assert f"ini option dem_strain_rtol = '{value}': not a positive number" in (
            proc.stdout + proc.stderr), proc.stdout + proc.stderr


# ---------------------------------------------------------------------------------------
# the reference checks of example (c) themselves
# ---------------------------------------------------------------------------------------

def test_reference_checks_pass_on_exact_data_and_fail_with_a_clear_message():
    import numpy as np

    from dem_strain import ContactNetwork, Increment
    from dem_strain.scenes import random_periodic_network, walled_lattice
    from dem_strain.testing import (assert_identity, assert_strain_matches_cell,
                                    assert_stress_matches_virial, assert_tensor_close,
                                    deformed)
    from dem_strain.trajectory import Trajectory
    s0 = random_periodic_network(80, seed=4)
    # small fluctuations: deformed() keeps the contacts, which must stay planar
    s1 = deformed(s0, [[0.01, 0.03], [0.0, -0.02]], 0.01)
    s2 = deformed(s1, [[0.01, 0.03], [0.0, -0.02]], 0.01)
    result = Trajectory().compute([s0, s1, s2]).result
    assert_strain_matches_cell(result)
    assert_strain_matches_cell(result.increments[0])
    net = ContactNetwork().compute(s0)
    assert_identity(net)
    inc = Increment(net).compute(s1)
    assert_strain_matches_cell(inc)
    # deformed() is exact: the increment is the requested gradient
    assert_tensor_close(inc.displacement_gradient, [[0.01, 0.03], [0.0, -0.02]], atol=1e-14)
    # walls: (19) = (15) under the documented wall kinematics
    w = walled_lattice(5)
    assert_strain_matches_cell(Increment(ContactNetwork().compute(w)).compute(w))
    with pytest.raises(AssertionError, match=r"increment: displacement gradient \(19\) vs "
                       r"boundary \(15\): differs by"):
        bad = Increment(net).compute(s1)
        bad._theta = bad.displacement_gradient + np.eye(2) * 1e-6
        assert_strain_matches_cell(bad)
    with pytest.raises(AssertionError, match="no increments"):
        assert_strain_matches_cell(Trajectory().compute([s0]).result)
    with pytest.raises(TypeError):
        assert_strain_matches_cell(net)
    with pytest.raises(AssertionError, match="NaN|differs"):
        assert_tensor_close([[np.nan, 0], [0, 0]], np.zeros((2, 2)))


def test_stress_check_reads_lammps_pressure_in_every_form():
    import numpy as np

    from dem_strain.scenes import random_periodic_network
    from dem_strain.snapshot import Contacts
    from dem_strain.stress import stress_internal
    from dem_strain.testing import assert_stress_matches_virial
    from dataclasses import replace
    s = random_periodic_network(60, seed=1)
    rng = np.random.default_rng(0)
    c = s.contacts
    s = replace(s, contacts=Contacts(c.id1, c.id2, rng.normal(size=(len(c), 2)), c.branch),
                _cache={}).validated()
    sig = np.asarray(stress_internal(s))
    pxx, pyy, pxy = -sig[0, 0], -sig[1, 1], -sig[1, 0]   # LAMMPS: one-sided, compression +
    assert_stress_matches_virial(s, (pxx, pyy, pxy))
    assert_stress_matches_virial(s, (pxx, pyy, 0.0, pxy, 0.0, 0.0))

    class Frame:  # what LammpsRun hands a callback
        snapshot, pressure = s, np.array([pxx, pyy, pxy])
    assert_stress_matches_virial(Frame())
    with pytest.raises(AssertionError, match="LAMMPS virial"):
        assert_stress_matches_virial(s, (pxx, pyy, pxy + 1.0))
    with pytest.raises(TypeError, match="lammps_pressure"):
        assert_stress_matches_virial(s)
