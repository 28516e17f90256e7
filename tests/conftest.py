"""Shared helpers for the tests: deformed copies of synthetic networks, and one small
LAMMPS-prepared assembly shared by the runner tests."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dem_strain.snapshot import Cell, Contacts, Snapshot

ROUND_OFF = 1e-12


def deform_periodic(snap: Snapshot, gradient, fluctuation: float, seed: int = 0,
                    image_flags: bool = True, timestep: int = 1) -> Snapshot:
    """Map a periodic snapshot's cell by I + gradient (upper triangular) and move every
    particle affinely plus a random fluctuation; re-wrap into the new cell with image flags."""
    rng = np.random.default_rng(seed)
    F = np.eye(2) + np.asarray(gradient, dtype=float)
    H1 = F @ snap.cell.matrix
    cell1 = Cell(origin=snap.cell.origin, matrix=H1, periodic=True)
    X0 = snap.unwrapped
    X1 = (X0 - snap.cell.origin) @ F.T + snap.cell.origin
    X1 = X1 + fluctuation * rng.standard_normal(X1.shape)
    frac = cell1.fractional(X1)
    img = np.floor(frac).astype(np.int64)
    wrapped = cell1.cartesian(frac - img)
    return Snapshot(cell=cell1, ids=snap.ids, positions=wrapped, contacts=Contacts.empty(),
                    radii=snap.radii, image=img if image_flags else None, timestep=timestep)


def with_zero_images(snap: Snapshot) -> Snapshot:
    return replace(snap, image=np.zeros((snap.n_particles, 2), np.int64), _cache={})


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


PREPARED_N = 150


def skip_module_without_lammps() -> None:
    """Call at the top of a LAMMPS test module: skip it whole when the wheel cannot load."""
    try:
        from dem_strain.lammps_env import import_lammps
        import_lammps()
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"LAMMPS unavailable: {exc}", allow_module_level=True)


@pytest.fixture(scope="session")
def prepared(tmp_path_factory) -> Path:
    """A small prepared assembly (restart + data) of PREPARED_N disks from prepare.in, made
    once per test session (LAMMPS is imported only by the tests that ask for it)."""
    from dem_strain.protocols import LammpsRun, deck_path
    d = tmp_path_factory.mktemp("prepared")
    out = d / "p"
    with LammpsRun(deck_path("prepare"), {"N": PREPARED_N, "seed": 12345,
                                          "compress_steps": 15000, "relax_steps": 5000,
                                          "out": out}) as run:
        assert run.lmp.get_natoms() == PREPARED_N
    assert (d / "p.restart").is_file() and (d / "p.data").is_file()
    return d / "p.restart"
