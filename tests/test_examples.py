"""Every script in examples/ runs, as a user would run it (subprocess, small sizes)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from lammps_scene import COLUMNS, make_scene

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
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
    table = pd.read_csv(tmp_path / "contacts.csv")
    for col in ("from", "to", "id1", "id2", "lx", "ly", "hx", "hy", "fx", "fy", "dlx", "dly",
                "nax", "nay"):
        assert col in table.columns
    assert sorted(set(table["from"])) == [0, 100, 200]


@pytest.mark.lammps
def test_b_drive_lammps_in_situ():
    proc = _run(str(EXAMPLES / "drive_lammps.py"), "--particles", "150", "--steps", "1000",
                "--every", "500", timeout=60)
    assert proc.stdout.count("dtheta_yy") == 2
    assert "total F (composed exactly)" in proc.stdout


def test_c_reference_checks_in_your_own_tests():
    proc = _run("-m", "pytest", "-q", "-p", "no:cacheprovider",
                str(EXAMPLES / "test_reference_checks.py"))
    assert "4 passed" in proc.stdout
