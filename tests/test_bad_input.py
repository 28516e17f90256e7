"""Bad input is refused cleanly: one line naming file, frame and problem; exit code 2 from the
CLI (no traceback unless --debug) and a DemStrainError from the API; no output file left.

Also here: the output side (CSV, progress bar) and box flips, which are handled, not refused.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.spatial import Delaunay

from dem_strain import analyze
from dem_strain.cli import main
from dem_strain.errors import DemStrainError, InputError, NetworkError
from dem_strain.scenes import lattice, random_periodic_network
from dem_strain.readers import read_data
from dem_strain.snapshot import Cell, Contacts, Snapshot
from dem_strain.testing import deformed, write_dumps
from dem_strain.writers import write_dump_custom, write_dump_local

GRADIENT = [[0.004, 0.01], [0.0, -0.006]]


# ---------------------------------------------------------------------------------------
# helpers: valid dumps, edited as text, run through the CLI and the API
# ---------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def valid(tmp_path_factory) -> tuple[str, str]:
    """Text of a valid three-frame dump pair (periodic, image flags, branch vectors)."""
    snaps = [random_periodic_network(40, seed=11)]
    for k in range(2):
        snaps.append(deformed(snaps[-1], GRADIENT, 0.01, seed=k, timestep=100 * (k + 1)))
    a, c = write_dumps(tmp_path_factory.mktemp("valid"), snaps)
    return a.read_text(), c.read_text()


def _frames(text: str) -> list[list[str]]:
    parts = text.split("ITEM: TIMESTEP\n")[1:]
    return [("ITEM: TIMESTEP\n" + p).splitlines() for p in parts]


def _join(frames: list[list[str]]) -> str:
    return "".join("\n".join(f) + "\n" for f in frames)


def _data_start(frame: list[str]) -> int:
    return next(i for i, ln in enumerate(frame) if ln.startswith(("ITEM: ATOMS",
                                                                   "ITEM: ENTRIES"))) + 1


def edit(text: str, frame: int, row: int, col: int, value: str) -> str:
    """Set one value of one data row of one frame."""
    frames = _frames(text)
    f = frames[frame]
    i = _data_start(f) + row
    vals = f[i].split()
    vals[col] = value
    f[i] = " ".join(vals)
    return _join(frames)


def header(text: str, old: str, new: str, frame: int = 0) -> str:
    """Replace a header line of one frame."""
    frames = _frames(text)
    f = frames[frame]
    k = f.index(old)
    f[k] = new
    return _join(frames)


class Run:
    """Run the CLI on edited dumps; check the one-line refusal and that nothing is left."""

    def __init__(self, tmp_path: Path, capsys):
        self.dir = tmp_path
        self.capsys = capsys

    def write(self, atoms: str | None, contacts: str | None) -> tuple[str, str]:
        a, c = self.dir / "atoms.dump", self.dir / "contacts.dump"
        if atoms is not None:
            a.write_text(atoms)
        if contacts is not None:
            c.write_text(contacts)
        return str(a), str(c)

    def refused(self, atoms: str | None, contacts: str | None, *fragments: str,
                extra=(), frame: int | None = None, where: str | None = None) -> str:
        a, c = self.write(atoms, contacts)
        out = self.dir / "out"
        out.mkdir(exist_ok=True)
        rc = main(["analyze", "--atoms", a, "--contacts", c, *extra,
                   "--json", str(out / "r.json"), "--csv", str(out / "csv")])
        captured = self.capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert rc == 2, captured
        assert len(lines) == 1, lines
        line = lines[0]
        assert line.startswith("dem-strain: error: ") and "Traceback" not in captured.err
        for frag in fragments:
            assert frag in line, (frag, line)
        if frame is not None:
            assert f"frame {frame}" in line, line
        if where is not None:
            assert where in line, line
        assert captured.out == ""
        leftovers = [p for p in out.rglob("*") if p.is_file()]
        assert leftovers == [], leftovers
        # the API raises the same error
        columns = next((extra[i + 1] for i, x in enumerate(extra) if x == "--columns"), None)
        with pytest.raises(DemStrainError) as info:
            analyze(a, c, columns=columns)
        assert str(info.value) in line
        return line


@pytest.fixture
def run(tmp_path, capsys) -> Run:
    return Run(tmp_path, capsys)


# ---------------------------------------------------------------------------------------
# files
# ---------------------------------------------------------------------------------------

def test_missing_file(run, valid, tmp_path):
    a, c = run.write(*valid)
    for args, name in ((["--atoms", str(tmp_path / "nope.dump"), "--contacts", c],
                        "nope.dump"),
                       (["--atoms", a, "--contacts", str(tmp_path / "gone.dump")],
                        "gone.dump")):
        assert main(["analyze", *args, "--json", str(tmp_path / "r.json")]) == 2
        err = run.capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and name in err[0] and "file not found" in err[0]
        assert not (tmp_path / "r.json").exists()


def test_folder_mixing_both_dumps_is_refused(run, valid, tmp_path):
    """A folder is read as its files; one holding the particle and the contact dump has two
    files with the same first frame: refused naming both."""
    a, _ = run.write(*valid)
    assert main(["analyze", "--atoms", a, "--contacts", str(tmp_path), "--json",
                 str(tmp_path / "r.json")]) == 2
    err = run.capsys.readouterr().err
    assert "two files hold the same frame" in err
    assert "atoms.dump" in err and "contacts.dump" in err


@pytest.mark.parametrize("which", ["atoms", "contacts"])
def test_empty_file(run, valid, which):
    a, c = valid
    atoms, contacts = ("", c) if which == "atoms" else (a, "")
    run.refused(atoms, contacts, "file is empty", where=f"{which}.dump")


@pytest.mark.parametrize("which", ["atoms", "contacts"])
def test_truncated_frame(run, valid, which):
    a, c = valid
    text = a if which == "atoms" else c
    cut = text[:text.rstrip("\n").rfind("\n", 0, len(text) - 300)]  # a few rows short
    atoms, contacts = (cut, c) if which == "atoms" else (a, cut)
    run.refused(atoms, contacts, "truncated frame", frame=2, where=f"{which}.dump")


def test_truncated_header(run, valid):
    a, c = valid
    cut = a[:a.rindex("ITEM: BOX BOUNDS") + len("ITEM: BOX BOUNDS pp pp pp\n0 6")]
    run.refused(cut, c, "atoms.dump", frame=2)


def test_garbage_row(run, valid):
    run.refused(edit(valid[0], 1, 4, 2, "0.3x"), valid[1], "non-numeric", frame=1,
                where="atoms.dump")


@pytest.mark.parametrize("use_kernel", [True, False])
@pytest.mark.parametrize("which, name", [(0, "atoms.dump"), (1, "contacts.dump")])
def test_garbage_row_is_named_by_its_own_line_and_quoted(run, valid, which, name, use_kernel):
    from dem_strain import kernel
    texts = list(valid)
    texts[which] = edit(texts[which], 1, 7, 2, "0.3x")   # a row inside the frame, not its first
    lines = texts[which].splitlines()
    no = next(i for i, ln in enumerate(lines) if "0.3x" in ln.split()) + 1
    row = lines[no - 1].strip()
    with (kernel.disabled() if not use_kernel else _nothing()):
        line = run.refused(*texts, frame=1, where=name)
    assert f": line {no}: non-numeric value '0.3x' in '{row[:80]}" in line, line
    assert ("cut" in line) == (len(row) > 80), line


def test_row_with_too_few_values(run, valid):
    frames = _frames(valid[1])
    i = _data_start(frames[0]) + 3
    frames[0][i] = " ".join(frames[0][i].split()[:4])
    run.refused(valid[0], _join(frames), "has 4 values, expected 6", frame=0)


# ---------------------------------------------------------------------------------------
# columns
# ---------------------------------------------------------------------------------------

def test_missing_required_contact_column_names_needed_and_present(run, valid):
    c = valid[1].replace("ITEM: ENTRIES id1 id2 fx fy dx dy", "ITEM: ENTRIES id1 id2 fq fy dx dy")
    line = run.refused(valid[0], c, "need columns id1 id2 fx fy dx dy", "missing fx",
                       "columns present: id1 id2 fq fy dx dy", frame=0)
    assert "contacts.dump" in line


def test_missing_positions_and_ids(run, valid):
    a = valid[0].replace("ITEM: ATOMS id type x y radius ix iy",
                         "ITEM: ATOMS id type q y radius ix iy")
    run.refused(a, valid[1], "needs positions", "columns present: id type q y radius ix iy",
                frame=0)
    a = valid[0].replace("ITEM: ATOMS id type x y radius ix iy",
                         "ITEM: ATOMS tag type x y radius ix iy")
    run.refused(a, valid[1], "needs an 'id' column", frame=0)


def test_unknown_column_in_columns(run, valid):
    run.refused(*valid, "missing fnx", "columns present", extra=["--columns", "fx=fnx+ftx"],
                frame=0)


def test_unknown_name_and_malformed_columns(run, valid):
    run.refused(*valid, "unknown column-map name 'fz'", "valid names",
                extra=["--columns", "fz=fx"])
    run.refused(*valid, "lacks '='", extra=["--columns", "fx"])
    run.refused(*valid, "cannot read column-map expression", extra=["--columns", "fx=a b"])


# ---------------------------------------------------------------------------------------
# values
# ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("col,value,fragment", [
    (2, "nan", "column 'x' has a NaN or infinite value"),
    (3, "inf", "column 'y' has a NaN or infinite value"),
    (4, "-inf", "column 'radius' has a NaN or infinite value"),
])
def test_nan_or_inf_in_atoms(run, valid, col, value, fragment):
    run.refused(edit(valid[0], 1, 5, col, value), valid[1], fragment, "line", frame=1)


@pytest.mark.parametrize("col,fragment", [(2, "fx (fx) has a NaN"), (5, "dy (dy) has a NaN")])
def test_nan_or_inf_in_contacts(run, valid, col, fragment):
    run.refused(valid[0], edit(valid[1], 2, 7, col, "nan"), fragment, frame=2)


def test_nan_in_box(run, valid):
    a = header(valid[0], "-0.5 0.5", "-0.5 nan", frame=0)
    run.refused(a, valid[1], "bad box bounds", frame=0)


def test_3d_data_nonzero_z(run, valid):
    frames = _frames(valid[0])
    for f in frames:
        s = _data_start(f)
        f[s - 1] += " z"
        for i in range(s, len(f)):
            f[i] += " 0.0"
    frames[1][_data_start(frames[1]) + 2] = frames[1][_data_start(frames[1]) + 2][:-3] + "0.25"
    run.refused(_join(frames), valid[1], "3D data", "z = 0.25", frame=1)


def test_3d_box_tilt(run, valid):
    a, c = valid
    lx = float(_frames(a)[0][5].split()[1])
    tilted = "\n".join(["ITEM: BOX BOUNDS xy xz yz pp pp pp", f"0 {lx!r} 0", f"0 {lx!r} 0.3",
                        "-0.5 0.5 0"])
    a = a.replace("ITEM: BOX BOUNDS pp pp pp\n0 " + repr(lx) + "\n0 " + repr(lx) +
                  "\n-0.5 0.5", tilted, 1)
    run.refused(a, c, "3D data", "xz=0.3", frame=0)


def test_duplicate_particle_ids(run, valid):
    first = _frames(valid[0])[0]
    dup = first[_data_start(first)].split()[0]
    run.refused(edit(valid[0], 0, 3, 0, dup), valid[1], f"duplicate particle id {dup}", frame=0)


def test_contact_naming_unknown_particle(run, valid):
    run.refused(valid[0], edit(valid[1], 1, 2, 1, "999"), "unknown particle id 999", frame=1)


def test_load_bearing_particle_missing_from_a_later_frame(run, tmp_path):
    snaps = [random_periodic_network(40, seed=11)]
    for k in range(2):
        snaps.append(deformed(snaps[-1], GRADIENT, 0.01, seed=k, timestep=100 * (k + 1)))
    last = snaps[-1]
    gone = int(snaps[1].contacts.id1[0])    # in frame 1's network, the reference of 1 -> 2
    keep = last.ids != gone
    c = last.contacts
    touching = (c.id1 != gone) & (c.id2 != gone)
    snaps[-1] = replace(last, ids=last.ids[keep], positions=last.positions[keep],
                        image=last.image[keep],
                        contacts=Contacts(c.id1[touching], c.id2[touching], c.force[touching],
                                          c.branch[touching]), _cache={})
    a, c = write_dumps(tmp_path / "gone", snaps)
    line = run.refused(a.read_text(), c.read_text(), frame=2, where="timestep 200")
    assert line.endswith(f"particle id {gone} of the reference frame's network is missing "
                         "from this frame (1 such particle)"), line


def test_non_integer_id(run, valid):
    line = run.refused(valid[0], edit(valid[1], 0, 2, 0, "3.5"), "contact id1", frame=0)
    assert line.endswith("is not an integer (3.5)"), line   # a plain number, no numpy repr


@pytest.mark.parametrize("which, what", [(0, "atom id"), (1, "contact id1")])
def test_id_beyond_2_to_the_53_says_so(run, valid, which, what):
    texts = list(valid)
    texts[which] = edit(texts[which], 0, 2, 0, str(2 ** 60 + 1))
    no = next(i for i, ln in enumerate(texts[which].splitlines())
              if ln.startswith(f"{2 ** 60 + 1} ")) + 1
    line = run.refused(*texts, frame=0)
    assert line.endswith(f"{what} on line {no} is beyond 2^53 (read as {float(2 ** 60)!r}), which "
                         "dem-strain cannot read exactly"), line
    assert "np." not in line


@pytest.mark.parametrize("reverse", [False, True])
def test_duplicate_contacts(run, valid, reverse):
    frames = _frames(valid[1])
    f = frames[1]
    s = _data_start(f)
    row = f[s + 4].split()
    if reverse:  # the same contact seen from the other particle: force and branch flip
        row = [row[1], row[0]] + [repr(-float(v)) for v in row[2:]]
    f.insert(s + 4, " ".join(row))
    f[3] = str(int(f[3]) + 1)
    run.refused(valid[0], _join(frames), "duplicate contact between particles", frame=1)


def test_branch_vector_not_matching_positions(run, valid):
    frames = _frames(valid[1])
    f = frames[0]
    i = _data_start(f) + 6
    vals = f[i].split()
    vals[4] = repr(float(vals[4]) + 0.3)
    f[i] = " ".join(vals)
    run.refused(valid[0], _join(frames), f"branch vector of contact {vals[0]}-{vals[1]}",
                "does not match the positions", frame=0)


def test_zero_and_negative_cell_area(run, valid):
    a = valid[0]
    lx = _frames(a)[0][5]
    zero = header(a, lx, "0 0", frame=0)
    run.refused(zero, valid[1], "zero or negative area", frame=0, where="atoms.dump")
    tri = _frames(a)[1][5].split()                   # triclinic: xlo_b xhi_b xy
    neg = header(a, " ".join(tri), " ".join([tri[1], tri[0], tri[2]]), frame=1)
    run.refused(neg, valid[1], "zero or negative area", frame=1)


# ---------------------------------------------------------------------------------------
# the network
# ---------------------------------------------------------------------------------------

def _dumps_of(run: Run, snaps: list[Snapshot]) -> tuple[str, str]:
    write_dump_custom(run.dir / "atoms.dump", snaps)
    write_dump_local(run.dir / "contacts.dump", snaps)
    return (run.dir / "atoms.dump").read_text(), (run.dir / "contacts.dump").read_text()


def test_non_planar_graph_names_two_crossing_contacts(run):
    s = random_periodic_network(50, seed=2)
    c = s.contacts
    # a contact from particle 1 to the nearest particle it does not touch: it must cross
    near = set(c.id2[c.id1 == 1]) | set(c.id1[c.id2 == 1]) | {1}
    d = np.linalg.norm(s.positions - s.positions[0], axis=1)
    far = next(int(k) + 1 for k in np.argsort(d) if int(k) + 1 not in near)
    extra = Contacts(np.r_[c.id1, 1], np.r_[c.id2, far], np.zeros((len(c) + 1, 2)),
                     np.r_[c.branch, [s.positions[0] - s.positions[far - 1]]])
    bad = replace(s, contacts=extra, _cache={}).validated()
    line = run.refused(*_dumps_of(run, [bad]), "contacts cross", frame=0)
    import re
    m = re.search(r"contacts (\d+)-(\d+) and (\d+)-(\d+) cross", line)
    assert m, line
    assert {1, far} in ({int(m[1]), int(m[2])}, {int(m[3]), int(m[4])})


def test_network_that_does_not_percolate_on_the_torus(run):
    # a strip: the square lattice without the bonds that close it in y
    sq = lattice("square", 6, 6)
    c = sq.contacts
    i1, i2 = sq.contact_indices()
    keep = np.abs(sq.positions[i1, 1] - sq.positions[i2, 1]) < 2
    strip = replace(sq, contacts=Contacts(c.id1[keep], c.id2[keep], c.force[keep],
                                          c.branch[keep]), _cache={}).validated()
    run.refused(*_dumps_of(run, [strip]), "does not percolate", frame=0)


def test_isolated_patch_on_the_torus_does_not_percolate(run):
    rng = np.random.default_rng(0)
    pos = 3 + 4 * rng.random((30, 2))
    s = Delaunay(pos).simplices
    e = np.unique(np.sort(np.concatenate([s[:, [0, 1]], s[:, [1, 2]], s[:, [2, 0]]]), axis=1),
                  axis=0)
    patch = Snapshot(Cell((0, 0), ((10, 0), (0, 10))), np.arange(1, 31), pos,
                     Contacts(e[:, 0] + 1, e[:, 1] + 1, np.zeros((len(e), 2)),
                              pos[e[:, 0]] - pos[e[:, 1]]),
                     image=np.zeros((30, 2), np.int64)).validated()
    line = run.refused(*_dumps_of(run, [patch]), "does not percolate", "isolated patch",
                       frame=0)
    assert "contacts cross" not in line


def test_too_few_load_bearing_particles(run):
    s = random_periodic_network(20, seed=1)
    lonely = replace(s, contacts=Contacts.empty(), _cache={}).validated()
    run.refused(*_dumps_of(run, [lonely]), "every particle is a rattler", frame=0)


# ---------------------------------------------------------------------------------------
# the two dumps do not match
# ---------------------------------------------------------------------------------------

def test_timesteps_do_not_match(run, valid):
    c = valid[1].replace("ITEM: TIMESTEP\n100\n", "ITEM: TIMESTEP\n150\n")
    run.refused(valid[0], c, "timestep 100 is in", "but not in", frame=1)


def test_one_dump_has_fewer_frames(run, valid):
    c = valid[1][:valid[1].index("ITEM: TIMESTEP\n200")]
    run.refused(valid[0], c, "timestep 200 is in", "atoms.dump", "contacts.dump", frame=2)


def test_boxes_do_not_match(run, valid):
    tri = _frames(valid[1])[1][5].split()
    wider = " ".join([tri[0], repr(float(tri[1]) + 0.5), tri[2]])
    run.refused(valid[0], header(valid[1], " ".join(tri), wider, frame=1), "box differs",
                frame=1)


def test_debug_shows_the_traceback(run, valid):
    a, c = run.write(valid[0], "")
    with pytest.raises(InputError, match="file is empty"):
        main(["--debug", "analyze", "--atoms", a, "--contacts", c, "--json",
              str(run.dir / "r.json")])


def test_analyze_needs_an_output(run, valid):
    a, c = run.write(*valid)
    assert main(["analyze", "--atoms", a, "--contacts", c]) == 2
    assert "--json FILE and/or --csv DIR" in run.capsys.readouterr().err


def test_failed_run_keeps_the_previous_output_intact(run, valid):
    a, c = run.write(*valid)
    out = run.dir / "r.json"
    assert main(["--quiet", "analyze", "--atoms", a, "--contacts", c, "--json", str(out)]) == 0
    before = out.read_text()
    run.write(None, valid[1][:len(valid[1]) // 2])
    assert main(["--quiet", "analyze", "--atoms", a, "--contacts", c, "--json", str(out)]) == 2
    assert out.read_text() == before
    assert [p.name for p in run.dir.iterdir() if p.name.startswith(".")] == []


# ---------------------------------------------------------------------------------------
# data files (read by the API and by `dem-strain moduli --data`)
# ---------------------------------------------------------------------------------------

DATA = """LAMMPS data file

3 atoms
1 atom types
0 10 xlo xhi
0 10 ylo yhi
-0.5 0.5 zlo zhi

Atoms # sphere

1 1 1.0 1.0 1.0 1.0 0.0
2 1 1.0 1.0 2.0 1.0 0.0
3 1 1.0 1.0 1.5 2.0 0.0
"""


@pytest.mark.parametrize("text,fragment", [
    (DATA.replace("3 atoms", "3 atomz"), "line 3: unknown header keyword 'atomz'"),
    (DATA.replace("3 atoms", "4 atoms"), "has 3 rows, header says 4 atoms"),
    (DATA.replace("1.5 2.0 0.0", "1.5 2.0 0.7"), "3D data"),
    (DATA.replace("0 10 xlo xhi", "10 0 xlo xhi"), "zero or negative area"),
    (DATA.replace("2 1 1.0 1.0 2.0", "1 1 1.0 1.0 2.0"), "duplicate atom id 1"),
    (DATA.replace("1.5 2.0 0.0", "1.5 2.0"), "line 13"),
    (DATA.replace("Atoms # sphere", "Atoms # ellipsoid"), "not supported"),
    ("", "file is empty"),
])
def test_malformed_data_file(tmp_path, capsys, text, fragment):
    path = tmp_path / "bad.data"
    path.write_text(text)
    with pytest.raises(InputError, match="bad.data") as info:
        read_data(path)
    assert fragment in str(info.value)
    pytest.importorskip("dem_strain.moduli.api")
    out = tmp_path / "m.json"
    rc = main(["moduli", "--data", str(path), "--kn", "1", "--kt", "0.5", "--solver",
               "theory", "--json", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "bad.data" in err[0] and fragment in err[0]
    assert not out.exists()


# ---------------------------------------------------------------------------------------
# box flips: handled by re-expressing the cell (snapshot.continue_cell), not refused
# ---------------------------------------------------------------------------------------

def _flip(snap: Snapshot, k: int) -> Snapshot:
    """What LAMMPS writes after flipping the box: xy -> xy - k lx, image flags rewritten so
    the unwrapped positions stay put, positions re-wrapped into the new cell."""
    m = snap.cell.matrix.copy()
    m[0, 1] -= k * snap.cell.lx
    cell = Cell(snap.cell.origin, m, periodic=True)
    X = snap.unwrapped
    s = cell.fractional(X)
    img = np.floor(s).astype(np.int64)
    x = cell.cartesian(s - img)
    i1, i2 = snap.contact_indices()
    branch = snap.contacts.branch  # the physical x1 - x2 of the interacting image: unchanged
    return replace(snap, cell=cell, positions=x, image=img,
                   contacts=Contacts(snap.contacts.id1, snap.contacts.id2,
                                     snap.contacts.force, branch), _cache={}).validated()


def _sheared_with_flips(image_flags: bool, rate: float = 0.3):
    s = random_periodic_network(60, seed=5)
    grad = [[0.0, rate], [0.0, 0.0]]       # 0.3 ly of tilt per frame: flips every 2nd
    snaps = [s]
    for k in range(4):
        snaps.append(deformed(snaps[-1], grad, 0.01, seed=k, timestep=100 * (k + 1)))
    flipped = []
    for s in snaps:
        k = int(np.rint(s.cell.xy / s.cell.lx))  # LAMMPS keeps |xy| <= lx / 2
        f = _flip(s, k) if k else s
        flipped.append(f if image_flags else replace(f, image=None, _cache={}))
    return snaps, flipped


@pytest.mark.parametrize("image_flags", [True, False])
def test_box_flip_is_handled_by_re_expressing_the_cell(tmp_path, image_flags):
    snaps, flipped = _sheared_with_flips(image_flags)
    xy = [s.cell.xy for s in flipped]
    assert max(abs(np.diff(xy))) > 0.5 * flipped[0].cell.lx    # the dumps do flip
    a, c = write_dumps(tmp_path, flipped)
    if not image_flags:  # the writer always writes image flags: drop the columns
        for p in (a,):
            txt = p.read_text().replace("radius ix iy", "radius")
            lines = [" ".join(ln.split()[:5]) if ln[:1].isdigit() and len(ln.split()) == 7
                     else ln for ln in txt.splitlines()]
            p.write_text("\n".join(lines) + "\n")
    result = analyze(a, c)
    for inc in result.increments:
        np.testing.assert_allclose(inc.displacement_gradient, [[0, 0.3], [0, 0]], atol=1e-12)
        np.testing.assert_allclose(inc.boundary_displacement_gradient, [[0, 0.3], [0, 0]],
                                   atol=1e-12)
    F = result.deformation_gradient
    np.testing.assert_allclose(F, snaps[-1].cell.matrix @ np.linalg.inv(snaps[0].cell.matrix),
                               atol=1e-12)
    # the summary's box test: (19) against the cell's own H1 H0^-1 - I, across the flips
    assert result.largest_micro_minus_box() < 1e-12
    assert result.largest_micro_minus_box(relative=True) < 1e-12 / 0.3


@pytest.mark.parametrize("rate, image_flags, warned", [(0.3, False, False), (0.4, False, True),
                                                       (0.4, True, False)])
def test_a_tilt_change_too_large_to_tell_from_a_flip_without_image_flags_warns(
        rate, image_flags, warned):
    import warnings
    from dem_strain.errors import DemStrainWarning
    from dem_strain.trajectory import Trajectory
    snaps, flipped = _sheared_with_flips(image_flags, rate)
    assert abs(snaps[1].cell.ly - snaps[0].cell.lx) < 1e-12  # the tilt per frame: rate lx
    if image_flags:  # the first frame's too (its particles in the cell: zero)
        flipped = [f if f.image is not None
                   else replace(f, image=np.zeros((f.n_particles, 2), np.int64), _cache={})
                   for f in flipped]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = Trajectory().compute(flipped).result
    ours = [str(w.message) for w in caught if issubclass(w.category, DemStrainWarning)]
    if warned:  # every increment: 0.4 lx is less than twice as far from -0.6 lx
        assert len(ours) == len(result.increments)
        assert all("tilt xy changed by +0.400 of its length lx" in m
                   and "flip cannot be told from a tilt change of -0.600" in m for m in ours)
        assert ours[0].startswith("timestep 100: ")  # where: the first increment
    else:
        assert not ours
    for inc in result.increments:  # below half a cell the nearer choice is still right
        np.testing.assert_allclose(inc.displacement_gradient, [[0, rate], [0, 0]], atol=1e-12)


def test_box_flip_found_whatever_the_row_order():
    """continue_cell matches the sampled particles by id: the current frame's rows in
    another order give the same cell (and the same rows give it without id lookups)."""
    from dem_strain.snapshot import continue_cell
    _, flipped = _sheared_with_flips(True)
    rng = np.random.default_rng(8)
    jumps = 0
    for a, b in zip(flipped, flipped[1:]):
        want = continue_cell(a, b)
        jumps += want is not b
        perm = rng.permutation(b.n_particles)
        moved = replace(b, ids=b.ids[perm], positions=b.positions[perm], image=b.image[perm],
                        radii=None if b.radii is None else b.radii[perm], _cache={})
        got = continue_cell(a, moved)
        assert np.array_equal(got.cell.matrix, want.cell.matrix)
        assert np.array_equal(got.unwrapped[np.argsort(got.ids)],
                              want.unwrapped[np.argsort(want.ids)])
    assert jumps > 0  # the flips were re-expressed


@pytest.mark.lammps
def test_lammps_box_flip_keeps_unwrapped_positions_and_is_handled(tmp_path):
    """LAMMPS fact (measured): with ``flip yes`` the tilt jumps by lx and the image flags are
    rewritten so unwrapped positions are continuous. The increments across the flip equal
    the continuous cell deformation, at round-off."""
    from dem_strain.protocols import LammpsRun, deck_path
    from dem_strain.readers import read_dump_custom
    out = tmp_path / "p"
    with LammpsRun(deck_path("prepare"), {"N": 150, "seed": 12345, "compress_steps": 15000,
                                          "relax_steps": 5000, "out": out}):
        pass
    run = LammpsRun(deck_path("shear"), {"restart": f"{out}.restart", "steps": 0,
                                         "gammadot": 2.0, "rotation": 0})
    run.commands("unfix load\nfix load all deform 1 xy erate 2.0 remap v flip yes")
    run.run(1500, analyze_every=100, dump_every=100, dump_dir=tmp_path / "d")
    run.close()
    frames = list(read_dump_custom(tmp_path / "d" / "atoms.dump"))
    xy = np.array([f.cell.xy for f in frames])
    lx = frames[0].cell.lx
    jumps = np.flatnonzero(np.abs(np.diff(xy)) > 0.5 * lx)
    assert len(jumps) == 1                                    # it flipped once
    k = jumps[0]
    step = np.abs(frames[k + 1].unwrapped - frames[k].unwrapped).max()
    assert step < 0.1 * lx                                    # unwrapped positions continuous
    result = analyze(tmp_path / "d" / "atoms.dump", tmp_path / "d" / "contacts.dump")
    shear = [np.asarray(i.displacement_gradient)[0, 1] for i in result.increments]
    cont = xy.copy()
    cont[k + 1:] += lx                                        # the tilt without the flip
    ly = frames[0].cell.ly
    np.testing.assert_allclose(shear, np.diff(cont) / ly, rtol=0, atol=1e-12)
    for inc in result.increments:
        np.testing.assert_allclose(inc.displacement_gradient,
                                   inc.boundary_displacement_gradient, atol=1e-12)


# ---------------------------------------------------------------------------------------
# output: CSV and progress
# ---------------------------------------------------------------------------------------

def test_csv_output(run, valid):
    a, c = run.write(*valid)
    out = run.dir / "csv"
    assert main(["--quiet", "analyze", "--atoms", a, "--contacts", c, "--csv", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["contacts.csv", "frames.csv",
                                                     "increments.csv", "particles.csv"]
    particles = pd.read_csv(out / "particles.csv")
    assert list(particles.columns) == ["from", "to", "id", "x", "y", "t_xx", "t_xy", "t_yx",
                                       "t_yy", "volumetric", "shear"]
    assert len(particles) == 2 * 40
    frames = pd.read_csv(out / "frames.csv")
    incs = pd.read_csv(out / "increments.csv")
    contacts = pd.read_csv(out / "contacts.csv")
    assert list(frames["timestep"]) == [0, 100, 200]
    np.testing.assert_allclose(incs[["t_xx", "t_xy", "t_yx", "t_yy"]].to_numpy(),
                               np.tile(np.ravel(GRADIENT), (2, 1)), atol=1e-12)
    assert sorted(set(contacts["from"])) == [0, 100]
    api = analyze(a, c, keep_contacts=True).contacts_table()
    pd.testing.assert_frame_equal(contacts, api, check_dtype=False, rtol=0, atol=0)


def test_progress_bar_only_on_request_or_a_terminal(run, valid):
    a, c = run.write(*valid)
    analyze(a, c, progress=True)
    assert "frame" in run.capsys.readouterr().err          # tqdm drew on stderr
    analyze(a, c)                                          # capsys is not a terminal
    assert run.capsys.readouterr().err == ""
    assert main(["--quiet", "analyze", "--atoms", a, "--contacts", c, "--json",
                 str(run.dir / "r.json")]) == 0
    captured = run.capsys.readouterr()
    assert captured.err == "" and captured.out == ""
    assert json.loads((run.dir / "r.json").read_text())["frames"]


def test_progress_bar_when_stderr_is_a_terminal(run, valid, monkeypatch):
    import sys
    a, c = run.write(*valid)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    assert main(["analyze", "--atoms", a, "--contacts", c, "--json",
                 str(run.dir / "r.json")]) == 0
    assert "frame" in run.capsys.readouterr().err
    assert main(["--quiet", "analyze", "--atoms", a, "--contacts", c, "--json",
                 str(run.dir / "r.json")]) == 0
    assert run.capsys.readouterr().err == ""


def test_network_errors_from_the_api_are_network_errors():
    s = lattice("square", 4, 4)
    c = s.contacts
    keep = np.arange(len(c)) % 2 == 0
    with pytest.raises(NetworkError):
        from dem_strain import ContactNetwork
        ContactNetwork().compute(replace(s, contacts=Contacts(c.id1[keep], c.id2[keep],
                                                              c.force[keep], c.branch[keep]),
                                         _cache={}).validated())


def test_unwritable_outputs_are_one_line_errors(run, valid, tmp_path):
    a, c = run.write(*valid)
    folder = tmp_path / "taken"
    folder.mkdir()
    assert main(["analyze", "--atoms", a, "--contacts", c, "--json", str(folder)]) == 2
    err = run.capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(folder) in err[0] and "Is a directory" in err[0]
    assert list(folder.iterdir()) == [] and not list(tmp_path.glob(".taken.*"))
    assert main(["analyze", "--atoms", a, "--contacts", c, "--csv", a]) == 2  # a file
    err = run.capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    with pytest.raises(InputError, match="is a folder"):  # refused before any work
        main(["--debug", "analyze", "--atoms", a, "--contacts", c, "--json", str(folder)])


def test_interrupted_analysis_keeps_every_finished_frame(run, valid, monkeypatch):
    import dem_strain.trajectory as trajectory
    a, c = run.write(*valid)
    real = trajectory.analyze_frame
    calls = []

    def interrupt_third(snapshot, network, index, **known):
        calls.append(index)
        if index == 2:
            raise KeyboardInterrupt
        return real(snapshot, network, index, **known)
    monkeypatch.setattr(trajectory, "analyze_frame", interrupt_third)
    out, csv = run.dir / "r.json", run.dir / "csv"
    assert main(["--quiet", "analyze", "--atoms", a, "--contacts", c, "--json", str(out),
                 "--csv", str(csv)]) == 130
    assert "interrupted (SIGINT): wrote the 2 finished frame(s)" in run.capsys.readouterr().err
    data = json.loads(out.read_text())
    assert data["interrupted"] is True
    assert [f["timestep"] for f in data["frames"]] == [0, 100]
    assert [(i["from"], i["to"]) for i in data["increments"]] == [(0, 100)]
    contacts = pd.read_csv(csv / "contacts.csv")
    assert set(contacts["from"]) == {0} and len(pd.read_csv(csv / "frames.csv")) == 2
    assert not [p for p in run.dir.rglob(".*.tmp")]


def test_finite_values_whose_sum_overflows_pass_and_a_nan_among_them_does_not():
    """validated() checks finiteness by a sum first: an overflowing sum of finite forces is
    not an error, a NaN or an infinity among them is."""
    snap = lattice("triangular", 4, 4)
    c = snap.contacts
    big = np.full_like(c.force, 1e308)
    replace(snap, contacts=Contacts(c.id1, c.id2, big, c.branch), _cache={}).validated()
    for bad in (np.nan, np.inf):
        f = big.copy()
        f[3, 1] = bad
        with pytest.raises(InputError, match="contact forces contain NaN or infinite"):
            replace(snap, contacts=Contacts(c.id1, c.id2, f, c.branch), _cache={}).validated()


# ---------------------------------------------------------------------------------------
# validated(like=): what depends on the ids alone is taken over from the frame before
# ---------------------------------------------------------------------------------------

def _shuffled(snap: Snapshot, seed: int) -> Snapshot:
    """``snap`` with its contact rows in another order and half of them listed id2-id1 (no
    longer canonical: the duplicate check has to run)."""
    rng = np.random.default_rng(seed)
    c = snap.contacts
    order = rng.permutation(len(c))
    swap = rng.random(len(c)) < 0.5
    id1 = np.where(swap, c.id2, c.id1)[order]
    id2 = np.where(swap, c.id1, c.id2)[order]
    sign = np.where(swap, -1.0, 1.0)[:, None]
    return replace(snap, contacts=Contacts(id1, id2, (sign * c.force)[order],
                                           (sign * c.branch)[order]), _cache={})


@pytest.mark.parametrize("use_kernel", [True, False])
def test_validated_like_the_frame_before_takes_over_only_what_holds(use_kernel):
    from dem_strain import kernel
    first = _shuffled(random_periodic_network(80, seed=3), seed=1)
    later = deformed(first, GRADIENT, 0.01, seed=2, timestep=100)
    with (kernel.disabled() if not use_kernel else _nothing()):
        first.validated()
        fresh = replace(later, _cache={}).validated()
        taken = replace(later, _cache={}).validated(like=first)
        # the same ids and pairs: the rows are the frame before's; the same numbers anyway
        assert taken._cache["contact_indices"] is first._cache["contact_indices"]
        for a, b in zip(taken.contact_indices(), fresh.contact_indices()):
            assert np.array_equal(a, b)
        assert np.array_equal(taken.contact_shifts(), fresh.contact_shifts())
        assert taken._cache.get("pairs_unique") == fresh._cache.get("pairs_unique") \
            == (True if use_kernel else None)
        # other contacts (one dropped): the id table only
        c = later.contacts
        fewer = replace(later, contacts=Contacts(c.id1[1:], c.id2[1:], c.force[1:],
                                                 c.branch[1:]), _cache={}).validated(like=first)
        assert fewer._cache["contact_indices"] is not first._cache["contact_indices"]
        assert np.array_equal(fewer.contact_indices()[0], fresh.contact_indices()[0][1:])
        # other ids (rows in another order): nothing
        perm = np.random.default_rng(4).permutation(later.n_particles)
        moved = replace(later, ids=later.ids[perm], positions=later.positions[perm],
                        image=None if later.image is None else later.image[perm],
                        radii=None if later.radii is None else later.radii[perm],
                        _cache={}).validated(like=first)
        assert moved._cache.get("id_table") is not first._cache.get("id_table") or \
            first._cache.get("id_table") is None
        i1, i2 = moved.contact_indices()
        assert np.array_equal(moved.ids[i1], c.id1) and np.array_equal(moved.ids[i2], c.id2)


def test_validated_like_a_frame_with_a_repeated_pair_still_finds_a_duplicate():
    """A pair joined through two images (a small cell) is no duplicate; when the next frame
    gives both the same image, it is, whatever the frame before was."""
    snap = random_periodic_network(30, seed=7)
    c, H = snap.contacts, snap.cell.matrix
    twice = Contacts(np.r_[c.id1, c.id1[0]], np.r_[c.id2, c.id2[0]],
                     np.vstack([c.force, c.force[:1]]),
                     np.vstack([c.branch, c.branch[:1] - H[:, 0]]))
    first = replace(snap, contacts=twice, _cache={}).validated()
    assert not first._cache.get("pairs_unique")
    dup = Contacts(twice.id1, twice.id2, twice.force, np.vstack([c.branch, c.branch[:1]]))
    with pytest.raises(InputError, match="duplicate contact"):
        replace(snap, contacts=dup, _cache={}).validated(like=first)


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False
