"""prepare.in at a box larger than the default: the compression's boundary-speed cap.

With only a strain-rate cap (max/rate) the periodic boundary moves at maxrate*L, which grows
with L ~ sqrt(N); every disk crossing it under ``remap v`` is kicked by that speed. At 10^4
disks that heated the loose packing so much that the pressure controller held P on
collisions and left an unjammed box (P ~ 1e-4 after relaxation). The deck caps the boundary
speed at ``vmax`` (rate cap min(maxrate, vmax/L)) and runs the capped compression for
correspondingly more steps; below N ~ 1100 the cap does not bind and nothing changes.
"""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.lammps

from conftest import skip_module_without_lammps  # noqa: E402

skip_module_without_lammps()

from scipy.spatial import cKDTree  # noqa: E402

from dem_strain.protocols import LammpsRun, deck_path  # noqa: E402

INSERT_STEPS = 2000      # stage 1 of the deck (overlap removal), fixed in the deck
DT = 2.0e-4              # deck default time step
MAXRATE, VMAX = 0.1, 4.0  # deck defaults


def _box(run: LammpsRun) -> tuple[float, float]:
    lo, hi = run.lmp.extract_box()[:2]
    return hi[0] - lo[0], hi[1] - lo[1]


def _equal(run: LammpsRun, name: str, expr: str) -> float:
    run.command(f"variable {name} equal {expr}")
    return float(run.variable(name))


def _contacts_per_disk(run: LammpsRun) -> tuple[float, float]:
    """(contacts per disk, contacts per non-rattler) from overlapping disks in the cell."""
    n = run.lmp.extract_global("nlocal")
    x = np.array(run.lmp.numpy.extract_atom("x")[:n, :2], dtype=float)
    r = np.array(run.lmp.numpy.extract_atom("radius")[:n], dtype=float)
    lo = np.array(run.lmp.extract_box()[0][:2])
    lx, ly = _box(run)
    x = np.mod(x - lo, [lx, ly])
    pairs = cKDTree(x, boxsize=[lx, ly]).query_pairs(2 * r.max(), output_type="ndarray")
    d = x[pairs[:, 0]] - x[pairs[:, 1]]
    d -= np.rint(d / [lx, ly]) * [lx, ly]
    touching = pairs[np.hypot(d[:, 0], d[:, 1]) < r[pairs[:, 0]] + r[pairs[:, 1]]]
    z = np.bincount(touching.ravel(), minlength=n)
    backbone = z >= 2
    return 2 * len(touching) / n, z[backbone].sum() / max(backbone.sum(), 1)


def _compress_only(tmp_path, n: int, compress_steps: int) -> tuple[float, float, int]:
    """Start box side, end box side and compression steps run, for a short compression."""
    with LammpsRun(deck_path("prepare"), {"N": n, "seed": 4711, "compress_steps": compress_steps,
                                          "relax_steps": 0, "out": tmp_path / "p"}) as run:
        l0 = float(run.variable("L"))
        lx, ly = _box(run)
        steps = run.timestep - INSERT_STEPS
    assert lx == pytest.approx(ly, rel=1e-12)                 # coupled xy
    return l0, lx, steps


def test_boundary_speed_is_capped_at_vmax_for_a_large_box(tmp_path):
    """N = 3000: maxrate*L = 6.6 > vmax. In the first steps P << target, so the controller
    runs at its cap; the box side then shrinks at vmax, not at maxrate*L (the old deck's
    6.6), and the deck runs compress_steps*maxrate*L/vmax steps."""
    l0, l1, steps = _compress_only(tmp_path, 3000, 1000)
    assert MAXRATE * l0 > 1.5 * VMAX                          # the cap binds at this size
    assert steps == int(np.ceil(1000 * MAXRATE * l0 / VMAX))
    speed = (l0 - l1) / (steps * DT)
    assert 0.95 * VMAX < speed <= VMAX * (1 + 1e-9)


def test_small_box_is_untouched_by_the_cap(tmp_path):
    """N = 150 (all the other tests' packings) and the default 1001: vmax/L > maxrate, so
    the compression runs exactly compress_steps at the plain maxrate."""
    l0, l1, steps = _compress_only(tmp_path, 150, 500)
    assert MAXRATE * l0 < VMAX
    assert steps == 500
    assert (l0 - l1) / (steps * DT) == pytest.approx(MAXRATE * l0, rel=0.02)


def test_large_box_ends_jammed_at_the_target_pressure(tmp_path):
    """N = 3000 with short steps: the final state is a jammed packing at P = 10 (pressure
    within 3 %, a contact network with > 3 contacts per non-rattler, and it stays put when
    run on without damping). The old deck fails this (25000 steps at maxrate*L = 6.6: caught
    mid-oscillation, relaxed to P ~ 8e-4, 0.2 contacts per disk); given the 41180 steps
    the capped deck runs here it passed too, so at this size the test pins the scaled step
    count as much as the cap."""
    target = 10.0
    with LammpsRun(deck_path("prepare"), {"N": 3000, "seed": 4711, "compress_steps": 25000,
                                          "relax_steps": 10000, "out": tmp_path / "p"}) as run:
        pxx = _equal(run, "tpxx", "c_press[1]")
        pyy = _equal(run, "tpyy", "c_press[2]")
        z, z_backbone = _contacts_per_disk(run)
        run.command("run 2000")                               # no damping, box fixed
        ke = _equal(run, "tke", "c_ke")
        pxx2 = _equal(run, "tpxx2", "c_press[1]")
    p = 0.5 * (pxx + pyy)
    assert p == pytest.approx(target, rel=0.03)
    assert abs(pxx - pyy) < 0.1 * target
    assert z > 2.7 and z_backbone > 3.0
    # static: the residual forces left by zeroing the velocities give KE ~ 3e-4 here, ~1e-5
    # of the elastic energy; the old deck at 25000 steps ended unjammed at P ~ 1e-3
    assert ke < 5e-3
    assert pxx2 == pytest.approx(pxx, rel=0.01)
