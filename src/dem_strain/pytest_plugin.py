"""pytest plugin of dem-strain: fixtures for reference checks in your own test suite.

Installed with the package (entry point ``pytest11``), so the fixtures are there in any
project whose environment has dem-strain; no conftest needed:

* ``dem_strain_rtol``: the relative tolerance of the exact identities (ini option
  ``dem_strain_rtol``, default :data:`dem_strain.testing.RTOL`);
* ``dem_strain_network``: a factory ``(n=100, seed=0) -> Snapshot`` of random periodic
  Delaunay networks (planar on the torus, zero forces);
* ``dem_strain_dumps``: LAMMPS dumps of a known deformation written to ``tmp_path``
  (``.atoms``, ``.contacts``, ``.gradient`` per increment, ``.snapshots``);
* ``dem_strain_prepared``: a session-wide 150-disk frictional packing from the shipped
  ``prepare.in`` deck (the ``.restart`` path); skips when LAMMPS cannot start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest


def pytest_addoption(parser) -> None:
    parser.addini("dem_strain_rtol", "relative tolerance of dem-strain's exact identities",
                  default=None)


def pytest_configure(config) -> None:
    config.addinivalue_line("markers", "lammps: drives a real LAMMPS run through the Python "
                            "module")


@pytest.fixture
def dem_strain_rtol(request) -> float:
    """Relative tolerance for :mod:`dem_strain.testing` checks."""
    from .testing import RTOL
    value = request.config.getini("dem_strain_rtol")
    if value in (None, ""):
        return RTOL
    try:
        rtol = float(value)
    except ValueError:
        rtol = math.nan
    if not (math.isfinite(rtol) and rtol > 0):
        raise pytest.UsageError(f"ini option dem_strain_rtol = {value!r}: not a positive "
                                f"number (e.g. dem_strain_rtol = 1e-10)")
    return rtol


@pytest.fixture
def dem_strain_network():
    """Factory of random periodic networks: ``dem_strain_network(n=100, seed=0)``."""
    from .scenes import random_periodic_network

    def make(n: int = 100, seed: int = 0):
        return random_periodic_network(n, seed=seed)
    return make


@dataclass(frozen=True)
class Dumps:
    """LAMMPS dumps of a known deformation (see the ``dem_strain_dumps`` fixture)."""

    atoms: Path
    contacts: Path
    gradient: np.ndarray      # displacement gradient of every increment
    snapshots: list


@pytest.fixture
def dem_strain_dumps(tmp_path) -> Dumps:
    """Four frames of a 120-disk periodic network sheared and compressed by a known
    gradient per increment, with random non-affine motion, as dump custom + dump local."""
    from .scenes import random_periodic_network
    from .testing import deformed, write_dumps
    gradient = np.array([[0.004, 0.01], [0.0, -0.006]])
    snaps = [random_periodic_network(120, seed=7)]
    for k in range(3):
        snaps.append(deformed(snaps[-1], gradient, 0.01, seed=k, timestep=100 * (k + 1)))
    atoms, contacts = write_dumps(tmp_path / "dem_strain_dumps", snaps)
    return Dumps(atoms, contacts, gradient, snaps)


@pytest.fixture(scope="session")
def dem_strain_prepared(tmp_path_factory) -> Path:
    """Restart file of a 150-disk frictional packing made by the shipped prepare.in deck."""
    from .errors import DemStrainError
    try:
        from .protocols import LammpsRun, deck_path
        out = tmp_path_factory.mktemp("dem_strain_prepared") / "prepared"
        with LammpsRun(deck_path("prepare"), {"N": 150, "seed": 12345,
                                              "compress_steps": 15000, "relax_steps": 5000,
                                              "out": out}):
            pass
    except (DemStrainError, ImportError, OSError) as exc:
        pytest.skip(f"LAMMPS is not usable here: {exc}")
    return Path(f"{out}.restart")


__all__ = ["pytest_addoption", "pytest_configure", "dem_strain_rtol", "dem_strain_network",
           "Dumps", "dem_strain_dumps", "dem_strain_prepared"]
