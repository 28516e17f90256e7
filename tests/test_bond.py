"""dem-strain bond without LAMMPS: the data file keeps every bond's image, and bonds whose
image a data file cannot fix are refused (the LAMMPS runs: test_dropin.py)."""

from __future__ import annotations

import numpy as np
import pytest

from dem_strain.errors import InputError
from dem_strain.moduli.bonding import bonded_snapshot, cell_heights, write_bonded_data
from dem_strain.readers import read_data
from dem_strain.scenes import deformed, lattice, random_periodic_network, random_planar_network


def _with_radii(snap, radius=0.3):
    from dataclasses import replace
    return replace(snap, radii=np.full(snap.n_particles, radius), _cache={}).validated()


def test_data_file_keeps_the_cell_and_every_bond_image_of_a_sheared_cell(tmp_path):
    snap = deformed(_with_radii(random_periodic_network(60, seed=5)),
                    [[0.0, 0.3], [0.0, 0.0]], 0.01, seed=2)  # tilted cell, image flags
    bonded, counts = bonded_snapshot(snap)
    assert counts == {"contacts": snap.n_contacts, "gap_pairs": 0, "bonds": snap.n_contacts}
    path = write_bonded_data(tmp_path / "b.data", bonded)
    back = read_data(path)
    np.testing.assert_array_equal(back.cell.matrix, snap.cell.matrix)
    np.testing.assert_array_equal(back.positions, snap.positions)
    np.testing.assert_array_equal(back.image, snap.image)
    s = back.snapshot()
    np.testing.assert_array_equal(s.contacts.id1, snap.contacts.id1)
    # the bond vectors the reader finds (nearest image) are the contacts' own, exactly
    np.testing.assert_array_equal(s.branch_vectors(), snap.branch_vectors())


def test_gap_bonds_every_pair_within_the_gap_once():
    snap = _with_radii(random_periodic_network(50, seed=8), radius=0.45)
    bonded, counts = bonded_snapshot(snap, gap=0.3)
    x, r, L = snap.positions, snap.radii, snap.cell.lx
    d = x[None] - x[:, None]
    d -= L * np.rint(d / L)
    g = np.hypot(d[..., 0], d[..., 1]) - r[None] - r[:, None]
    within = {(i, j) for i, j in zip(*np.nonzero(np.triu(g <= 0.3, 1)))}
    ids = {int(k): i for i, k in enumerate(snap.ids)}
    contacts = {tuple(sorted((ids[a], ids[b]))) for a, b in zip(snap.contacts.id1,
                                                                 snap.contacts.id2)}
    assert counts["bonds"] == len(within | contacts)
    assert counts["gap_pairs"] == len(within - contacts) > 0


def test_bonds_a_data_file_cannot_fix_are_refused():
    small = _with_radii(lattice("square", 2, 2, spacing=1.0), radius=0.5)
    assert min(cell_heights(small.cell)) == 2.0  # bonds of length 1 = half the height
    with pytest.raises(InputError, match="half the cell's smallest height"):
        bonded_snapshot(small)
    with pytest.raises(InputError, match="periodic cells only"):
        bonded_snapshot(random_planar_network(20, seed=1))
    with pytest.raises(InputError, match="--gap must be"):
        bonded_snapshot(_with_radii(random_periodic_network(30, seed=1)), gap=-1.0)


@pytest.mark.parametrize("gap, crossing", [(0.01, False), (0.8, True)])
def test_bond_warns_when_the_gap_pairs_cross_the_contacts(tmp_path, capsys, gap, crossing):
    from dataclasses import replace
    from dem_strain.cli import main
    from dem_strain.snapshot import Contacts
    from dem_strain.testing import write_dumps
    # touching disks of a triangular lattice, 10 of the contacts left out of the dump: gap
    # 0.01 bonds them again (planar), gap 0.8 also the second neighbours across each rhombus
    full = _with_radii(lattice("triangular", 6, 6, spacing=1.0), radius=0.5)
    c, keep = full.contacts, slice(10, None)
    snap = replace(full, contacts=Contacts(c.id1[keep], c.id2[keep], c.force[keep],
                                           c.branch[keep]), _cache={}).validated()
    assert bonded_snapshot(snap, gap)[1]["gap_pairs"] >= 10  # the check is made
    atoms, contacts = write_dumps(tmp_path, [snap])
    out = tmp_path / "b.data"
    assert main(["--quiet", "bond", "--atoms", str(atoms), "--contacts", str(contacts),
                 "--gap", str(gap), "--out", str(out)]) == 0
    assert out.exists()  # a valid data file for LAMMPS either way
    err = capsys.readouterr().err
    assert ("is not planar (bonds cross), so dem-strain moduli will refuse it" in err) \
        == crossing, err
