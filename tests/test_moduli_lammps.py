"""The LAMMPS moduli solver: facts about bond_style bpm/rotational in the 22 Jul 2025 wheel,
the deck, and agreement with the exact linear solver."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dem_strain.scenes import lattice
from dem_strain.moduli.assemblies import jammed_packing, make_assembly, write_data
from dem_strain.moduli.lammps_solver import run_deck, solve_lammps
from dem_strain.moduli.linear import BondNetwork, solve_linear
from dem_strain.moduli import theory
from dem_strain.protocols.decks import deck_path
from dem_strain.readers.datafile import read_data
from dem_strain.strain import Increment
from lammps_scene import BONDED_PAIR_BOX

lammps_env = pytest.importorskip("dem_strain.lammps_env")
try:
    lammps = lammps_env.import_lammps()
except Exception as exc:  # pragma: no cover - environment without the wheel
    pytest.skip(f"lammps not importable: {exc}", allow_module_level=True)

SQ3 = np.sqrt(3.0)


def _two_disks(displacement, kn=2.0, kt=0.7):
    """Two bonded disks 1.0 apart along x; move disk 2 by ``displacement``; forces on 2 and
    the tallied bond energy."""
    lmp = lammps.lammps(cmdargs=["-log", "none", "-screen", "none"])
    try:
        for c in [*BONDED_PAIR_BOX,
                  "create_atoms 1 single 0 0 0", "create_atoms 1 single 1.0 0 0",
                  "set group all diameter 1.0", "set group all density/disc 1.0",
                  "pair_style zero 1.0", "pair_coeff * *",
                  "bond_style bpm/rotational break no smooth no",
                  f"bond_coeff * {kn} {kt} 0 0 1e30 1e30 1e30 1e30 0 0 0 0",
                  "create_bonds single/bond 1 1 2", "fix 1 all nve", "fix 2 all enforce2d",
                  "thermo_style custom step ebond", "run 0", "group two id 2",
                  f"displace_atoms two move {displacement[0]!r} {displacement[1]!r} 0 "
                  "units box", "run 0"]:
            lmp.command(c)
        ids = np.array(lmp.numpy.extract_atom("id")[:2])
        f = np.array(lmp.numpy.extract_atom("f")[:2, :2])[np.argsort(ids)]
        return f[1], float(lmp.get_thermo("ebond"))
    finally:
        lmp.close()


def test_fact_bpm_rotational_kr_is_kn_and_ks_is_kt():
    f, e = _two_disks((1e-4, 0.0))
    np.testing.assert_allclose(f, [-2.0 * 1e-4, 0.0], atol=1e-15)   # Kr (r - r0)
    f, e = _two_disks((0.0, 1e-4))
    # Ks r gamma across the bond: = k_t * dl_t to first order; the normal part is second order
    assert f[1] == pytest.approx(-0.7 * 1e-4, rel=1e-6)
    assert abs(f[0]) < 1e-7
    # its energy is not tallied at all: minimize has nothing to minimise
    assert e == 0.0


def test_fact_bpm_rotational_shear_angle_is_quantised():
    # gamma = acos(r0 . r / |r0||r|): below ~sqrt(2 eps_mach) = 1.5e-8 rad the cosine rounds
    # to 1 and the tangential force is exactly zero; hence moduli strains of ~1e-3, not 1e-8
    f, _ = _two_disks((0.0, 3e-9))
    assert f[1] == 0.0
    # above it the angle carries a relative error ~ eps_mach / gamma^2: 4e-5 at 1e-6 rad
    f, _ = _two_disks((0.0, 1e-6))
    assert f[1] == pytest.approx(-0.7e-6, rel=1e-3)
    assert abs(f[1] / -0.7e-6 - 1) > 1e-6
    f, _ = _two_disks((0.0, 1e-3))
    # y force = Ks r gamma cos(gamma) + Kr (r - r0) sin(gamma), gamma = atan(1e-3)
    g, r = np.arctan(1e-3), np.sqrt(1 + 1e-6)
    assert f[1] == pytest.approx(-(0.7 * r * g * np.cos(g) + 2.0 * (r - 1) * np.sin(g)),
                                 rel=1e-9)


@pytest.mark.parametrize("mode", ["shear", "rotation"])
def test_fact_bpm_rotational_angle_error_is_within_acos_resolution(mode):
    # the force error of bpm/rotational's acos angles, on two disks 1.0573 apart along a
    # generic direction: disk 2 moved across the bond by d (shear angle gamma = d / |l|,
    # quaternions frozen), or disk 1 turned by d (relative rotation theta, shear force
    # Ks |l| theta / 2, its shear angle exactly 0). The error stays within
    # Ks |l| acos_resolution(angle) (theta: half of it, plus the whole at gamma = 0), the
    # slack the solver allows; and it is not a loose bound where it matters, near 0.
    from dem_strain.moduli.lammps_solver import acos_resolution
    ks, length, phi = 1.0, 1.0573, np.radians(123.4)
    n = np.array([np.cos(phi), np.sin(phi)])
    t = np.array([-n[1], n[0]])
    p1 = np.array([0.1234567, 0.3141592])
    p2 = p1 + length * n
    lmp = lammps.lammps(cmdargs=["-log", "none", "-screen", "none"])
    rng = np.random.default_rng(7)
    d = np.concatenate([rng.uniform(0, 3e-7, 120), rng.uniform(0, 3e-5, 30)])
    err = []
    try:
        for c in [*BONDED_PAIR_BOX,
                  f"create_atoms 1 single {float(p1[0])!r} {float(p1[1])!r} 0",
                  f"create_atoms 1 single {float(p2[0])!r} {float(p2[1])!r} 0",
                  "set group all diameter 1.0", "set group all density/disc 1.0",
                  "pair_style zero 1.0", "pair_coeff * *",
                  "bond_style bpm/rotational break no smooth no",
                  f"bond_coeff * 1.0 {ks} 0 0 1e30 1e30 1e30 1e30 0 0 0 0",
                  "create_bonds single/bond 1 1 2", "fix 1 all nve/bpm/sphere disc",
                  "fix 2 all enforce2d", "run 0"]:
            lmp.command(c)
        for di in d:
            if mode == "shear":
                q = p2 + di * t
                lmp.command(f"set atom 2 x {float(q[0])!r} y {float(q[1])!r}")
                exact = ks * length * np.arctan(di / length)
            else:
                lmp.command(f"set atom 1 quat 0 0 1 {float(np.degrees(di))!r}")
                exact = 0.5 * ks * length * di
            lmp.command("run 0")
            order = np.argsort(np.array(lmp.numpy.extract_atom("id")[:2]))
            f = np.array(lmp.numpy.extract_atom("f")[:2, :2])[order][1]
            err.append(abs(abs(f @ t) - exact))
    finally:
        lmp.close()
    err = np.array(err)
    if mode == "shear":
        allow = ks * length * acos_resolution(d)
    else:
        allow = ks * length * (acos_resolution(0.0) + 0.5 * acos_resolution(d))
    assert (err <= allow).all(), (err / allow).max()
    near0 = d < 1e-7
    assert (err / allow)[near0].max() > 0.1           # measured: 0.26 to 0.66
    assert err[near0].max() > 5e-9     # the floor: above the ftol 1e-9 of rtol 1e-6, e 1e-3


@pytest.fixture(scope="module")
def packing():
    return jammed_packing(120, phi=0.86, seed=21)


def test_remap_moves_bonds_affinely_zero_steps_gives_uniform_strain(packing, tmp_path):
    # with 0 relaxation steps the state is the affinely mapped one: history-free bonds see
    # exactly the uniform strain (27), so the moduli are the discrete affine ones (44)
    a = make_assembly(0, 5.0, packing=packing)
    path = write_data(tmp_path / "a.data", a, origin=(-2.0, 1.5))
    r = solve_lammps(path, 1.0, 0.5, steps=0, workdir=tmp_path, keep_files=True)
    assert r.status == "not-converged"
    aff = theory.affine_moduli(BondNetwork.from_snapshot(read_data(path).snapshot()).network,
                               1.0, 0.5)
    # the stress is LAMMPS's bond virial in the current cell: at +e alone it is off by
    # O(e) = 1e-3 (bulk: exactly 1/(1+e)); the central difference leaves O(e^2) = 1e-6
    assert r.extra["central_difference"]
    assert r.K == pytest.approx(aff["K"], rel=3e-6)
    assert r.G == pytest.approx(aff["G"], rel=3e-6)
    assert abs(r.K / aff["K"] - 1) > 1e-9       # it is LAMMPS's virial, not (44) again
    # the numpy cross-check (linearised law at LAMMPS's positions) is exactly (44)
    assert r.extra["moduli_numpy"]["bulk"] == pytest.approx(aff["K"], rel=1e-9)
    assert r.extra["moduli_numpy"]["shear"] == pytest.approx(aff["G"], rel=1e-9)
    # and LAMMPS's write_data output is read back by our reader: the cell grew by 1 + e
    ref = read_data(path)
    out = read_data(tmp_path / "relaxed_bulk.data")
    e = r.extra["eps"]
    np.testing.assert_allclose(out.cell.matrix, ref.cell.matrix * (1 + e), rtol=1e-12)
    assert len(out.bonds) == len(ref.bonds) and out.atom_style == "bpm/sphere"
    # positions: the affine map about the box centre (change_box scale), re-wrapped
    centre = ref.cell.origin + 0.5 * ref.cell.matrix.sum(axis=1)
    want = centre + (1 + e) * (ref.positions - centre)
    got = out.positions[np.argsort(out.ids)][np.argsort(np.argsort(ref.ids))]
    d = got - want
    frac = d @ np.linalg.inv(out.cell.matrix).T
    d = (frac - np.rint(frac)) @ out.cell.matrix.T
    assert np.abs(d).max() < 1e-12


def _bpm_virial(ref, cur, kn, kt):
    """sum f (x) r / S of bond_style bpm/rotational with frozen rotations, in numpy from its
    source formula (not linearised): Kr (|r| - |r0|) along r plus Ks |r| gamma across it,
    gamma the signed angle from r0 to r; tension positive."""
    bn = BondNetwork.from_snapshot(ref.snapshot())
    inc = Increment(bn.network).compute(cur.snapshot())
    r = bn.l + inc.relative_displacements
    ang = np.arctan2(bn.l[:, 0] * r[:, 1] - bn.l[:, 1] * r[:, 0], (bn.l * r).sum(axis=1))
    rl = np.linalg.norm(r, axis=1)
    rhat = r / rl[:, None]
    that = np.column_stack([-rhat[:, 1], rhat[:, 0]])
    f = (kn * (rl - np.linalg.norm(bn.l, axis=1)))[:, None] * rhat \
        + (kt * rl * ang)[:, None] * that
    area = abs(np.linalg.det(cur.cell.matrix))
    return np.einsum("ci,cj->ij", f, r) / area


@pytest.mark.parametrize("load", ["bulk", "shear"])
def test_fact_the_bond_virial_is_the_bpm_force_of_every_bond(packing, tmp_path, load):
    # the LAMMPS solver's stress is -P of compute pressure NULL virial: bpm/rotational
    # tallies its full bond force (ev_tally_xyz); checked against the source formula
    a = make_assembly(0, 5.0, packing=packing)
    path = write_data(tmp_path / "a.data", a, origin=(-2.0, 1.5), tilt=0.7)
    run = run_deck(path, 1.0, 0.4, load, 2e-3, 1e-12, 0, 0.05, 0.1,
                   str(tmp_path / "zero"))
    want = _bpm_virial(read_data(path), read_data(run["data"]), 1.0, 0.4)
    # atol: the acos floor of the shear angle (1.5e-8 rad, fact above) where the angle is
    # ~0 (bulk load): Ks |r| 1.5e-8 per bond, ~1e-9 in the stress
    # LAMMPS keeps six virial components: its xy is sum r_x f_y, our sigma_yx (sigma_ij =
    # f_i l_j); non-rotating disks are not torque-balanced, so sigma_xy differs. K (33) and
    # G (34) use the diagonal only.
    got = run["stress"]
    np.testing.assert_allclose([got[0, 0], got[1, 1], got[1, 0]],
                               [want[0, 0], want[1, 1], want[1, 0]], rtol=1e-8, atol=2e-9)
    assert np.abs(want).max() > 1e-4


# one network here: the study test below covers gamma 4.5, 5.5 at lambda 0.1, 0.5
@pytest.mark.parametrize("gamma,lam,seed", [(4.4, 0.2, 2)])
def test_lammps_agrees_with_linear_on_disordered_networks(gamma, lam, seed, tmp_path):
    a = make_assembly(150, gamma, seed=seed)
    path = write_data(tmp_path / "a.data", a, tilt=1.5, origin=(3.0, -4.0))  # triclinic
    lin = solve_linear(read_data(path).snapshot(), 1.0, lam)
    lmp = solve_lammps(path, 1.0, lam)
    assert lin.status == "ok" and lmp.status == "ok"
    assert lmp.K == pytest.approx(lin.K, rel=1e-2)
    assert lmp.G == pytest.approx(lin.G, rel=1e-2)
    # central differences of LAMMPS's virial: O(e^2) nonlinearity, residual rtol 1e-4
    assert abs(lmp.K / lin.K - 1) < 5e-4 and abs(lmp.G / lin.G - 1) < 5e-4
    assert max(lmp.extra["fmax_lammps"].values()) < lmp.extra["ftol"]
    assert all(s > 0 for s in lmp.extra["steps"].values())


def test_a_floppy_network_is_a_mechanism_for_lammps_too(tmp_path):
    # gamma < 4 and k_t = 0: the linear moduli vanish, but the relaxation leaves the floppy
    # modes unrelaxed and its K, G (1.4e-3, 3.6e-4) were above the mechanism threshold
    path = write_data(tmp_path / "a.data", make_assembly(80, 3.8, seed=3))
    lin = solve_linear(read_data(path).snapshot(), 1.0, 0.0)
    assert lin.status == "mechanism" and lin.floppy_modes > 0
    lmp = solve_lammps(path, 1.0, 0.0)
    assert lmp.floppy_modes == lin.floppy_modes
    assert lmp.status == "mechanism" and lmp.extra["linear_status"] == "mechanism"


def test_lammps_triangular_lattice(tmp_path):
    s = lattice("triangular", 8, 8, spacing=1.0, origin=(1.0, 2.0))
    r = solve_lammps(s, 1.0, 0.4, workdir=tmp_path)
    assert r.status == "ok"
    assert r.K == pytest.approx(SQ3 / 2, rel=2e-3)
    assert r.G == pytest.approx(SQ3 / 4 * 1.4, rel=2e-3)


def test_budget_exhausted_is_not_converged(packing, tmp_path):
    a = make_assembly(0, 4.6, packing=packing)
    path = write_data(tmp_path / "a.data", a)
    r = solve_lammps(path, 1.0, 0.3, steps=20)
    assert r.status == "not-converged"
    assert np.isfinite(r.K)


def test_deck_runs_with_plain_lmp(packing, tmp_path):
    a = make_assembly(0, 5.0, packing=packing)
    path = write_data(tmp_path / "a.data", a)
    lmp = Path(sys.executable).with_name("lmp")
    if not lmp.exists():
        pytest.skip("no lmp executable next to the interpreter")
    out = subprocess.run([str(lmp), "-in", str(deck_path("moduli")), "-var", "data", str(path),
                          "-var", "eps", "1e-3", "-var", "ftol", "1e-7", "-var", "load", "shear",
                          "-var", "out", str(tmp_path / "plain"), "-log", "none"],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert "RELAXED load=shear" in out.stdout
    d = read_data(tmp_path / "plain.data")
    assert d.n_atoms == a.n_particles


def test_cli_lammps_solver_matches_linear(packing, tmp_path):
    import json

    from dem_strain.cli import main
    a = make_assembly(0, 4.8, packing=packing)
    path = write_data(tmp_path / "a.data", a, rattlers=2, origin=(10.0, 10.0))
    for solver in ("linear", "lammps"):
        assert main(["--quiet", "moduli", "--data", str(path), "--kn", "3", "--kt", "1.2",
                     "--solver", solver, "--json", str(tmp_path / f"{solver}.json")]) == 0
    lin = json.loads((tmp_path / "linear.json").read_text())
    lmp = json.loads((tmp_path / "lammps.json").read_text())
    assert lmp["status"] == "ok" and lmp["n_rattlers"] == 2
    assert lmp["K"] == pytest.approx(lin["K"], rel=1e-2)
    assert lmp["G"] == pytest.approx(lin["G"], rel=1e-2)
    assert set(lmp["steps"]) == {"bulk", "shear"}


def test_small_study_lammps_and_linear_agree_as_the_readme_says(tmp_path):
    # the study's "two solvers" claim, regenerated small: where both are ok, LAMMPS (its
    # own bond virial, central differences) and the exact linear solve agree within 0.3 %
    from dem_strain.moduli.study import sweep
    df = sweep(100, (4.5, 5.5), (0.1, 0.5), 1, (0.1, 0.5), 40000, True, tmp_path, quiet=True)
    lin = df[df.solver == "linear"].set_index(["gamma_target", "lambda"])
    lmp = df[df.solver == "lammps"].set_index(["gamma_target", "lambda"])
    assert len(lmp) == 4 and (lmp.status == "ok").all() and (lin.status == "ok").all()
    for col in ("K", "G"):
        rel = (lmp[col] / lin.loc[lmp.index, col] - 1).abs()
        assert (rel < 3e-3).all(), rel
