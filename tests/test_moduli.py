"""Elastic moduli of bonded non-rotating disks: theory (39)-(55), assemblies, linear solver."""

from __future__ import annotations

import numpy as np
import pytest

from dem_strain.errors import InputError, NetworkError
from dem_strain.fabric import orientation_classes
from dem_strain.scenes import lattice, random_periodic_network
from dem_strain.moduli import theory
from dem_strain.moduli.assemblies import (jammed_packing, make_assembly, write_data,
                                          write_snapshot_data)
from dem_strain.moduli.linear import BondNetwork, count_floppy_modes, solve_linear
from dem_strain.network import ContactNetwork
from dem_strain.readers.datafile import read_data
from dem_strain.strain import identity_residual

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
    assert packing.residual_force < 1e-5
    gc, rattlers = packing.contact_coordination()
    assert 3.9 < gc < 5.5                       # jammed: about isostatic + a bit
    for g in (6.0, 5.0, 4.0, 3.5):
        a = make_assembly(0, g, packing=packing)
        assert a.gamma == pytest.approx(g, abs=2 / a.n_particles)
        deg = np.bincount(np.concatenate([a.p, a.q]), minlength=a.n_particles)
        assert deg.min() >= (3 if g >= 4 else 2)
        assert a.anisotropy() < 0.1
        # E(phi) of eq. (36): within sampling noise of 1 / (2 pi) in 8 classes
        e = orientation_classes(a.branch_vectors(), 8).distribution * 2 * np.pi
        assert np.abs(e - 1).max() < 0.35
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


# ---- an independent dense reference -----------------------------------------------------

def _dense_reference(snapshot, kn, kt):
    """K, G (34) by a plain dense implementation: periodic minimum-image bonds, 2x2 blocks
    assembled in a loop, least-squares solve, stress as sum f l / S (no package tensors)."""
    ids = snapshot.ids
    index = {int(i): k for k, i in enumerate(ids)}
    H = snapshot.cell.matrix
    Hinv = np.linalg.inv(H)
    x = snapshot.positions
    n = len(ids)
    bonds = []
    for a, b in zip(snapshot.contacts.id1, snapshot.contacts.id2):
        p, q = index[int(a)], index[int(b)]
        d = x[q] - x[p]
        d = d - H @ np.rint(Hinv @ d)
        bonds.append((p, q, d))
    A = np.zeros((2 * n, 2 * n))
    for p, q, l in bonds:
        nn = l / np.linalg.norm(l)
        tt = np.array([-nn[1], nn[0]])
        k = kn * np.outer(nn, nn) + kt * np.outer(tt, tt)
        for i, si in ((p, -1), (q, 1)):
            for j, sj in ((p, -1), (q, 1)):
                A[2 * i:2 * i + 2, 2 * j:2 * j + 2] += si * sj * k
    out = {}
    for name, E in (("K", np.eye(2)), ("G", np.diag([1.0, -1.0]))):
        b = np.zeros(2 * n)
        for p, q, l in bonds:
            nn = l / np.linalg.norm(l)
            tt = np.array([-nn[1], nn[0]])
            f = (kn * np.outer(nn, nn) + kt * np.outer(tt, tt)) @ (E @ l)
            b[2 * p:2 * p + 2] += f      # affine force on p from q
            b[2 * q:2 * q + 2] -= f
        v = np.linalg.lstsq(A, b, rcond=1e-12)[0]
        sig = np.zeros((2, 2))
        for p, q, l in bonds:
            nn = l / np.linalg.norm(l)
            tt = np.array([-nn[1], nn[0]])
            dl = E @ l + v[2 * q:2 * q + 2] - v[2 * p:2 * p + 2]
            f = (kn * np.outer(nn, nn) + kt * np.outer(tt, tt)) @ dl
            sig += np.outer(f, l)
        sig /= abs(np.linalg.det(H))
        out[name] = ((sig[0, 0] + sig[1, 1]) / 4.0 if name == "K"
                     else (sig[0, 0] - sig[1, 1]) / 4.0)
    return out


@pytest.mark.parametrize("gamma,lam", [(5.3, 0.5), (4.2, 0.1), (4.6, 0.0)])
def test_linear_matches_an_independent_dense_reference(gamma, lam, tmp_path):
    a = make_assembly(90, gamma, seed=int(gamma * 10))
    path = write_data(tmp_path / "a.data", a, origin=(2.0, -1.0), tilt=1.1)
    s = read_data(path).snapshot()
    ref = _dense_reference(s, 1.5, 1.5 * lam)
    r = solve_linear(s, 1.5, 1.5 * lam)
    assert r.status == "ok"
    assert r.K == pytest.approx(ref["K"], rel=1e-9)
    assert r.G == pytest.approx(ref["G"], rel=1e-9)


# ---- CLI --------------------------------------------------------------------------------

def test_cli_moduli_linear_and_theory(packing, tmp_path):
    import json

    from dem_strain.cli import main
    a = make_assembly(0, 4.7, packing=packing)
    path = write_data(tmp_path / "a.data", a, rattlers=3)
    for solver in ("linear", "theory"):
        out = tmp_path / f"{solver}.json"
        assert main(["--quiet", "moduli", "--data", str(path), "--kn", "2", "--kt", "0.6",
                     "--solver", solver, "--json", str(out)]) == 0
        d = json.loads(out.read_text())
        for key in ("K", "G", "gamma", "n_particles", "n_bonds", "n_rattlers",
                    "floppy_modes", "status", "theory", "wall_time_s"):
            assert key in d
        assert d["n_rattlers"] == 3 and d["n_particles"] == a.n_particles + 3
        assert d["n_bonds"] == a.n_bonds and d["status"] == "ok"
        for model in ("uniform_strain", "uniform_stress", "heuristic"):
            for geom in ("measured", "idealised"):
                assert set(d["theory"][model][geom]) == {"K", "G"}
        assert d["theory"]["geometry"]["m_s_l0_h0"] == pytest.approx(2.0, rel=0.1)
    lin = json.loads((tmp_path / "linear.json").read_text())
    th = json.loads((tmp_path / "theory.json").read_text())
    assert th["K"] == lin["theory"]["heuristic"]["measured"]["K"]
    assert lin["K"] == pytest.approx(solve_linear(read_data(path).snapshot(), 2, 0.6).K,
                                     rel=1e-12)
    # against the independent dense reference (rattlers included in its matrix)
    ref = _dense_reference(read_data(path).snapshot(), 2.0, 0.6)
    assert lin["K"] == pytest.approx(ref["K"], rel=1e-6)
    assert lin["G"] == pytest.approx(ref["G"], rel=1e-6)


def test_cli_moduli_bad_input_is_one_line(tmp_path, capsys):
    from dem_strain.cli import main
    a = make_assembly(60, 5.0, seed=3)
    path = write_data(tmp_path / "a.data", a)
    out = str(tmp_path / "o.json")
    assert main(["moduli", "--data", str(path), "--kn", "-1", "--kt", "0", "--json", out]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "k_n" in err
    assert main(["moduli", "--data", str(tmp_path / "nope.data"), "--kn", "1", "--kt", "0",
                 "--json", out]) == 2
    no_bonds = tmp_path / "nb.data"
    text = path.read_text() if hasattr(path, "read_text") else open(path).read()
    head, _ = text.split("\nBonds\n")
    no_bonds.write_text(head.replace(f"{a.n_bonds} bonds", "0 bonds"))
    assert main(["moduli", "--data", str(no_bonds), "--kn", "1", "--kt", "0",
                 "--json", out]) == 2
    assert "bond" in capsys.readouterr().err
    assert not (tmp_path / "o.json").exists()


def test_study_smoke_without_lammps(tmp_path):
    import json

    import pandas as pd
    from dem_strain.cli import main
    out = tmp_path / "study"
    assert main(["--quiet", "study", "moduli", "--no-lammps", "--particles", "50", "--seeds",
                 "1", "--gammas", "4.5", "5.12", "--lambdas", "0", "0.5", "--packing-particles",
                 "60", "--out", str(out)]) == 0
    for f in ("sweep.csv", "packing_density.csv", "speed_accuracy.csv", "README.md",
              "fig3_packing_density.png", "fig4_bulk_lambda0.5.png", "fig6_shear_vs_lambda.png",
              "fig7_bulk_vs_gamma.png", "fig8_shear_vs_gamma.png", "fig_failure.png",
              "fig_speed_accuracy.png"):
        assert (out / f).is_file(), f
    text = (out / "README.md").read_text()
    assert "Bounds" in text and "N = 50," in text and "Packings of N = 60 disks" in text
    assert "--packing-particles 60" in json.loads((out / "study.json").read_text())["cmd"]
    assert set(pd.read_csv(out / "packing_density.csv").n) == {60}
    assert main(["--quiet", "study", "moduli", "--replot", "--out", str(out)]) == 0
    assert main(["--quiet", "study", "moduli", "--gammas", "7", "--out", str(out)]) == 2


# ---- issue 17, part A: claims under test -------------------------------------------------

def test_theory_solver_flags_the_heuristic_outside_its_range(packing, tmp_path):
    import json

    from dem_strain.cli import main
    from dem_strain.moduli.api import theory_status
    p = theory.predictions(None, 3.2, 1.0, 0.0)
    assert p["heuristic"]["idealised"]["G"] == pytest.approx(-0.173, abs=5e-4)
    assert not p["heuristic"]["in_range"]
    assert theory_status(3.2, 0.3, -0.173) == "out-of-range"
    assert theory.predictions(None, 4.0, 1.0, 0.0)["heuristic"]["in_range"]
    assert theory.predictions(None, 6.0, 1.0, 0.0)["heuristic"]["in_range"]
    for gamma, want in ((3.5, "out-of-range"), (4.7, "ok")):
        path = write_data(tmp_path / f"a{gamma}.data", make_assembly(0, gamma, packing=packing))
        out = tmp_path / f"t{gamma}.json"
        assert main(["--quiet", "moduli", "--data", str(path), "--kn", "1", "--kt", "0",
                     "--solver", "theory", "--json", str(out)]) == 0
        d = json.loads(out.read_text())
        assert d["status"] == want
        assert d["theory"]["heuristic"]["in_range"] == (want == "ok")


@pytest.mark.parametrize("lam", [0.5, 0.2])
def test_honeycomb_uniform_stress_is_exact(lam):
    # gamma = 3: the forces f = sigma h (28) are the exact solution, so G = (51), K = (50)
    r = solve_linear(lattice("honeycomb", 4, 4), 1.0, lam)
    assert r.status == "ok"
    assert r.G == pytest.approx(1 / (2 * SQ3) * 2 * lam / (1 + lam), rel=1e-10)
    assert r.K == pytest.approx(1 / (2 * SQ3), rel=1e-10)
    if lam == 0.5:
        assert r.G == pytest.approx(0.19245009, rel=1e-7)


def test_orientation_integrals_45_49_give_the_closed_forms():
    for lam in (0.1, 0.5, 1.0):
        m_s, l0, h0, kn = 0.8, 1.1, 1.3, 2.0
        a = theory.stiffness_tensor_45(m_s, l0, kn, kn * lam)
        b = theory.compliance_tensor_49(m_s, h0, kn, kn * lam)
        ma, mb = theory.moduli_of_stiffness(a), theory.moduli_of_compliance(b)
        assert ma["K"] == pytest.approx(theory.bulk_uniform_strain(m_s, l0, kn), rel=1e-12)
        assert ma["G"] == pytest.approx(theory.shear_uniform_strain(m_s, l0, kn, kn * lam),
                                        rel=1e-12)
        assert ma["G_35"] == pytest.approx(ma["G"], rel=1e-12)          # isotropic (36)
        assert mb["K"] == pytest.approx(theory.bulk_uniform_stress(m_s, h0, kn), rel=1e-12)
        assert mb["G"] == pytest.approx(theory.shear_uniform_stress(m_s, h0, kn, kn * lam),
                                        rel=1e-12)
        assert mb["G_35"] == pytest.approx(mb["G"], rel=1e-12)
        # major symmetry of the uniform-strain stiffness, (45)
        np.testing.assert_allclose(a, a.transpose(2, 3, 0, 1), atol=1e-14)
    # a fourth-harmonic E(phi) (square symmetry) splits (34) from (35): no closed forms
    e = lambda phi: (1 + 0.5 * np.cos(4 * phi)) / (2 * np.pi)  # noqa: E731
    m = theory.moduli_of_stiffness(theory.stiffness_tensor_45(1, 1, 1, 0.5, e))
    assert abs(m["G_35"] / m["G"] - 1) > 1e-3
    with pytest.raises(InputError):
        theory.compliance_tensor_49(1, 1, 1, 0.0)


def test_identity_26_continuous_form_is_exact(packing):
    net = ContactNetwork().compute(make_assembly(0, 4.8, packing=packing).snapshot())
    for n_classes in (1, 8, 36, 101):
        np.testing.assert_allclose(theory.identity_26(net, n_classes), np.eye(2), atol=1e-12)


def test_small_study_bears_out_the_claims():
    # the study's README claims, regenerated small: the discrete uniform-strain and
    # uniform-stress moduli bracket the exact ones at every rigid point; the isotropic
    # closed forms (50), (51) with the measured geometry are NOT lower bounds (they exceed
    # the exact moduli somewhere); heuristic G is negative somewhere below gamma = 4
    from dem_strain.moduli.study import sweep
    df = sweep(100, (3.5, 4.25, 5.0, 5.75), (0.1, 1.0), 1, (), 0, False, None, quiet=True)
    ok = df[df.status == "ok"]
    assert len(ok) == len(df) == 8
    tol = 1e-9
    assert ((ok.K_ustress <= ok.K * (1 + tol)) & (ok.K <= ok.K_aff * (1 + tol))).all()
    assert ((ok.G_ustress <= ok.G * (1 + tol)) & (ok.G <= ok.G_aff * (1 + tol))).all()
    assert (ok.K_sig_meas > ok.K).any()
    # (50) ignores the tangential part of h and uses <|h|>^2 <= <|h|^2>
    assert (ok.K_sig_meas >= ok.K_ustress).all()
    # the sweep counts floppy modes once per network and k_t > 0 (the nullity of
    # C^T diag(k_n, k_t) C is that of C for every k_t > 0): the count at lambda 1 is its own
    snap = make_assembly(0, 3.5, packing=jammed_packing(100, phi=0.86, seed=0)).snapshot()
    row = df[(df.gamma_target == 3.5) & (df["lambda"] == 1.0)]
    assert row.floppy_modes.item() == solve_linear(snap, 1.0, 1.0).floppy_modes
