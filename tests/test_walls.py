"""Walls from dumps: the wall fixes' contacts columns f_ID[1..8], walls located from their own
contact points, the box kinematics (micro = box), and the refusals (no silent nonsense)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dem_strain import analyze
from dem_strain.cli import main
from dem_strain.errors import InputError, NetworkError
from dem_strain.scenes import walled_lattice
from dem_strain.readers import WallFixes, read_snapshot, read_snapshots
from dem_strain.snapshot import Cell, WallBox, WallContacts
from dem_strain.writers import write_dump_custom, write_dump_local

FIXES = ("wxlo", "wxhi", "wylo", "wyhi")
SPEC = "xlo=wxlo,xhi=wxhi,ylo=wylo,yhi=wyhi"
ROUND_OFF = 1e-12


def _moved(snap, walls1, jitter, seed, timestep):
    """``snap`` with walls ``walls1``, particles carried affinely with the box plus a random
    jitter, wall contact points on the new walls, random forces: a scene whose box is known."""
    rng = np.random.default_rng(seed)
    pos = snap.walls.affine(walls1, snap.positions)
    pos = pos + jitter * rng.standard_normal(pos.shape)
    w = snap.wall_contacts
    rows = snap.index_of(w.particle)
    points = walls1.project(w.wall, pos[rows])
    wc = WallContacts(w.particle, points, rng.standard_normal((len(w), 2)), w.wall)
    i1, i2 = snap.contact_indices()
    contacts = replace(snap.contacts, force=rng.standard_normal((snap.n_contacts, 2)),
                       branch=pos[i1] - pos[i2])
    return replace(snap, positions=pos, walls=walls1, wall_contacts=wc, contacts=contacts,
                   timestep=timestep, _cache={})


def _scene(n_frames=4, margin=3.0):
    """Frames of a walled lattice whose walls move inside a larger, fixed, non-periodic box."""
    s0 = walled_lattice(6, jitter=0.1, seed=1)
    w = s0.wall_contacts
    s0 = replace(s0, wall_contacts=WallContacts(w.particle, w.point, w.force,
                                                w.walls_of(s0.walls)), _cache={})
    big = Cell.from_bounds(-margin, 6 + margin, -margin, 6 + margin, periodic=False)
    frames = [replace(s0, cell=big, _cache={})]
    for k in range(1, n_frames):
        walls = WallBox(0.01 * k, 6 + 0.02 * k, 0.03 * k, 6 - 0.05 * k)
        frames.append(replace(_moved(s0, walls, 0.02, k, 100 * k), cell=big, _cache={}))
    return frames


def _write(tmp_path, frames, fixes=FIXES):
    tmp_path.mkdir(parents=True, exist_ok=True)
    a, c = tmp_path / "atoms.dump", tmp_path / "contacts.dump"
    write_dump_custom(a, frames, wall_fixes=fixes)
    write_dump_local(c, frames)
    return a, c


def test_walls_from_their_contact_points_give_micro_equal_box(tmp_path):
    frames = _scene()
    a, c = _write(tmp_path, frames)
    result = analyze(a, c, walls=SPEC)
    for k, inc in enumerate(result.increments):
        w0, w1 = frames[k].walls, frames[k + 1].walls
        box = np.diag([(w1.xhi - w1.xlo) / (w0.xhi - w0.xlo) - 1,
                       (w1.yhi - w1.ylo) / (w0.yhi - w0.ylo) - 1])
        np.testing.assert_allclose(np.asarray(inc.displacement_gradient), box,
                                   atol=ROUND_OFF)
        np.testing.assert_allclose(np.asarray(inc.box_displacement_gradient), box,
                                   atol=ROUND_OFF)
        assert np.abs(np.asarray(inc.wall_slip)).max() > 1e-6  # the jitter slips
    wl, w0 = frames[-1].walls, frames[0].walls
    np.testing.assert_allclose(result.deformation_gradient,
                               np.diag([(wl.xhi - wl.xlo) / (w0.xhi - w0.xlo),
                                        (wl.yhi - wl.ylo) / (w0.yhi - w0.ylo)]),
                               atol=ROUND_OFF)
    # the walls are where the contacts say, not on the dump's box
    s = read_snapshot(a, c, walls=SPEC, timestep=300)
    w_read, w_true = s.walls, frames[-1].walls
    np.testing.assert_allclose([w_read.xlo, w_read.xhi, w_read.ylo, w_read.yhi],
                               [w_true.xlo, w_true.xhi, w_true.ylo, w_true.yhi], rtol=1e-15)
    assert s.cell.lx == 12
    # the wall forces are in the stress (8) and the boundary form (4)
    from dem_strain.stress import stress_boundary, stress_internal
    f = frames[-1]
    w = f.wall_contacts
    expected = (f.contacts.force.T @ -f.contacts.branch
                + w.force.T @ (w.point - f.positions[f.index_of(w.particle)])) / f.walls.area
    np.testing.assert_allclose(np.asarray(stress_internal(s)), expected, atol=ROUND_OFF)
    np.testing.assert_allclose(np.asarray(stress_boundary(s)),
                               w.force.T @ w.point / f.walls.area, atol=ROUND_OFF)


def test_walls_mapping_from_the_api_and_the_cli_agree(tmp_path):
    import json
    a, c = _write(tmp_path, _scene(3))
    by_string = analyze(a, c, walls=SPEC).as_dict()
    by_mapping = analyze(a, c, walls=dict(zip(("xlo", "xhi", "ylo", "yhi"), FIXES))).as_dict()
    assert by_string == by_mapping
    out = tmp_path / "out.json"
    assert main(["--quiet", "analyze", "--atoms", str(a), "--contacts", str(c), "--walls",
                 SPEC, "--json", str(out)]) == 0
    record = json.loads(out.read_text())
    assert record["frames"] == by_string["frames"]
    assert "wall_slip" in record["increments"][0]
    assert record["total"]["box_deformation_gradient"]


def test_the_walled_increments_table_and_summary_carry_the_box_and_the_slip(tmp_path, capsys):
    import json
    import pandas as pd
    a, c = _write(tmp_path, _scene(4))
    out, csv = tmp_path / "out.json", tmp_path / "csv"
    assert main(["analyze", "--atoms", str(a), "--contacts", str(c), "--walls", SPEC,
                 "--json", str(out), "--csv", str(csv)]) == 0
    printed = capsys.readouterr().out
    record = json.loads(out.read_text())
    table = pd.read_csv(csv / "increments.csv")
    assert len(table) == len(record["increments"]) == 3
    for row, inc in zip(table.itertuples(), record["increments"]):
        for name, key in (("box", "box_displacement_gradient"), ("slip", "wall_slip")):
            got = [[getattr(row, f"{name}_xx"), getattr(row, f"{name}_xy")],
                   [getattr(row, f"{name}_yx"), getattr(row, f"{name}_yy")]]
            assert got == inc[key]  # %.17g: the JSON's numbers to the bit
    # the summary's box test (29): (19) against the box's own gradient, every increment
    gap = max(np.abs(np.array(i["displacement_gradient"])
                     - np.array(i["box_displacement_gradient"])).max()
              for i in record["increments"])
    assert gap < ROUND_OFF
    assert f"micro (19) vs box (29), every increment: largest |difference| {gap:.3g}," in printed
    # with the particle kinematics the difference is the slip, not the box test: not printed
    main(["analyze", "--atoms", str(a), "--contacts", str(c), "--walls", SPEC,
          "--wall-kinematics", "particle", "--json", str(tmp_path / "p.json")])
    assert "micro (19) vs box" not in capsys.readouterr().out


def test_compare_takes_the_wall_fixes_as_analyze_does(tmp_path, capsys):
    import json
    frames = _scene(3)
    a, c = _write(tmp_path, frames)
    out = tmp_path / "compare.json"
    assert main(["--quiet", "compare", "--atoms", str(a), "--contacts", str(c), "--walls",
                 SPEC, "--methods", "kruyt-rothenburg", "--json", str(out)]) == 0
    record = json.loads(out.read_text())
    assert record["reference"]["kind"] == "walls"
    micro = record["methods"]["kruyt-rothenburg"]["increments"]
    assert len(micro) == len(frames) - 1
    for k, (ref, inc) in enumerate(zip(record["reference"]["increments"], micro)):
        w0, w1 = frames[k].walls, frames[k + 1].walls
        box = np.diag([(w1.xhi - w1.xlo) / (w0.xhi - w0.xlo) - 1,
                       (w1.yhi - w1.ylo) / (w0.yhi - w0.ylo) - 1])
        # the walls located from their contacts, not the dump's (larger) box
        np.testing.assert_allclose(ref["displacement_gradient"], box, atol=ROUND_OFF)
        np.testing.assert_allclose(inc["displacement_gradient"], box, atol=ROUND_OFF)
    # a wrong mapping is refused as analyze refuses it, before any output
    bad = tmp_path / "bad.json"
    assert main(["compare", "--atoms", str(a), "--contacts", str(c), "--walls", "xlo=wxlo",
                 "--json", str(bad)]) == 2
    assert "walls" in capsys.readouterr().err and not bad.exists()


def test_particle_kinematics_is_an_option_and_differs_from_the_box_by_the_slip(tmp_path):
    a, c = _write(tmp_path, _scene(3))
    box = analyze(a, c, walls=SPEC)
    follow = analyze(a, c, walls=SPEC, wall_kinematics="particle")
    for b, f in zip(box.increments, follow.increments):
        np.testing.assert_allclose(np.asarray(f.displacement_gradient),
                                   np.asarray(b.displacement_gradient) + np.asarray(b.wall_slip),
                                   atol=ROUND_OFF)
        np.testing.assert_allclose(np.asarray(f.displacement_gradient),
                                   np.asarray(f.boundary_displacement_gradient), atol=ROUND_OFF)


def test_one_fix_may_serve_two_opposite_walls(tmp_path):
    # fix wall/gran ... xplane lo hi: one contacts array for both x walls
    frames = _scene(3)
    a, c = _write(tmp_path, frames, fixes=("wx", "wx", "wy", "wy"))
    result = analyze(a, c, walls="xlo=wx,xhi=wx,ylo=wy,yhi=wy")
    reference = analyze(*_write(tmp_path / "four", frames), walls=SPEC)
    np.testing.assert_allclose(result.deformation_gradient, reference.deformation_gradient,
                               atol=ROUND_OFF)
    with pytest.raises(InputError, match="two opposite walls only"):
        WallFixes.parse("xlo=wx,xhi=wy,ylo=wx,yhi=wy")


# -- refusals ------------------------------------------------------------------------------

def test_walls_on_dumps_without_wall_columns_is_an_error(tmp_path):
    frames = _scene(2)
    a, c = tmp_path / "a.dump", tmp_path / "c.dump"
    write_dump_custom(a, frames)
    write_dump_local(c, frames)
    with pytest.raises(InputError, match=r"a.dump, frame 0.*xlo = fix wxlo needs columns "
                       r"f_wxlo\[1\].*no wall-fix columns"):
        list(read_snapshots(a, c, walls=SPEC))
    rc = main(["analyze", "--atoms", str(a), "--contacts", str(c), "--walls", SPEC,
               "--json", str(tmp_path / "o.json")])
    assert rc == 2 and not (tmp_path / "o.json").exists()
    with pytest.raises(InputError, match="walls='box'.*no wall contacts"):
        list(read_snapshots(a, c, walls="box"))


def test_a_walled_dump_read_without_walls_warns_that_the_wall_forces_are_left_out(tmp_path):
    import warnings
    from dem_strain.errors import DemStrainWarning
    frames = _scene(3)
    a, c = _write(tmp_path, frames)
    n_touching = len(frames[0].wall_contacts)
    with pytest.warns(DemStrainWarning, match=rf"atoms.dump, frame 0, timestep 0: the dump "
                      rf"holds the wall contacts of fix wxlo, wxhi, wylo, wyhi "
                      rf"\({n_touching} touching\), but no walls were given") as record:
        free = analyze(a, c)
    assert len([w for w in record if issubclass(w.category, DemStrainWarning)]) == 1  # once
    assert free.frames[0].n_particles == frames[0].n_particles
    # with the walls: no such warning; the columns but no atom touching: none either
    with warnings.catch_warnings():
        warnings.simplefilter("error", DemStrainWarning)
        analyze(a, c, walls=SPEC)
        apart = [replace(f, wall_contacts=WallContacts(f.wall_contacts.particle[:0],
                                                       f.wall_contacts.point[:0],
                                                       f.wall_contacts.force[:0],
                                                       f.wall_contacts.wall[:0]), _cache={})
                 for f in frames]
        analyze(*_write(tmp_path / "apart", apart, fixes=FIXES))


def test_walls_box_refuses_walls_inside_the_box(tmp_path, capsys):
    a, c = _write(tmp_path, _scene(2))
    rc = main(["analyze", "--atoms", str(a), "--contacts", str(c), "--walls", "box",
               "--json", str(tmp_path / "o.json")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "frame 0" in err and "not on the box faces" in err and "--walls xlo=ID" in err
    # walls that ARE on the box faces (fix wall/gran at the box edges): accepted, the same
    frames = [replace(f, cell=Cell.from_bounds(f.walls.xlo, f.walls.xhi, f.walls.ylo,
                                               f.walls.yhi, periodic=False), _cache={})
              for f in _scene(3)]
    a, c = _write(tmp_path / "faces", frames)
    np.testing.assert_allclose(analyze(a, c, walls="box").deformation_gradient,
                               analyze(a, c, walls=SPEC).deformation_gradient, atol=ROUND_OFF)


def test_a_wall_with_no_contact_is_an_error_naming_it(tmp_path):
    frames = _scene(3)
    f = frames[2]
    w = f.wall_contacts
    keep = w.wall != 3  # nothing touches yhi at timestep 200
    frames[2] = replace(f, wall_contacts=WallContacts(w.particle[keep], w.point[keep],
                                                      w.force[keep], w.wall[keep]), _cache={})
    a, c = _write(tmp_path, frames)
    with pytest.raises(InputError, match=r"frame 2, timestep 200: wall yhi \(fix wyhi\) has no "
                       r"contact in this frame"):
        list(read_snapshots(a, c, walls=SPEC))


def test_a_wrong_wall_mapping_is_an_error(tmp_path):
    a, c = _write(tmp_path, _scene(2))
    with pytest.raises(InputError, match=r"fix wylo is given for xlo, but 6 of its contacts "
                       r"are on the ylo side"):
        list(read_snapshots(a, c, walls="xlo=wylo,xhi=wxhi,ylo=wxlo,yhi=wyhi"))
    with pytest.raises(InputError, match="no fix given for yhi"):
        list(read_snapshots(a, c, walls="xlo=wxlo,xhi=wxhi,ylo=wylo"))
    with pytest.raises(InputError, match="unknown wall 'top'"):
        list(read_snapshots(a, c, walls="xlo=wxlo,xhi=wxhi,ylo=wylo,top=wyhi"))
    # contact points that are not on one line: not a plane wall
    frames = _scene(2)
    f = frames[1]
    w = f.wall_contacts
    point = w.point.copy()
    point[np.flatnonzero(w.wall == 0)[0], 0] += 0.01
    frames[1] = replace(f, wall_contacts=WallContacts(w.particle, point, w.force, w.wall),
                        _cache={})
    a, c = _write(tmp_path / "bent", frames)
    with pytest.raises(InputError, match=r"frame 1.*wall xlo \(fix wxlo\) do not lie on one "
                       r"line x = const"):
        list(read_snapshots(a, c, walls=SPEC))


def test_every_particle_a_rattler_is_an_error(tmp_path):
    frames = _scene(2)
    f = frames[1]
    frames[1] = replace(f, contacts=replace(f.contacts, id1=f.contacts.id1[:0],
                                            id2=f.contacts.id2[:0], force=f.contacts.force[:0],
                                            branch=f.contacts.branch[:0]),
                        wall_contacts=WallContacts(np.zeros(0, int), np.zeros((0, 2)),
                                                   np.zeros((0, 2)), np.zeros(0, int)),
                        walls=f.walls, _cache={})
    with pytest.raises(NetworkError, match="every particle is a rattler"):
        analyze_snapshots(frames)
    # walls given, but no wall contacts read: refused, not 36/36 rattlers and F = I
    bare = replace(frames[0], wall_contacts=None, _cache={})
    with pytest.raises(NetworkError, match="no wall contact in a walled assembly"):
        analyze_snapshots([bare])


def analyze_snapshots(frames):
    from dem_strain.trajectory import Trajectory
    return Trajectory().compute(frames).result


def test_a_tiny_increment_far_from_the_origin_keeps_its_digits():
    """micro = box to round-off of the increment itself, not of the coordinates: a wall step
    of 2^-27 at x ~ 1000 (B1/B0 - 1 would keep only ~7 of its digits)."""
    from dem_strain.network import ContactNetwork
    from dem_strain.strain import Increment
    s0 = walled_lattice(6, jitter=0.1, seed=2)
    far = np.array([1000.0, 2000.0])
    w = s0.wall_contacts
    walls0 = WallBox(1000.0, 1006.0, 2000.0, 2006.0)
    s0 = replace(s0, positions=s0.positions + far, walls=walls0,
                 wall_contacts=WallContacts(w.particle, w.point + far, w.force,
                                            w.walls_of(s0.walls)),
                 cell=Cell.from_bounds(990, 1016, 1990, 2016, periodic=False), _cache={})
    step = 2.0 ** -27
    walls1 = WallBox(1000.0, 1006.0 + step, 2000.0 + step, 2006.0 - step)
    s1 = _moved(s0, walls1, 1e-9, 3, 1)
    inc = Increment(ContactNetwork().compute(s0)).compute(s1)
    exact = np.diag([step / 6.0, -2.0 * step / 6.0])
    theta = np.asarray(inc.displacement_gradient)
    assert np.abs(theta - exact).max() <= 1e-12 * np.abs(exact).max()
    np.testing.assert_array_equal(np.asarray(inc.box_displacement_gradient), exact)
