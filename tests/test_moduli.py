"""Elastic moduli of bonded non-rotating disks: theory (39)-(55), assemblies, linear solver."""

from __future__ import annotations

import numpy as np
import pytest

from dem_strain.errors import InputError, NetworkError
from dem_strain.lattices import lattice, random_periodic_network
from dem_strain.moduli import theory
from dem_strain.moduli.assemblies import (jammed_packing, make_assembly, write_data,
                                          write_snapshot_data)
from dem_strain.moduli.linear import BondNetwork, count_floppy_modes, solve_linear
from dem_strain.network import ContactNetwork
from dem_strain.readers.datafile import read_data
from dem_strain.tensors import identity_residual

SQ3 = np.sqrt(3.0)


@pytest.fixture(scope="module")
def packing():
    return jammed_packing(160, phi=0.86, seed=11)


# ---- theory -----------------------------------------------------------------------------

def test_closed_forms_at_the_end_members():
    # (54), (55) at gamma = 6 are the idealised uniform strain values (46), (47) there,
    # at gamma = 4 the idealised uniform stress values (50), (51)
    for lam in (0.0, 0.3, 1.0):
        p6 = theory.predictions(None, 6.0, 2.0, 2.0 * lam)
        p4 = theory.predictions(None, 4.0, 2.0, 2.0 * lam)
        assert p6["heuristic"]["idealised"]["K"] == pytest.approx(SQ3)
        assert p6["uniform_strain"]["idealised"]["K"] == pytest.approx(SQ3)
        assert p6["uniform_strain"]["idealised"]["G"] == pytest.approx(SQ3 * (1 + lam) / 2)
        assert p4["heuristic"]["idealised"]["K"] == pytest.approx(1.0)
        assert p4["uniform_stress"]["idealised"]["K"] == pytest.approx(1.0)
        assert p4["heuristic"]["idealised"]["G"] == pytest.approx(2 * lam / (1 + lam))
    assert theory.packing_density(6) == pytest.approx(np.pi / (2 * SQ3))   # hexagonal
    assert theory.packing_density(4) == pytest.approx(np.pi / 4)           # square
    assert theory.h0_over_l0(4) == pytest.approx(1.0)
    with pytest.raises(InputError):
        theory.shear_uniform_strain(1, 1, -1.0, 0.1)
    with pytest.raises(InputError):
        theory.packing_density(2.0)


@pytest.mark.parametrize("kind,gamma", [("triangular", 6), ("square", 4), ("honeycomb", 3)])
def test_measured_geometry_of_regular_lattices_is_the_idealised_one(kind, gamma):
    net = ContactNetwork().compute(lattice(kind, 6, 6))
    geo = theory.measured_geometry(net)
    assert geo.gamma == pytest.approx(gamma)
    assert geo.identity_39 == pytest.approx(2.0, rel=1e-12)          # (39), exact here
    assert geo.ratio_42 == pytest.approx(theory.h0_over_l0(gamma), rel=1e-12)   # (42)


def test_identity_39_approximately_on_random_assemblies(packing):
    for g in (6.0, 5.0, 4.2):
        net = ContactNetwork().compute(make_assembly(0, g, packing=packing).snapshot())
        geo = theory.measured_geometry(net)
        assert identity_residual(net) < 1e-12                         # (25) exact
        assert geo.identity_39 == pytest.approx(2.0, rel=0.1)         # (39) approximate
        assert geo.gamma == pytest.approx(g, abs=0.02)


# ---- assemblies -------------------------------------------------------------------------

def test_assemblies_reach_gamma_stay_isotropic_and_round_trip(packing, tmp_path):
    assert packing.residual_force < 1e-6
    gc, rattlers = packing.contact_coordination()
    assert 3.9 < gc < 5.5                       # jammed: about isostatic + a bit
    for g in (6.0, 5.0, 4.0, 3.5):
        a = make_assembly(0, g, packing=packing)
        assert a.gamma == pytest.approx(g, abs=2 / a.n_particles)
        deg = np.bincount(np.concatenate([a.p, a.q]), minlength=a.n_particles)
        assert deg.min() >= (3 if g >= 4 else 2)
        assert a.anisotropy() < 0.1
    a = make_assembly(0, 4.5, packing=packing)
    path = write_data(tmp_path / "a.data", a, origin=(-7.5, 3.25), rattlers=5)
    d = read_data(path)
    assert d.atom_style == "bpm/sphere" and len(d.bonds) == a.n_bonds
    s = d.snapshot()
    np.testing.assert_allclose(np.sort(np.linalg.norm(s.branch_vectors(), axis=1)),
                               np.sort(np.linalg.norm(a.branch_vectors(), axis=1)), rtol=1e-12)
    with pytest.raises(NetworkError):
        make_assembly(0, 2.5, packing=packing, min_degree=3)
    with pytest.raises(InputError):
        make_assembly(100, 6.5)


# ---- linear solver ----------------------------------------------------------------------

@pytest.mark.parametrize("kt", [0.0, 0.3, 1.0])
@pytest.mark.parametrize("origin", [(0.0, 0.0), (-3.5, 12.0)])
def test_triangular_lattice_exact(kt, origin):
    # a triclinic cell (the triangular lattice's own cell has xy = ny/2), any origin
    s = lattice("triangular", 8, 8, spacing=1.3, origin=origin)
    assert s.cell.xy != 0
    r = solve_linear(s, 2.0, kt)
    assert r.status == "ok" and r.floppy_modes == 0
    assert r.K == pytest.approx(SQ3 / 2 * 2.0, rel=1e-10, abs=0)
    assert r.G == pytest.approx(SQ3 / 4 * (2.0 + kt), rel=1e-10, abs=0)
    assert r.G_35 == pytest.approx(SQ3 / 4 * (2.0 + kt), rel=1e-10, abs=0)


def test_square_lattice_without_tangential_stiffness_is_a_mechanism_in_shear():
    s = lattice("square", 6, 6)
    r = solve_linear(s, 1.0, 0.0)
    assert r.status == "mechanism"
    assert abs(r.G_35) < 1e-12                   # eps_12: bonds only turn
    assert r.floppy_modes == 10                  # 6 row + 6 column sliding modes - 2
    assert r.K == pytest.approx(0.5, rel=1e-10)  # bulk is fine: k_n / 2
    ok = solve_linear(s, 1.0, 0.2)
    assert ok.status == "ok" and ok.floppy_modes == 0
    assert ok.G_35 == pytest.approx(0.1, rel=1e-10)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("lam", [0.0, 0.5, 1.0])
def test_bounds_on_random_networks(seed, lam):
    s = random_periodic_network(150, seed=seed)
    bn = BondNetwork.from_snapshot(s)
    r = solve_linear(s, 1.0, lam, network=bn)
    aff = theory.affine_moduli(bn.network, 1.0, lam)
    low = theory.uniform_stress_moduli(bn.network, 1.0, lam)
    assert r.status == "ok"
    for key, mine in (("K", r.K), ("G", r.G), ("G_35", r.G_35)):
        assert low[key] <= mine * (1 + 1e-9)
        assert mine <= aff[key] * (1 + 1e-9)


@pytest.mark.parametrize("gamma", [6.0, 5.0, 4.3])
def test_isotropic_formulas_approximate_the_discrete_bounds_on_assemblies(packing, gamma):
    a = make_assembly(0, gamma, packing=packing)
    bn = BondNetwork.from_snapshot(a.snapshot())
    geo = theory.measured_geometry(bn.network)
    r = solve_linear(a.snapshot(), 1.0, 0.5, network=bn)
    aff = theory.affine_moduli(bn.network, 1.0, 0.5)
    low = theory.uniform_stress_moduli(bn.network, 1.0, 0.5)
    # (46), (47) with the measured m_s, l0: within a few % of the discrete affine moduli
    assert theory.bulk_uniform_strain(geo.m_s, geo.l0, 1.0) == pytest.approx(aff["K"], rel=0.05)
    assert theory.shear_uniform_strain(geo.m_s, geo.l0, 1.0, 0.5) == pytest.approx(
        aff["G"], rel=0.06)
    # (50), (51) against the discrete uniform-stress moduli: reported, looser
    assert theory.bulk_uniform_stress(geo.m_s, geo.h0, 1.0) == pytest.approx(low["K"], rel=0.2)
    assert low["K"] <= r.K <= aff["K"] and low["G"] <= r.G <= aff["G"]


def test_lambda_zero_below_four_is_a_mechanism_and_floppy_modes_are_counted(packing):
    a = make_assembly(0, 3.6, packing=packing)
    r = solve_linear(a.snapshot(), 1.0, 0.0)
    assert r.status == "mechanism"
    # Maxwell count: 2N dof - 2 translations - M bonds <= floppy modes
    assert r.floppy_modes >= 2 * r.extra["network_particles"] - 2 - r.extra["network_bonds"]
    rig = solve_linear(a.snapshot(), 1.0, 0.5)
    assert rig.status == "ok" and rig.floppy_modes == 0


def test_local_floppy_mode_keeps_the_moduli():
    # a triangular lattice plus one extra disk held by two collinear bonds (lambda = 0):
    # one local floppy mode, moduli unchanged
    s = lattice("triangular", 6, 6)
    from dem_strain.snapshot import Contacts, Snapshot
    i1, i2 = 1, 2                      # neighbours along x
    mid = 0.5 * (s.positions[0] + s.positions[1])
    ids = np.append(s.ids, 999)
    pos = np.vstack([s.positions, mid])
    c = s.contacts
    l1 = s.positions[0] - mid
    l2 = s.positions[1] - mid
    # disk 999 replaces the 1-2 bond by a collinear pair of bonds
    keep = ~(((c.id1 == 1) & (c.id2 == 2)) | ((c.id1 == 2) & (c.id2 == 1)))
    contacts = Contacts(np.append(c.id1[keep], [999, 999]), np.append(c.id2[keep], [i1, i2]),
                        np.zeros((int(keep.sum()) + 2, 2)),
                        np.vstack([c.branch[keep], -l1, -l2]))
    s3 = Snapshot(cell=s.cell, ids=ids, positions=pos, contacts=contacts).validated()
    r = solve_linear(s3, 1.0, 0.0)
    assert r.floppy_modes == 1
    assert r.status == "ok"
    assert 0 < r.K < SQ3 / 2 and 0 < r.G < SQ3 / 4


def test_rattlers_in_the_data_file_change_nothing(packing, tmp_path):
    a = make_assembly(0, 4.8, packing=packing)
    p0 = write_data(tmp_path / "plain.data", a)
    p1 = write_data(tmp_path / "ratt.data", a, rattlers=7, origin=(5.0, -2.0))
    r0 = solve_linear(read_data(p0).snapshot(), 1.0, 0.4)
    r1 = solve_linear(read_data(p1).snapshot(), 1.0, 0.4)
    assert r1.n_rattlers == r0.n_rattlers + 7
    assert r1.K == pytest.approx(r0.K, rel=1e-10)
    assert r1.G == pytest.approx(r0.G, rel=1e-10)
    assert r1.floppy_modes == r0.floppy_modes


def test_sheared_cell_data_file_loads(packing, tmp_path):
    a = make_assembly(0, 5.0, packing=packing)
    path = write_snapshot_data(tmp_path / "t.data", a.snapshot(), tilt=2.0)
    s = read_data(path).snapshot()
    assert s.cell.xy == pytest.approx(2.0)
    assert solve_linear(s, 1.0, 0.5).status == "ok"


def test_floppy_count_of_the_honeycomb_lattice():
    s = lattice("honeycomb", 4, 4)
    bn = BondNetwork.from_snapshot(s)
    f = count_floppy_modes(bn.stiffness_matrix(1.0, 0.0))
    # honeycomb: 2 sites / cell, 3 bonds / cell: 4 dof - 3 = 1 floppy mode per cell (+ states
    # of self-stress on the torus): at least 16 - 2
    assert f >= 14
    assert count_floppy_modes(bn.stiffness_matrix(1.0, 0.1)) == 0
