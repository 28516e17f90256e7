"""LAMMPS runner and decks: one test per trap of the LAMMPS wheel, on ~150-disk assemblies.

Every LAMMPS fact the runner relies on is pinned here against the installed wheel
(lammps 2025.7.22); where the LAMMPS docs say otherwise the test says so.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.lammps

from conftest import skip_module_without_lammps  # noqa: E402

skip_module_without_lammps()

from dem_strain.errors import LammpsError  # noqa: E402
from conftest import PREPARED_N  # noqa: E402
from dem_strain.protocols import LammpsRun, deck_path  # noqa: E402

N = PREPARED_N  # the shared `prepared` fixture (conftest.py)
SRC = Path(__file__).resolve().parents[1] / "src"


def _minimage(d: np.ndarray, lx: float, ly: float, xy: float = 0.0) -> np.ndarray:
    d = np.array(d, dtype=float)
    ny = np.rint(d[:, 1] / ly)
    d[:, 0] -= ny * xy
    d[:, 1] -= ny * ly
    d[:, 0] -= np.rint(d[:, 0] / lx) * lx
    return d


def _raw_local(run: LammpsRun, cid: str) -> np.ndarray:
    from lammps import LMP_SIZE_COLS, LMP_SIZE_ROWS, LMP_STYLE_LOCAL, LMP_TYPE_ARRAY
    rows = run.lmp.extract_compute(cid, LMP_STYLE_LOCAL, LMP_SIZE_ROWS)
    cols = run.lmp.extract_compute(cid, LMP_STYLE_LOCAL, LMP_SIZE_COLS)
    if not rows:
        return np.zeros((0, cols))
    return np.array(run.lmp.numpy.extract_compute(cid, LMP_STYLE_LOCAL, LMP_TYPE_ARRAY),
                    dtype=float).reshape(rows, cols)


def _atoms(run: LammpsRun):
    n = run.lmp.extract_global("nlocal")
    ids = np.array(run.lmp.numpy.extract_atom("id")[:n], dtype=np.int64)
    x = np.array(run.lmp.numpy.extract_atom("x")[:n, :2])
    r = np.array(run.lmp.numpy.extract_atom("radius")[:n])
    f = np.array(run.lmp.numpy.extract_atom("f")[:n, :2])
    index = np.full(ids.max() + 1, -1)
    index[ids] = np.arange(n)
    return ids, x, r, f, index


def _geometric_contacts(x, r, lx, ly) -> int:
    d = _minimage((x[:, None, :] - x[None, :, :]).reshape(-1, 2), lx, ly)
    dist = np.hypot(*d.T).reshape(len(x), len(x))
    touch = dist < r[:, None] + r[None, :]
    return int(np.triu(touch, 1).sum())


# (a) rows of pair/local and property/local line up only with `cutoff radius` ------------------
def test_pair_local_rows_align_with_property_local_and_p_indices(prepared):
    run = LammpsRun(deck_path("shear"), {"restart": prepared, "steps": 0})
    run.commands("""
        compute pl all pair/local fx fy p1 p2 p3 p4 p10 p11 p12 cutoff radius
        compute pp all property/local patom1 patom2 cutoff radius
        compute ppn all property/local patom1 patom2
        run 0
    """)
    pl, pp, ppn = (_raw_local(run, c) for c in ("pl", "pp", "ppn"))
    ids, x, r, f, index = _atoms(run)
    (xlo, ylo, _), (xhi, yhi, _), xy, *_ = run.lmp.extract_box()
    # without `cutoff radius` property/local lists every neighbour pair (within the skin):
    # more rows than pair/local, so row c of one is not contact c of the other
    assert len(ppn) > len(pl) == len(pp) > 0
    i1, i2 = index[pp[:, 0].astype(int)], index[pp[:, 1].astype(int)]
    sep = x[i1] - x[i2]
    d = _minimage(sep, xhi - xlo, yhi - ylo, xy)
    # p10 p11 = x_i - x_j of the interacting image; p12 = dz = 0 in 2D
    assert np.abs(pl[:, 6:8] - d).max() < 1e-9
    assert np.all(pl[:, 8] == 0.0)
    # ... and it is the image actually touching: the overlap is positive for every row
    dist = np.hypot(*pl[:, 6:8].T)
    assert np.all(dist < r[i1] + r[i2])
    # fx fy = NORMAL force on patom1 (repulsive: along x_i - x_j); p1 p2 = tangential force
    # (perpendicular to the branch), p3 = 0 in 2D, p4 = |p1 p2 p3|
    nhat = pl[:, 6:8] / dist[:, None]
    fn, ft = pl[:, 0:2], pl[:, 2:4]
    fscale = np.abs(fn).max()
    assert np.abs(fn[:, 0] * nhat[:, 1] - fn[:, 1] * nhat[:, 0]).max() < 1e-12 * fscale
    assert np.all((fn * nhat).sum(1) > 0)
    assert np.abs((ft * nhat).sum(1)).max() < 1e-8 * fscale
    assert np.all(pl[:, 4] == 0.0)
    assert np.allclose(pl[:, 5], np.hypot(ft[:, 0], ft[:, 1]), rtol=1e-12, atol=1e-14)
    assert np.abs(ft).max() > 1e-3 * fscale  # the restart kept tangential history
    # normal + tangential is the whole pair force on patom1: contact sums reproduce f.
    # The compute pair/local docs call fx fy fz "the force between atoms I and J"; for the
    # granular styles of this wheel they are the normal part only (fx fy alone miss f).
    def net_of(force):
        net = np.zeros_like(x)
        np.add.at(net, i1, force)
        np.add.at(net, i2, -force)
        return net
    assert np.abs(net_of(fn + ft) - f).max() < 1e-10 * fscale
    assert np.abs(net_of(fn) - f).max() > 1e-3 * fscale
    # p5..p9 (documented as rolling/twisting torques) are not read: with no rolling or
    # twisting model this wheel leaves stale or uninitialised values there (denormals such
    # as 3e-322 were seen), so no test can pin them.
    run.close()


# (b) after read_restart the pair style must be re-issued ----------------------------------
def test_restart_needs_pair_style_reissued(prepared):
    # The restored style's cutoff is not what was written: it is undefined. Measured here,
    # it is garbage ("Cannot use neighbor bins - box size << cutoff"), too short (193 of 217
    # contacts found in this packing, about 5 restores in 6) or, now and then, right. So
    # restore up to six times: at least one restore must be wrong (all six right would have
    # a chance of ~(1/6)^6), none may find more than the touching pairs, and re-issuing the
    # pair style always finds them all.
    def restored():
        run = LammpsRun()
        run.commands(f"""
            read_restart {prepared}
            comm_modify vel yes
            compute pp all property/local patom1 patom2 cutoff radius
        """)
        ids, x, r, f, index = _atoms(run)
        (xlo, ylo, _), (xhi, yhi, _), *_ = run.lmp.extract_box()
        return run, _geometric_contacts(x, r, xhi - xlo, yhi - ylo)

    found = []
    for _ in range(6):
        run, touching = restored()
        try:
            run.command("run 0")
            found.append(len(_raw_local(run, "pp")))
        except LammpsError as exc:
            assert "box size << cutoff" in str(exc)
            found.append(None)
        finally:
            run.close()
        assert found[-1] is None or found[-1] <= touching
        if found[-1] is None or found[-1] < touching:
            break
    assert any(n is None or n < touching for n in found), found
    run, touching = restored()
    run.commands("""
        pair_style granular
        pair_coeff * * hooke 1.0e4 50.0 tangential linear_history 0.5e4 1.0 0.5 damping mass_velocity
        run 0
    """)
    assert len(_raw_local(run, "pp")) == touching
    run.close()


# (c) flip no keeps the tilt beyond half a cell --------------------------------------------
@pytest.mark.parametrize("flip", ["no", "yes"])
def test_flip_no_keeps_tilt_beyond_half_cell(prepared, flip):
    run = LammpsRun(deck_path("shear"), {"restart": prepared, "steps": 0, "gammadot": 2.0,
                                         "rotation": 0})
    if flip == "yes":  # the LAMMPS default, for contrast
        run.commands("""
            unfix load
            fix load all deform 1 xy erate 2.0 remap v flip yes
        """)
    run.command("run 1500")
    (xlo, _, _), (xhi, _, _), xy, *_ = run.lmp.extract_box()
    lx = xhi - xlo
    if flip == "no":
        assert xy > 0.5 * lx
    else:
        assert abs(xy) <= 0.5 * lx + 1e-12
    run.close()


# (d) remap v loads tangential springs, remap x does not -----------------------------------
def _tangential(c):
    n = c.branch / np.hypot(*c.branch.T)[:, None]
    return c.force - (c.force * n).sum(1)[:, None] * n


def _shear_state(prepared, remap: str, gammadot: float, steps: int) -> dict:
    run = LammpsRun(deck_path("shear"), {"restart": prepared, "steps": 0,
                                         "gammadot": gammadot, "remap": remap})
    c = run.run(steps, analyze_every=steps)[-1].snapshot.contacts
    run.close()
    return {(i, j): (t, b) for i, j, t, b in zip(c.id1, c.id2, _tangential(c), c.branch)}


def test_remap_v_loads_tangential_springs_remap_x_does_not(prepared):
    kt, gammadot, steps, dt = 0.5e4, 0.05, 20, 2.0e-4  # deck defaults for kt and dt
    gamma = gammadot * steps * dt
    # the same run without shear: removes what the residual dynamics do to the springs
    rest = _shear_state(prepared, "v", 0.0, steps)
    slope = {}
    for remap in ("v", "x"):
        sheared = _shear_state(prepared, remap, gammadot, steps)
        common = sorted(set(sheared) & set(rest))
        dft = np.array([sheared[p][0] - rest[p][0] for p in common])
        lvec = -np.array([rest[p][1] for p in common])
        n = lvec / np.hypot(*lvec.T)[:, None]
        # affine relative displacement of id2 w.r.t. id1, tangential part: the spring pulls
        # id1 along it, so an affinely loaded spring gives dft = +kt * delta_t
        delta = np.column_stack([gamma * lvec[:, 1], np.zeros(len(lvec))])
        delta_t = delta - (delta * n).sum(1)[:, None] * n
        slope[remap] = (dft * delta_t).sum() / (delta_t * delta_t).sum()
    # measured here: ~0.8 kt with remap v (rolling relieves some), ~0.02 kt with remap x
    assert slope["v"] > 0.5 * kt
    assert abs(slope["x"]) < 0.1 * kt


# (e) in-situ extraction every step inside one run; the box moves every step ----------------
def test_extraction_every_step_and_box_changes_every_step(prepared):
    run = LammpsRun(deck_path("shear"), {"restart": prepared, "steps": 0})
    start = run.timestep
    frames = run.run(12, analyze_every=1)
    steps = [f.timestep for f in frames]
    assert steps == list(range(start, start + 13))
    xy = np.array([f.snapshot.cell.xy for f in frames])
    # In the callback at step n the box is the one fix deform set at the end of step n-1
    # (the box the forces were computed in): the setup frame and step 1 share the box,
    # after that it changes every step.
    assert xy[1] == xy[0]
    assert np.all(np.diff(xy[1:]) > 0)
    # ... and the ghost images (hence the branch vectors) were built with that same box:
    # every frame is self-consistent to round-off, the lag included
    for f in frames:
        s = f.snapshot
        i1, i2 = s.contact_indices()
        lvec = s.positions[i2] - s.positions[i1] + s.cell.shift(s.contact_shifts())
        assert np.abs(lvec + s.contacts.branch).max() < 1e-12
    # and a loop of `run 1` would not have deformed it: here the tilt is the imposed one
    ly = frames[0].snapshot.cell.ly
    assert xy[-1] == pytest.approx(1e-3 * ly * 2e-4 * 11, rel=1e-9)
    # the LAMMPS timestep kept counting within one run
    assert run.timestep == start + 12
    run.close()


# (f) contact-sum stress = -P of compute pressure NULL virial, triclinic periodic cell -------
def test_contact_stress_equals_lammps_virial_triclinic(prepared):
    run = LammpsRun(deck_path("shear"), {"restart": prepared, "steps": 0, "gammadot": 0.05})
    frames = run.run(400, analyze_every=100)
    frames += run.run(0, analyze_every=1)  # a run-0 state
    for frame in frames[1:]:
        s = frame.snapshot
        assert s.cell.xy != 0.0 and s.cell.periodic
        c = s.contacts
        lvec = -c.branch  # from id1 to id2
        # sigma_ij = (1/A) sum_c l_i f_j with f on id1 from id2 ... LAMMPS tallies
        # pxy = (1/A) sum (x_i - x_j)_x f_y one-sided: sigma_xy = -pxy with l_x f_y
        sig = np.einsum("ci,cj->ij", lvec, c.force) / s.cell.area
        scale = np.abs(frame.pressure).max()
        assert abs(sig[0, 0] + frame.pressure[0]) < 1e-10 * scale
        assert abs(sig[1, 1] + frame.pressure[1]) < 1e-10 * scale
        assert abs(sig[0, 1] + frame.pressure[2]) < 1e-10 * scale
        # the other off-diagonal differs by the contact couples (not in moment balance):
        # it is why the convention must be fixed, not a defect of the extraction
        assert np.allclose(frame.stress, [[sig[0, 0], sig[0, 1]], [sig[0, 1], sig[1, 1]]],
                           rtol=0, atol=1e-10 * scale)
        s.validated()
    run.close()


# (g) dumps: first and last frame, full precision ------------------------------------------
def test_dumps_have_first_and_last_frame_full_precision(prepared, tmp_path):
    run = LammpsRun(deck_path("shear"), {"restart": prepared, "steps": 0})
    start = run.timestep
    frames = run.run(10, analyze_every=1, dump_every=4, dump_dir=tmp_path)
    by_step = {f.timestep: f for f in frames}
    atoms = _read_dump(tmp_path / "atoms.dump")
    contacts = _read_dump(tmp_path / "contacts.dump")
    want = [start, start + 4, start + 8, start + 10]
    assert [t for t, *_ in atoms] == want == [t for t, *_ in contacts]
    for (t, box, cols, data), (_, _, ccols, cdata) in zip(atoms, contacts):
        s = by_step[t].snapshot
        assert cols == ["id", "type", "x", "y", "radius", "ix", "iy"]
        assert ccols == ["id1", "id2", "fx", "fy", "dx", "dy"]
        assert np.array_equal(data[:, 0].astype(int), s.ids)
        assert np.array_equal(data[:, 2:4], s.positions)  # bit for bit
        assert np.array_equal(data[:, 4], s.radii)
        assert np.array_equal(data[:, 5:7].astype(int), s.image)
        assert np.array_equal(cdata[:, 2:4], s.contacts.force)
        assert np.array_equal(cdata[:, 4:6], s.contacts.branch)
        assert box[2] == s.cell.xy and box[3] == s.cell.origin[1]
    run.close()
    # the package's own readers get the same snapshots back, bit for bit
    readers = pytest.importorskip("dem_strain.readers")
    back = list(readers.read_snapshots(tmp_path / "atoms.dump", tmp_path / "contacts.dump"))
    assert [b.timestep for b in back] == want
    for b in back:
        s = by_step[b.timestep].snapshot
        assert np.array_equal(b.cell.matrix, s.cell.matrix)
        assert np.array_equal(b.positions, s.positions) and np.array_equal(b.image, s.image)
        assert np.array_equal(b.contacts.id1, s.contacts.id1)
        assert np.array_equal(b.contacts.force, s.contacts.force)


def _read_dump(path: Path):
    frames, lines, k = [], path.read_text().splitlines(), 0
    while k < len(lines):
        assert lines[k] == "ITEM: TIMESTEP"
        t = int(lines[k + 1])
        n = int(lines[k + 3])
        xb = [float(v) for v in lines[k + 5].split()]
        yb = [float(v) for v in lines[k + 6].split()]
        cols = lines[k + 8].split()[2:]
        data = np.array([[float(v) for v in ln.split()] for ln in lines[k + 9:k + 9 + n]])
        frames.append((t, (xb[0], xb[1], xb[2], yb[0]), cols, data))
        k += 9 + n
    return frames


# (h) MPI: 2 ranks give the same contact set and forces as one -----------------------------
MPI_SCRIPT = textwrap.dedent("""
    import sys
    import numpy as np
    from dem_strain.protocols import LammpsRun, deck_path
    run = LammpsRun(deck_path("shear"), {"restart": sys.argv[1], "steps": 0})
    frames = run.run(0, analyze_every=1)
    s = frames[0].snapshot
    size = 1 if run.comm is None else run.comm.Get_size()
    # each rank sees only its own contact rows: they add up to the gathered set exactly
    local = len(run._local_contacts())
    total = local if run.comm is None else run.comm.allreduce(local)
    assert total == s.n_contacts, (total, s.n_contacts)
    assert size == 1 or local < s.n_contacts
    if run.rank == 0:
        from dem_strain.network import ContactNetwork
        from dem_strain.strain import identity_tensor
        from dem_strain.stress import stress_internal
        net = ContactNetwork().compute(s.validated())
        np.savez(sys.argv[2], id1=s.contacts.id1, id2=s.contacts.id2, force=s.contacts.force,
                 branch=s.contacts.branch, ids=s.ids, x=s.positions,
                 pressure=frames[0].pressure, size=size,
                 stress=np.asarray(stress_internal(s)), h=net.polygon_vectors,
                 identity=np.asarray(identity_tensor(net)))
    more = run.run(20, analyze_every=10)  # in-situ gathering under MPI too
    assert [f.timestep for f in more][-1] == frames[0].timestep + 20
    # an analysis failing on ONE rank stops every rank (no rank left waiting in a gather)
    from dem_strain.errors import LammpsError
    start = run.timestep
    def fail_on_last_rank(frame):
        if run.rank == size - 1 and frame.timestep >= start + 2:
            raise ValueError("one rank failed")
    try:
        run.run(200, analyze_every=1, callback=fail_on_last_rank)
    except (ValueError, LammpsError):
        pass
    else:
        raise SystemExit("the failing callback did not stop the run")
    assert run.timestep < start + 10
    run.close()
""")


@pytest.mark.mpi
def test_mpi_two_ranks_match_serial(prepared, tmp_path):
    mpiexec = Path(sys.executable).parent / "mpiexec"
    if not mpiexec.exists():
        pytest.skip(f"no mpiexec beside {sys.executable}")
    try:
        import mpi4py  # noqa: F401
    except ImportError:
        pytest.skip("mpi4py not installed (pip install mpi4py)")
    script = tmp_path / "mpi_run.py"
    script.write_text(MPI_SCRIPT)
    env = dict(os.environ, PYTHONPATH=f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    results = {}
    for n in (1, 2):
        out = tmp_path / f"r{n}.npz"
        cmd = [str(mpiexec), "-n", str(n), sys.executable, str(script), str(prepared), str(out)]
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr[-2000:]
        results[n] = np.load(out)
    a, b = results[1], results[2]
    assert int(b["size"]) == 2
    for key in ("id1", "id2", "ids"):
        assert np.array_equal(a[key], b[key])
    assert np.array_equal(a["x"], b["x"])
    scale = np.abs(a["force"]).max()
    assert np.abs(a["force"] - b["force"]).max() <= 1e-12 * scale
    assert np.abs(a["branch"] - b["branch"]).max() <= 1e-12
    assert np.abs(a["pressure"] - b["pressure"]).max() <= 1e-12 * np.abs(a["pressure"]).max()
    # our tensors on the same state: serial = 2 ranks
    assert np.abs(a["stress"] - b["stress"]).max() <= 1e-12 * np.abs(a["stress"]).max()
    assert np.abs(a["h"] - b["h"]).max() <= 1e-12
    assert np.abs(b["identity"] - np.eye(2)).max() <= 1e-12


# (i) LAMMPS errors, lost atoms and blow-ups come back as LammpsError -----------------------
def test_lammps_error_carries_lammps_message(prepared, tmp_path):
    run = LammpsRun()
    with pytest.raises(LammpsError, match="Unrecognized pair style 'nonsense'"):
        run.command("pair_style nonsense")
    run.close()
    with pytest.raises(LammpsError, match="(?i)cannot open restart file"):
        LammpsRun(deck_path("shear"), {"restart": tmp_path / "missing.restart", "steps": 0})


def test_callback_error_stops_the_run_and_is_reraised(prepared):
    run = LammpsRun(deck_path("shear"), {"restart": prepared, "steps": 0})
    start = run.timestep

    def boom(frame):
        if frame.timestep >= start + 3:
            raise ValueError("analysis failed")

    with pytest.raises(ValueError, match="analysis failed"):
        run.run(1000, analyze_every=1, callback=boom)
    assert run.timestep < start + 10  # fix halt stopped the run right away
    run.close()


def test_blowup_and_lost_atoms_raise(prepared):
    run = LammpsRun(deck_path("shear"), {"restart": prepared, "steps": 0}, max_overlap=1e-9)
    with pytest.raises(LammpsError, match="blew up"):
        run.run(5, analyze_every=1)
    run.close()
    run = LammpsRun(deck_path("biaxial-walls"), {"restart": prepared, "steps": 0})
    run.commands("""
        thermo_modify lost ignore
        set atom 1 vx 1.0e4
    """)
    with pytest.raises(LammpsError, match="lost atoms"):
        run.run(20)  # no analysis: the atom count check after the run catches it
    run.close()


def test_atoms_lost_inside_a_run_stop_it_at_the_first_frame_without_them(prepared):
    # LAMMPS's own atom count (lmp.get_natoms) is refreshed only by its thermo output: with
    # none during the run, the frames after the loss were analysed with the atom missing
    run = LammpsRun(deck_path("biaxial-walls"), {"restart": prepared, "steps": 0})
    run.commands("""
        thermo_modify lost ignore
        thermo 1000000
        set atom 1 vx 1.0e4
        variable kn delete
    """)  # no kn: no kinetic-energy check, which would call the run a blow-up first
    seen = []
    start = run.timestep
    with pytest.raises(LammpsError, match=r"timestep \d+: lost atoms: 1 of \d+ .*time step dt"):
        run.run(400, analyze_every=5, callback=lambda f: seen.append(f.snapshot.n_particles))
    assert seen and set(seen) == {seen[0]}  # the callback never saw a frame without it
    assert run.timestep < start + 400  # stopped at that frame, not at the run's end
    run.close()


def _planar_deck(dimension: int, boundary: str) -> str:
    z = "-0.5 0.5" if dimension == 2 else "0 4"
    return f"""
        units lj
        dimension {dimension}
        atom_style sphere
        boundary {boundary}
        region box block 0 4 0 4 {z}
        create_box 1 box
        create_atoms 1 random 8 4711 NULL overlap 1.0
        set group all diameter 1.0
        pair_style granular
        pair_coeff * * hooke 1000.0 50.0 tangential linear_history 800.0 0.5 0.5
        comm_modify vel yes
        fix 1 all nve/sphere {"disc" if dimension == 2 else ""}
    """ + ("fix 2 all enforce2d\n" if dimension == 2 else "")


@pytest.mark.parametrize("dimension, boundary, msg", [
    (3, "p p p", r"timestep 0: the deck runs in 3D"),
    (2, "p f p", r"timestep 0: box is periodic in one direction only \(boundary p f\)"),
    (2, "f p p", r"box is periodic in one direction only \(boundary f p\)")])
def test_runs_the_analysis_cannot_take_are_refused_before_they_start(dimension, boundary,
                                                                      msg):
    run = LammpsRun()
    run.commands(_planar_deck(dimension, boundary))
    with pytest.raises(LammpsError, match=msg):
        run.run(10, analyze_every=5)
    assert run.timestep == 0
    run.close()


@pytest.mark.parametrize("kw", [{"steps": 300.7}, {"steps": "300"},
                                {"analyze_every": 99.5}, {"dump_every": 2.0},
                                {"analyze_every": True}])
def test_step_counts_must_be_whole_numbers(prepared, kw):
    run = LammpsRun(deck_path("shear"), {"restart": prepared, "steps": 0})
    steps = kw.pop("steps", 10)
    name = "steps" if not kw else next(iter(kw))
    with pytest.raises(LammpsError, match=f"{name} must be a whole number of steps, got"):
        run.run(steps, **kw)
    frames = run.run(np.int64(4), analyze_every=np.int64(2))  # numpy integers are whole
    assert [f.timestep - frames[0].timestep for f in frames] == [0, 2, 4]
    run.close()


def test_wrong_argument_types_are_refused_before_lammps_runs(prepared):
    with pytest.raises(LammpsError, match="variables must be a mapping .* got list"):
        LammpsRun(deck_path("shear"), ["kn", 1])
    run = LammpsRun(deck_path("shear"), {"restart": prepared, "steps": 0})
    start = run.timestep
    with pytest.raises(LammpsError, match="callback must be callable .* got str"):
        run.run(10, analyze_every=5, callback="InSituTrajectory")
    with pytest.raises(LammpsError, match="worker must be True, False, None or an "
                                          "AnalysisWorker, got 'yes'"):
        run.run(10, analyze_every=5, worker="yes")
    assert run.timestep == start
    run.close()


def test_exploding_kinetic_energy_stops_with_the_critical_time_step(prepared):
    # a time step far above the contact time: the disks fly apart within a few steps
    run = LammpsRun(deck_path("shear"), {"restart": prepared, "steps": 0, "dt": 0.05})
    with pytest.raises(LammpsError, match=r"blew up.*critical time step 2/omega = [0-9.e-]+.*"
                                          r"use dt <= 0\.00[0-9]+"):
        run.run(200, analyze_every=10)
    run.close()


# walls: wall contacts from the per-atom arrays of fix wall/gran/region ... contacts ---------
def test_walls_deck_wall_contacts_balance_forces(prepared):
    run = LammpsRun(deck_path("biaxial-walls"), {"restart": prepared, "steps": 0,
                                                 "vwall": 2.0})
    checks = []

    def check(frame):
        ids, x, r, f, index = _atoms(run)
        s = frame.snapshot
        net = s.net_forces()
        checks.append((len(s.wall_contacts), np.abs(net - f[index[s.ids]]).max(),
                       np.abs(f).max()))

    run.run(1500, analyze_every=500, callback=check)
    frame = run.extract()
    s = frame.snapshot.validated()
    assert not s.cell.periodic and s.walls is not None
    assert s.walls.ylo > s.cell.origin[1]
    w = s.wall_contacts
    assert len(w) > 0
    # contact points lie on the walls
    on = np.minimum.reduce([abs(w.point[:, 0] - s.walls.xlo), abs(w.point[:, 0] - s.walls.xhi),
                            abs(w.point[:, 1] - s.walls.ylo), abs(w.point[:, 1] - s.walls.yhi)])
    assert on.max() < 1e-9
    # pair + wall contact forces add up to LAMMPS's per-atom force, in-situ
    for n_wall, err, scale in checks[1:]:
        assert n_wall > 0 and err < 1e-9 * scale
    run.close()


# gran/hooke/history: the same split (fx fy normal, p1 p2 tangential), dx dy for the branch --
def _hooke_history_run(prepared, **kw) -> LammpsRun:
    run = LammpsRun(**kw)
    run.commands(f"""
        read_restart {prepared}
        comm_modify vel yes
        pair_style gran/hooke/history 1.0e4 0.5e4 50.0 50.0 0.5 1
        pair_coeff * *
        fix integ all nve/sphere
        fix 2d all enforce2d
    """)
    return run


def test_gran_hooke_history_family(prepared):
    run = _hooke_history_run(prepared, pair="gran")
    run.command("run 50")
    frame = run.extract()
    s = frame.snapshot
    ids, x, r, f, index = _atoms(run)
    assert np.abs(s.net_forces() - f[index[s.ids]]).max() < 1e-10 * np.abs(f).max()
    sig = np.einsum("ci,cj->ij", -s.contacts.branch, s.contacts.force) / s.cell.area
    scale = np.abs(frame.pressure).max()
    assert np.abs([sig[0, 0] + frame.pressure[0], sig[1, 1] + frame.pressure[1],
                   sig[0, 1] + frame.pressure[2]]).max() < 1e-10 * scale
    run.close()


def test_a_gran_style_without_pair_gran_is_told_which_family(prepared):
    run = _hooke_history_run(prepared)  # pair="granular": pair/local asks for p10 p11
    with pytest.raises(LammpsError, match=r"extra field requested by compute pair/local.*"
                                          r"needs LammpsRun\(\.\.\., pair='gran'\)"):
        run.run(10, analyze_every=5)
    run.close()


# the decks as plain LAMMPS input (steps > 0 runs them to the end) -------------------------
def test_biaxial_deck_strain_control(prepared):
    steps, erate, dt = 1000, -0.01, 2.0e-4
    for xfix in (1, 0):
        run = LammpsRun(deck_path("biaxial"), {"restart": prepared, "steps": 0,
                                               "erate": erate, "xfix": xfix})
        frames = run.run(steps, analyze_every=steps)
        c0, c1 = frames[0].snapshot.cell, frames[-1].snapshot.cell
        # the callback box lags one step (see test e): ly after steps-1 steps of erate
        assert c1.ly == pytest.approx(c0.ly * (1 + erate * (steps - 1) * dt), rel=1e-12)
        if xfix:
            assert c1.lx == c0.lx
        else:  # x follows the confining pressure: it moved, and pxx stays near P = 10
            assert c1.lx != c0.lx
            assert frames[-1].pressure[0] == pytest.approx(10.0, rel=0.2)
        run.close()


def test_walls_move_at_constant_speed(prepared):
    run = LammpsRun(deck_path("biaxial-walls"), {"restart": prepared, "steps": 0,
                                                 "vwall": 0.5})
    frames = run.run(400, analyze_every=200)
    w0, w1 = frames[0].snapshot.walls, frames[-1].snapshot.walls
    assert w1.ylo - w0.ylo == pytest.approx(0.5 * 400 * 2.0e-4, rel=1e-9)
    assert w0.yhi - w1.yhi == pytest.approx(0.5 * 400 * 2.0e-4, rel=1e-9)
    assert (w1.xlo, w1.xhi) == pytest.approx((w0.xlo, w0.xhi), abs=1e-12)
    # the walls are located from their contact points (as from dumps); they agree with the
    # deck's own wall positions to round-off
    deck = [float(run.variable(f"wall_{n}")) for n in ("xlo", "xhi", "ylo", "yhi")]
    assert [w1.xlo, w1.xhi, w1.ylo, w1.yhi] == pytest.approx(deck, abs=1e-12)
    assert set(frames[-1].snapshot.wall_contacts.wall.tolist()) == {0, 1, 2, 3}
    run.close()


def test_decks_run_in_plain_lmp(tmp_path):
    lmp = Path(sys.executable).parent / "lmp"
    if not lmp.exists():
        pytest.skip(f"no lmp executable beside {sys.executable}")
    def deck(name, *args):
        proc = subprocess.run([str(lmp), "-in", str(deck_path(name)), "-log", "none",
                               *args], cwd=tmp_path, capture_output=True, text=True,
                              timeout=120)
        assert proc.returncode == 0 and "ERROR" not in proc.stdout, proc.stdout[-2000:]
        return proc.stdout
    out = deck("prepare", "-var", "N", "80", "-var", "compress_steps", "5000",
               "-var", "relax_steps", "1000", "-var", "out", "small")
    assert "PREPARED N=80" in out
    assert (tmp_path / "small.restart").is_file() and (tmp_path / "small.data").is_file()
    for name in ("biaxial", "shear", "biaxial-walls"):
        deck(name, "-var", "restart", "small.restart", "-var", "steps", "200")


def test_walls_side_servo_moves_side_walls_towards_pressure(prepared):
    # without the settling stage the walled assembly is loose, below P: the servo squeezes
    # the side walls in
    run = LammpsRun(deck_path("biaxial-walls"), {"restart": prepared, "steps": 0,
                                                 "xfix": 0, "P": 10.0, "vwall": 0.0,
                                                 "settle_steps": 0})
    frames = run.run(500, analyze_every=500)
    w0, w1 = frames[0].snapshot.walls, frames[-1].snapshot.walls
    assert w1.xlo > w0.xlo and w1.xhi < w0.xhi
    assert (w1.xlo - w0.xlo) == pytest.approx(w0.xhi - w1.xhi, rel=1e-12)  # symmetric
    assert run.variable("p_side") < 10.0
    run.close()


# run 0 under fix deform remap v: the setup has no streaming velocity for ghost atoms --------
def test_run0_under_remap_v_loses_ghost_streaming_velocity(prepared):
    """Not in the fix deform docs: with a zero-length run fix deform's box rate is zero, so
    ghost atoms across the periodic boundary get no streaming-velocity offset and the
    DAMPING forces of boundary-crossing contacts are wrong in a `run 0` state (measured:
    ~50% of the mean contact force in this test). The setup of a run of one or more steps
    has the offset. Positions and branches agree; interior contacts agree."""
    run = LammpsRun(deck_path("shear"), {"restart": prepared, "steps": 0, "gammadot": 0.05})
    run.run(200, analyze_every=200)
    zero = run.run(0, analyze_every=1)[0].snapshot
    setup = run.run(1, analyze_every=1)[0].snapshot
    assert zero.timestep == setup.timestep
    assert np.array_equal(zero.contacts.id1, setup.contacts.id1)
    i1, i2 = zero.contact_indices()
    crossing = np.abs(zero.positions[i1] - zero.positions[i2]
                      - zero.contacts.branch).max(axis=1) > 1e-9
    diff = np.hypot(*(zero.contacts.force - setup.contacts.force).T)
    scale = np.hypot(*setup.contacts.force.T).mean()
    assert crossing.any() and (~crossing).any()
    assert diff[~crossing].max() < 1e-9 * scale
    assert diff[crossing].mean() > 0.05 * scale
    run.close()


# the virial is tallied only on steps some output asked for ---------------------------------
def test_virial_needs_a_request_on_callback_steps(prepared):
    """Why the runner adds `fix ave/time` on its pressure compute: without it, reading the
    pressure in a fix external callback fails ("Virial was not tallied on needed timestep")."""
    from lammps import LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR
    run = LammpsRun(deck_path("shear"), {"restart": prepared, "steps": 0,
                                         "thermo_every": 1000})
    run.commands(["compute pz all pressure NULL virial", "fix e all external pf/callback 7 1"])
    seen = []

    def raw(_caller, step, _n, _tag, _x, fext):
        fext[:] = 0.0
        try:
            run.lmp.numpy.extract_compute("pz", LMP_STYLE_GLOBAL, LMP_TYPE_VECTOR)
            seen.append("ok")
        except Exception as exc:  # noqa: BLE001
            seen.append(str(exc))

    run.lmp.set_fix_external_callback("e", raw, None)
    run.command("run 20")
    assert seen and all("Virial was not tallied" in s for s in seen)
    run.command("unfix e")
    frames = run.run(20, analyze_every=7)  # the runner's own request makes it work
    assert all(np.all(np.isfinite(f.pressure)) for f in frames) and len(frames) == 4
    run.close()


# (h) a frame in the contact order of the frame before --------------------------------------
def test_frames_in_the_order_of_the_frame_before_are_the_frames_sorted_afresh(prepared,
                                                                              monkeypatch):
    """The runner hands build_frame the frame before: while LAMMPS lists the same pairs in
    the same rows, their order is taken over. Each frame of a real run equals the frame
    built from the same raw arrays from scratch, to the bit."""
    from dem_strain.protocols import frames as frames_mod
    from dem_strain.protocols import runner as runner_mod
    build = frames_mod.build_frame
    taken = []

    def both(raw, meta, **kw):
        got = build(raw, meta, **kw)
        fresh = build({k: np.array(v) for k, v in raw.items()}, meta)
        a, b = got.snapshot, fresh.snapshot
        for name in ("ids", "positions", "radii", "image"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
        for name in ("id1", "id2", "force", "branch"):
            assert np.array_equal(getattr(a.contacts, name), getattr(b.contacts, name)), name
        for key in ("contact_shifts", "max_overlap", "canonical_contacts"):
            assert np.array_equal(a._cache.get(key), b._cache.get(key)), key
        prev = kw.get("like")
        taken.append(prev is not None and "pair_rows" in a._cache
                     and a._cache["pair_rows"][1] is prev.snapshot._cache.get("pair_rows",
                                                                              (0, 0))[1])
        return got
    monkeypatch.setattr(runner_mod, "build_frame", both)
    run = LammpsRun(deck_path("shear"), {"restart": prepared, "steps": 0})
    frames = run.run(30, analyze_every=1)
    run.close()
    assert len(frames) == 31 and any(taken)  # most steps list the same pairs
    # only the latest frame keeps its pairs and order
    assert sum("pair_rows" in f.snapshot._cache for f in frames) == 1
