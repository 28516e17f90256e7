"""Rotating bonded disks in LAMMPS: what bond_style bpm/rotational's law is once rotations
are integrated (two disks), and the LAMMPS solver against the exact linear solve."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import skip_module_without_lammps
from test_moduli_rotating import _network_file

skip_module_without_lammps()

from dem_strain.cli import main  # noqa: E402
from dem_strain.lammps_env import import_lammps  # noqa: E402
from lammps_scene import BONDED_PAIR_BOX


def _two_disks(shift_y, w1, w2, kn=2.0, ks=0.7, kb=0.0, d1=1.0, d2=0.6):
    """Disk 1 (diameter d1) at the origin, disk 2 (d2) at (1, 0), bonded; then disk 2 moved
    by (0, shift_y) and the disks turned by w1, w2 (rad, counter-clockwise, through their
    quaternions). Returns the force on 2 and the torques on 1 and 2."""
    lammps = import_lammps()
    lmp = lammps.lammps(cmdargs=["-log", "none", "-screen", "none"])
    try:
        for c in [*BONDED_PAIR_BOX,
                  "create_atoms 1 single 0 0 0", "create_atoms 1 single 1.0 0 0",
                  f"set atom 1 diameter {d1}", f"set atom 2 diameter {d2}",
                  "set group all density/disc 1.0", "pair_style zero 1.0", "pair_coeff * *",
                  "bond_style bpm/rotational break no smooth no",
                  f"bond_coeff * {kn} {ks} 0 {kb} 1e30 1e30 1e30 1e30 0 0 0 0",
                  "create_bonds single/bond 1 1 2", "fix 1 all nve/bpm/sphere disc",
                  "fix 2 all enforce2d", "run 0", "group two id 2",
                  f"displace_atoms two move 0 {shift_y!r} 0 units box",
                  f"set atom 1 quat 0 0 1 {float(np.degrees(w1))!r}",
                  f"set atom 2 quat 0 0 1 {float(np.degrees(w2))!r}", "run 0"]:
            lmp.command(c)
        order = np.argsort(np.array(lmp.numpy.extract_atom("id")[:2]))
        f = np.array(lmp.numpy.extract_atom("f")[:2, :2])[order]
        tq = np.array(lmp.numpy.extract_atom("torque")[:2, 2])[order]
        return f[1], tq
    finally:
        lmp.close()


@pytest.mark.parametrize("shift_y,w1,w2", [(0.0, 1e-4, 0.0), (0.0, 0.0, 1e-4),
                                           (1e-4, 3e-5, -2e-5)])
def test_fact_bpm_rotational_with_rotations_acts_at_the_midpoint(shift_y, w1, w2):
    # unequal radii 0.5 and 0.3: the radius-proportional point is 0.625 from disk 1, the
    # midpoint 0.5. LAMMPS's shear force is Ks (t.du - (|l|/2)(w1 + w2)) and each disk feels
    # the torque (|l|/2) f_t: the midpoint, whatever the radii.
    ks = 0.7
    f, tq = _two_disks(shift_y, w1, w2, ks=ks)
    dt_mid = shift_y - 0.5 * (w1 + w2)
    dt_radius = shift_y - (0.625 * w1 + 0.375 * w2)
    # first order; atol: the second-order terms (displacements 1e-4: ~k 1e-8)
    np.testing.assert_allclose(f, [0.0, -ks * dt_mid], rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(tq, [0.5 * ks * dt_mid] * 2, rtol=1e-6, atol=1e-8)
    assert abs(f[1] + ks * dt_radius) > 0.05 * abs(ks * dt_mid)    # not the radius point
    # the bending stiffness Kb adds a torque Kb (w2 - w1) on 1 and its opposite on 2, no
    # force: a rotational spring between the disks, not a shift of the contact point
    fb, tqb = _two_disks(shift_y, w1, w2, ks=ks, kb=0.3)
    np.testing.assert_allclose(fb, f, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(tqb - tq, [0.3 * (w2 - w1), -0.3 * (w2 - w1)], rtol=1e-5,
                               atol=1e-12)


@pytest.mark.parametrize("lam,seed", [(0.5, 11), (0.15, 12)])
def test_cli_rotating_lammps_agrees_with_the_linear_solve(tmp_path, lam, seed):
    path = _network_file(tmp_path / "net.data", nx=10, ny=10, seed=seed, gamma=4.6)
    res = {}
    for solver, point in (("lammps", "midpoint"), ("linear", "midpoint"),
                          ("linear", "radius")):
        out = tmp_path / f"{solver}_{point}.json"
        assert main(["--quiet", "moduli", "--data", str(path), "--kn", "1.5", "--kt",
                     str(1.5 * lam), "--rotations", "--solver", solver, "--contact-point",
                     point, "--json", str(out)]) == 0
        res[solver, point] = json.loads(out.read_text())
    lmp, mid, rad = res["lammps", "midpoint"], res["linear", "midpoint"], res["linear", "radius"]
    assert lmp["status"] == "ok" and lmp["rotations"] and lmp["contact_point"] == "midpoint"
    assert set(mid) - {"G_35", "residual", "network_bonds", "network_particles",
                       "stress_asymmetry"} <= set(lmp)
    # like with like (the same midpoint law): central differences of LAMMPS's virial
    assert lmp["K"] == pytest.approx(mid["K"], rel=1e-3)
    assert lmp["G"] == pytest.approx(mid["G"], rel=1e-3)
    # against the radius-proportional law (radii 0.3 / 0.42): within 1 %, and measurably
    # different from it, as the two-disk fact says
    assert lmp["K"] == pytest.approx(rad["K"], rel=1e-2)
    assert lmp["G"] == pytest.approx(rad["G"], rel=1e-2)
    assert abs(mid["G"] / rad["G"] - 1) > 1e-4
    assert lmp["floppy_modes"] == mid["floppy_modes"] == 0
    assert max(lmp["torque_max_over_r"].values()) < lmp["ftol"]


def test_rotating_lammps_default_rtol_holds_one_percent_near_gamma_three(tmp_path):
    # rotating disks are isostatic at gamma = 3: on the soft network at gamma 3.25 the
    # solver's default residual with rotations (rtol 1e-6) keeps LAMMPS within 1 % of the
    # exact solve of its own (midpoint) law; rtol 1e-4, the default without rotations,
    # does not (measured: 7 % in G)
    from dem_strain.moduli.rotating_study import rotating_sweep
    err = {}
    for rtol in (None, 1e-4):
        df = rotating_sweep(100, (3.25,), (0.1,), 1, (0.1,), (3.25,), 40000, True,
                            tmp_path / str(rtol), quiet=True, lammps_rtol=rtol)
        d = df.set_index("model")
        assert d.status["lammps"] == d.status["rotating_midpoint"] == "ok"
        err[rtol] = max(abs(d.K["lammps"] / d.K["rotating_midpoint"] - 1),
                        abs(d.G["lammps"] / d.G["rotating_midpoint"] - 1))
    assert err[None] < 1e-2, err
    assert err[1e-4] > 1e-2, err


def test_rotating_lammps_bonds_at_the_acos_floor_converge_within_the_resolution_slack():
    # triangular lattice of equal disks, k_t = k_n: the exact response to both loads is
    # affine with every disk turning with the local rotation (none), so every bond's
    # relative rotation, and under bulk its shear angle, is 0 at equilibrium: the acos floor
    # of bpm/rotational leaves each disk a residual ~Ks |l| 6e-8, far above ftol = 1e-6 k_n
    # e l0 = 1e-9. Strictly (resolution_slack=False) the relaxation never gets there; with
    # the slack of the bonds' angle resolution (and those disks overdamped) it stops, at the
    # exact moduli K = sqrt(3)/2 k_n, G = sqrt(3)/4 (k_n + k_t)
    from dem_strain.moduli.lammps_solver import solve_lammps
    from dem_strain.scenes import lattice
    s = lattice("triangular", 8, 8, spacing=1.0, origin=(1.0, 2.0))
    strict = solve_lammps(s, 1.0, 1.0, rotations=True, steps=6000, count_floppy=False,
                          resolution_slack=False)
    assert strict.status == "not-converged"
    assert min(strict.extra["fmax_lammps"].values()) > 10 * strict.extra["ftol"]
    r = solve_lammps(s, 1.0, 1.0, rotations=True, steps=20000, count_floppy=False)
    assert r.status == "ok"
    assert max(r.extra["steps"].values()) < 20000
    assert min(r.extra["slack_disks"].values()) > 0
    assert r.K == pytest.approx(np.sqrt(3) / 2, rel=1e-5)
    assert r.G == pytest.approx(np.sqrt(3) / 2, rel=1e-5)
