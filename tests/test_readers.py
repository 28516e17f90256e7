"""Tests of the LAMMPS readers: dump custom, dump local, column maps, pairing, data files."""

from __future__ import annotations

import gzip
from dataclasses import replace
import os

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from dem_strain.errors import InputError
from dem_strain.readers import (ColumnMap, read_data, read_dump_custom, read_dump_local,
                                read_snapshot, read_snapshots)
from dem_strain.readers import _io
from dem_strain.snapshot import Cell, WallBox

# ---------------------------------------------------------------------------------------
# Fixture writers: files as LAMMPS writes them
# ---------------------------------------------------------------------------------------


def _fmt(v) -> str:
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return repr(float(v))


def box_lines(cell: Cell, flags="pp pp pp", zlo=-0.5, zhi=0.5) -> list[str]:
    """BOX BOUNDS item: orthogonal bounds, or the triclinic bounding box plus tilts."""
    xlo, ylo = (float(v) for v in cell.origin)
    xhi, yhi = xlo + cell.lx, ylo + cell.ly
    xy, zlo, zhi = cell.xy, float(zlo), float(zhi)
    if xy == 0.0:
        return [f"ITEM: BOX BOUNDS {flags}", f"{xlo!r} {xhi!r}", f"{ylo!r} {yhi!r}",
                f"{zlo!r} {zhi!r}"]
    return [f"ITEM: BOX BOUNDS xy xz yz {flags}",
            f"{xlo + min(0.0, xy)!r} {xhi + max(0.0, xy)!r} {xy!r}",
            f"{ylo!r} {yhi!r} 0.0", f"{zlo!r} {zhi!r} 0.0"]


def dump_custom_text(frames, names, cell_of=None, flags="pp pp pp") -> str:
    """frames: list of (timestep, cell, rows) with rows a (N, len(names)) array."""
    out = []
    for ts, cell, rows in frames:
        out += ["ITEM: TIMESTEP", str(ts), "ITEM: NUMBER OF ATOMS", str(len(rows))]
        out += box_lines(cell, flags)
        out.append("ITEM: ATOMS " + " ".join(names))
        # LAMMPS dump custom ends each row with a space
        out += [" ".join(_fmt(v) if n not in ("id", "type", "ix", "iy") else str(int(v))
                         for n, v in zip(names, row)) + " " for row in rows]
    return "\n".join(out) + "\n"


def dump_local_text(frames, names, flags="pp pp pp") -> str:
    out = []
    for ts, cell, rows in frames:
        out += ["ITEM: TIMESTEP", str(ts), "ITEM: NUMBER OF ENTRIES", str(len(rows))]
        out += box_lines(cell, flags)
        out.append("ITEM: ENTRIES " + " ".join(names))
        out += [" ".join(_fmt(v) for v in row) + " " for row in rows]
    return "\n".join(out) + "\n"


def write(path, text: str, gz: bool = False):
    if gz:
        with gzip.open(path, "wt") as f:
            f.write(text)
    else:
        path.write_text(text)
    return path


def square_system(n_side=4, spacing=1.0, shift=(0.0, 0.0)):
    """A square lattice of touching disks in a periodic square cell, and its contacts."""
    ids = np.arange(1, n_side * n_side + 1)
    i, j = np.meshgrid(np.arange(n_side), np.arange(n_side), indexing="ij")
    pos = np.column_stack([i.ravel(), j.ravel()]) * spacing + 0.5 * spacing + shift
    cell = Cell.from_bounds(shift[0], shift[0] + n_side * spacing, shift[1],
                            shift[1] + n_side * spacing)
    pairs = []
    for a in range(n_side):
        for b in range(n_side):
            p = a * n_side + b
            pairs.append((p, ((a + 1) % n_side) * n_side + b))
            pairs.append((p, a * n_side + (b + 1) % n_side))
    pairs = np.array(pairs)
    sep = pos[pairs[:, 0]] - pos[pairs[:, 1]]
    sep -= np.rint(sep / (n_side * spacing)) * n_side * spacing  # minimum image
    return cell, ids, pos, ids[pairs[:, 0]], ids[pairs[:, 1]], sep


@pytest.fixture
def system_files(tmp_path):
    """Two-frame atoms + contacts dumps of the square lattice (timesteps 0 and 100)."""
    cell, ids, pos, i1, i2, sep = square_system()
    rng = np.random.default_rng(1)
    frames_a, frames_c = [], []
    for ts in (0, 100):
        rows = np.column_stack([ids, np.ones_like(ids), pos, np.zeros(len(ids)),
                                np.full(len(ids), 0.5)])
        frames_a.append((ts, cell, rows))
        f = rng.normal(size=(len(i1), 4))
        frames_c.append((ts, cell, np.column_stack([i1, i2, f, sep])))
    a = write(tmp_path / "atoms.dump", dump_custom_text(frames_a,
                                                        ["id", "type", "x", "y", "z", "radius"]))
    c = write(tmp_path / "pairs.dump", dump_local_text(
        frames_c, ["c_pr[1]", "c_pr[2]", "c_pl[1]", "c_pl[2]", "c_pl[3]", "c_pl[4]",
                   "c_pl[5]", "c_pl[6]"]))
    return a, c, frames_c


GRANULAR_MAP = ("id1=c_pr[1],id2=c_pr[2],fx=c_pl[1]+c_pl[3],fy=c_pl[2]+c_pl[4],"
                "dx=c_pl[5],dy=c_pl[6]")


# ---------------------------------------------------------------------------------------
# dump custom
# ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("gz", [False, True])
def test_dump_custom_multi_frame(tmp_path, gz):
    cell = Cell.from_bounds(0, 10, -2, 6)
    rows0 = np.array([[1, 1, 1.5, 2.5, 0.0, 1.0], [2, 2, 3.25, -1.0, 0.0, 0.6]])
    rows1 = rows0.copy()
    rows1[:, 2] += 0.125
    path = write(tmp_path / ("a.dump.gz" if gz else "a.dump"),
                 dump_custom_text([(0, cell, rows0), (50, cell, rows1)],
                                  ["id", "type", "x", "y", "z", "diameter"]), gz=gz)
    frames = list(read_dump_custom(path))
    assert [f.timestep for f in frames] == [0, 50]
    assert [f.frame for f in frames] == [0, 1]
    assert frames[1].source == str(path)
    np.testing.assert_array_equal(frames[0].ids, [1, 2])
    np.testing.assert_array_equal(frames[0].types, [1, 2])
    np.testing.assert_array_equal(frames[1].positions, rows1[:, 2:4])
    np.testing.assert_array_equal(frames[0].radii, [0.5, 0.3])  # diameter / 2
    assert frames[0].image is None and frames[0].cell.periodic
    np.testing.assert_array_equal(frames[0].cell.origin, [0, -2])


@pytest.mark.parametrize("trailing_space", [False, True])
def test_single_frame_file_parsed_from_its_path_equals_the_buffer_path(tmp_path, monkeypatch,
                                                                     trailing_space):
    # A file of one frame is parsed by pandas from the path (FileRows); the same frame
    # followed by another is parsed from a buffer: identical arrays, and the reader really
    # took each route.
    rng = np.random.default_rng(1)
    cell = Cell.from_bounds(0, 10, 0, 10)
    rows = np.column_stack([np.arange(1, 301), np.ones(300), rng.random((300, 2)) * 10,
                            np.zeros(300), np.full(300, 0.5)])
    names = ["id", "type", "x", "y", "z", "radius"]
    text = dump_custom_text([(0, cell, rows)], names)  # rows end in a space, as LAMMPS's
    if not trailing_space:
        text = "".join(line.rstrip() + "\n" for line in text.splitlines())
    one = write(tmp_path / "one.dump", text)
    two = write(tmp_path / "two.dump", text + dump_custom_text([(7, cell, rows)], names))
    seen = []
    real = _io._parse_single_spaced
    monkeypatch.setattr(_io, "_parse_single_spaced",
                        lambda block, ncols: seen.append(type(block).__name__) or
                        real(block, ncols))
    a = next(iter(read_dump_custom(one)))
    b = next(iter(read_dump_custom(two)))
    assert seen == ["FileRows", "bytearray"]
    np.testing.assert_array_equal(a.positions, rows[:, 2:4])
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.ids, b.ids)


def test_single_frame_file_errors_name_the_file_line(tmp_path):
    cell = Cell.from_bounds(0, 10, 0, 10)
    rows = np.column_stack([np.arange(1, 6), np.ones(5), np.arange(5.0), np.arange(5.0),
                            np.zeros(5), np.full(5, 0.5)])
    text = dump_custom_text([(0, cell, rows)], ["id", "type", "x", "y", "z", "radius"])
    lines = text.splitlines()
    bad_last = write(tmp_path / "last.dump", "\n".join(lines[:-1] + [lines[-1] + " 9"]) + "\n")
    with pytest.raises(InputError, match=r"line 14 has 7 values, expected 6"):
        list(read_dump_custom(bad_last))
    lines[11] = lines[11].replace("2", "x", 1)
    bad_mid = write(tmp_path / "mid.dump", "\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"non-numeric|line 12"):
        list(read_dump_custom(bad_mid))


def test_triclinic_bounds_hand_computed(tmp_path):
    # Cell xlo=1, xhi=11, ylo=0, yhi=8, xy=-3: LAMMPS writes xlo_bound = 1 + min(0, -3) = -2,
    # xhi_bound = 11 + max(0, -3) = 11.
    text = ("ITEM: TIMESTEP\n7\nITEM: NUMBER OF ATOMS\n1\n"
            "ITEM: BOX BOUNDS xy xz yz pp pp pp\n-2 11 -3\n0 8 0\n-0.5 0.5 0\n"
            "ITEM: ATOMS id xs ys\n1 0.5 0.25\n")
    f = next(read_dump_custom(write(tmp_path / "t.dump", text)))
    np.testing.assert_allclose(f.cell.origin, [1, 0])
    np.testing.assert_allclose(f.cell.matrix, [[10, -3], [0, 8]])
    # x = origin + H s = (1 + 5 - 0.75, 2)
    np.testing.assert_allclose(f.positions, [[5.25, 2.0]])
    # positive tilt: xhi_bound = xhi + xy
    text2 = text.replace("-2 11 -3", "1 13 2")
    f2 = next(read_dump_custom(write(tmp_path / "t2.dump", text2)))
    np.testing.assert_allclose(f2.cell.matrix, [[10, 2], [0, 8]])


def test_position_forms_agree(tmp_path):
    """x+ix, xs+ix, xu, xsu all give the same unwrapped positions in a triclinic cell."""
    rng = np.random.default_rng(3)
    cell = Cell.from_bounds(-1.0, 4.0, 2.0, 6.0, xy=1.5)
    n = 50
    s = rng.random((n, 2))
    image = rng.integers(-3, 4, size=(n, 2))
    x = cell.cartesian(s)
    xu = x + cell.shift(image)
    su = s + image
    ids = np.arange(1, n + 1)
    variants = {
        "x y ix iy": np.column_stack([ids, x, image]),
        "xs ys ix iy": np.column_stack([ids, s, image]),
        "xu yu": np.column_stack([ids, xu]),
        "xsu ysu": np.column_stack([ids, su]),
    }
    for k, (cols, rows) in enumerate(variants.items()):
        path = write(tmp_path / f"v{k}.dump",
                     dump_custom_text([(0, cell, rows)], ["id"] + cols.split()))
        f = next(read_dump_custom(path))
        np.testing.assert_allclose(f.unwrapped, xu, rtol=0, atol=1e-12, err_msg=cols)
        assert f.image is not None
        # positions are inside the cell for the unwrapped forms
        if "u" in cols:
            fr = f.cell.fractional(f.positions)
            assert np.all(fr > -1e-12) and np.all(fr < 1 + 1e-12)


def test_any_column_order(tmp_path):
    cell = Cell.from_bounds(0, 5, 0, 5)
    names = ["radius", "y", "vx", "id", "x", "type"]
    rows = np.array([[0.4, 1.0, 9.0, 7, 2.0, 3], [0.2, 3.0, 8.0, 5, 4.0, 1]])
    text = dump_custom_text([(0, cell, rows)], names)
    # dump_modify units yes / time yes add these items before the timestep
    text = "ITEM: UNITS\nlj\nITEM: TIME\n0.25\n" + text
    f = next(read_dump_custom(write(tmp_path / "o.dump", text)))
    np.testing.assert_array_equal(f.ids, [7, 5])
    np.testing.assert_array_equal(f.positions, [[2.0, 1.0], [4.0, 3.0]])
    np.testing.assert_array_equal(f.radii, [0.4, 0.2])
    np.testing.assert_array_equal(f.columns["vx"], [9.0, 8.0])


def test_streaming_across_chunk_boundaries(tmp_path, monkeypatch):
    """Tiny read chunks (frames straddle them) give exactly the same frames."""
    rng = np.random.default_rng(5)
    cell = Cell.from_bounds(0, 10, 0, 10, xy=0.7)
    frames = [(ts, cell, np.column_stack([np.arange(1, n + 1), rng.random((n, 2)) * 9,
                                          rng.integers(-2, 3, (n, 2))]))
              for ts, n in ((0, 30), (10, 1), (20, 57), (30, 3))]
    for gz in (False, True):
        path = write(tmp_path / f"s{gz}.dump",
                     dump_custom_text(frames, ["id", "x", "y", "ix", "iy"]), gz=gz)
        ref = list(read_dump_custom(path))
        for chunk in (7, 64, 1000):
            monkeypatch.setattr(_io, "CHUNK", chunk)
            got = list(read_dump_custom(path))
            assert [g.timestep for g in got] == [0, 10, 20, 30]
            for g, r, (_, _, rows) in zip(got, ref, frames):
                np.testing.assert_array_equal(g.positions, r.positions)
                np.testing.assert_array_equal(g.positions, rows[:, 1:3])
                np.testing.assert_array_equal(g.image, rows[:, 3:5])
        monkeypatch.setattr(_io, "CHUNK", 1 << 22)


def test_a_frame_header_is_read_in_a_small_first_read(tmp_path):
    """A frame that is the rest of its file is mapped, not read: the header's read must not
    pull (and fault in a buffer for) a whole CHUNK; later reads grow to CHUNK."""
    n = 200_000  # ~9 MB of rows: the first reads, up to CHUNK, do not reach its end
    cell = Cell.from_bounds(0, 10, 0, 10)
    rows = np.column_stack([np.arange(1, n + 1), np.full((n, 2), 1.2345678901234567)])
    path = write(tmp_path / "big.dump", dump_custom_text([(0, cell, rows)], ["id", "x", "y"]))
    with _io.ByteReader(path) as reader:
        for _ in range(9):  # the header
            reader.readline()
        assert reader._raw.tell() <= _io.FIRST_CHUNK
        sizes = [len(reader._read_chunk()) for _ in range(6)]
    assert sizes == [min(_io.CHUNK, _io.FIRST_CHUNK << k) for k in range(1, 7)]
    f = next(read_dump_custom(path))
    np.testing.assert_array_equal(f.ids, rows[:, 0])


def test_crlf_line_endings(tmp_path, system_files):
    apath, cpath, _ = system_files
    a = tmp_path / "crlf_a.dump"
    c = tmp_path / "crlf_c.dump"
    a.write_bytes(apath.read_bytes().replace(b"\n", b"\r\n"))
    c.write_bytes(cpath.read_bytes().replace(b"\n", b"\r\n"))
    ref = list(read_snapshots(apath, cpath, columns=GRANULAR_MAP))
    got = list(read_snapshots(a, c, columns=GRANULAR_MAP))
    for r, g in zip(ref, got):
        np.testing.assert_array_equal(r.positions, g.positions)
        np.testing.assert_array_equal(r.contacts.force, g.contacts.force)
    d = tmp_path / "crlf.data"
    d.write_bytes(SPHERE_DATA.encode().replace(b"\n", b"\r\n"))
    np.testing.assert_array_equal(read_data(d).ids, [1, 3, 2])


def test_timestep_selection_skips_frames(tmp_path):
    cell = Cell.from_bounds(0, 1, 0, 1)
    rows = np.array([[1, 0.5, 0.5]])
    frames = [(t, cell, rows) for t in (0, 5, 10)]
    path = write(tmp_path / "a.dump", dump_custom_text(frames, ["id", "x", "y"]))
    got = list(read_dump_custom(path, timesteps={5, 10}))
    assert [(g.timestep, g.frame) for g in got] == [(5, 1), (10, 2)]


def test_walled_box_nonperiodic(tmp_path):
    cell = Cell.from_bounds(0, 4, 0, 3)
    path = write(tmp_path / "w.dump", dump_custom_text(
        [(0, cell, np.array([[1, 1.0, 1.0], [2, 2.0, 2.0]]))], ["id", "xu", "yu"],
    ), ).parent / "w.dump"
    path.write_text(path.read_text().replace("pp pp pp", "fm fm pp"))
    f = next(read_dump_custom(path))
    assert not f.cell.periodic
    assert f.image is None  # no images in a bounded box
    mixed = write(tmp_path / "m.dump", path.read_text().replace("fm fm pp", "pp fm pp"))
    with pytest.raises(InputError, match="periodic in one direction"):
        next(read_dump_custom(mixed))


# ---------------------------------------------------------------------------------------
# dump local and column maps
# ---------------------------------------------------------------------------------------

def test_dump_local_zero_entries_and_names(tmp_path):
    cell = Cell.from_bounds(0, 1, 0, 1)
    names = ["index", "c_pr[1]", "c_pr[2]", "fx", "fy"]
    frames = [(0, cell, np.array([[1, 1, 2, 0.5, -0.5], [2, 2, 3, 1.0, 2.0]])),
              (1, cell, np.zeros((0, 5))),
              (2, cell, np.array([[1, 3, 1, 4.0, 5.0]]))]
    path = write(tmp_path / "l.dump.gz", dump_local_text(frames, names), gz=True)
    got = list(read_dump_local(path))
    assert [g.n_entries for g in got] == [2, 0, 1]
    assert got[1]["c_pr[1]"].shape == (0,)
    assert got[1].names == names
    np.testing.assert_array_equal(got[0]["fy"], [-0.5, 2.0])
    sub = list(read_dump_local(path, columns=["fx"]))
    assert sub[2].names == ["fx"]
    with pytest.raises(InputError, match=r"missing nope.*present: index c_pr\[1\]"):
        next(read_dump_local(path, columns=["fx", "nope"]))
    # an empty frame gives empty contacts through a column map
    c = ColumnMap.parse("id1=c_pr[1],id2=c_pr[2]").apply(got[1])
    assert len(c) == 0 and c.branch is None


def test_column_map_sums_and_defaults(tmp_path, system_files):
    _, cpath, frames_c = system_files
    frame = next(read_dump_local(cpath))
    cm = ColumnMap.parse(GRANULAR_MAP)
    c = cm.apply(frame)
    rows = frames_c[0][2]
    np.testing.assert_array_equal(c.id1, rows[:, 0].astype(np.int64))
    assert c.id1.dtype == np.int64
    np.testing.assert_allclose(c.force, rows[:, 2:4] + rows[:, 4:6], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(c.branch, rows[:, 6:8])
    # signed terms and the mapping form
    cm2 = ColumnMap.from_mapping({"id1": "c_pr[2]", "id2": "c_pr[1]",
                                  "fx": ["c_pl[1]", "c_pl[3]"], "fy": "-c_pl[2] - c_pl[4]"})
    c2 = cm2.apply(frame)
    np.testing.assert_allclose(c2.force[:, 1], -(rows[:, 3] + rows[:, 5]))
    assert c2.branch is None  # no dx dy columns in the file, none mapped
    # the default map reads same-named columns, dx dy when present
    cell = Cell.from_bounds(0, 1, 0, 1)
    p = write(tmp_path / "d.dump", dump_local_text(
        [(0, cell, np.array([[1, 2, 0.1, 0.2, 0.3, 0.4]]))],
        ["id2", "id1", "dx", "fy", "fx", "dy"]))
    c3 = ColumnMap.coerce(None).apply(next(read_dump_local(p)))
    assert (c3.id1[0], c3.id2[0]) == (2, 1)
    np.testing.assert_array_equal(c3.force, [[0.3, 0.2]])
    np.testing.assert_array_equal(c3.branch, [[0.1, 0.4]])


def test_column_map_errors(tmp_path, system_files):
    _, cpath, _ = system_files
    frame = next(read_dump_local(cpath))
    with pytest.raises(InputError, match="unknown column-map name 'fz'.*id1, id2, fx, fy"):
        ColumnMap.parse("id1=c_pr[1],fz=c_pl[1]")
    with pytest.raises(InputError, match="lacks '='"):
        ColumnMap.parse("id1")
    with pytest.raises(InputError) as e:
        ColumnMap.parse("id1=c_pr[1],id2=c_pr[2],fx=fnx+ftx,fy=c_pl[2]").apply(frame)
    msg = str(e.value)
    assert "pairs.dump" in msg and "frame 0" in msg and "missing fnx ftx" in msg
    assert "present: c_pr[1] c_pr[2] c_pl[1]" in msg
    # non-integer ids
    cell = Cell.from_bounds(0, 1, 0, 1)
    p = write(tmp_path / "bad.dump", dump_local_text(
        [(0, cell, np.array([[1.5, 2, 0.1, 0.2]]))], ["id1", "id2", "fx", "fy"]))
    with pytest.raises(InputError, match="bad.dump.*id1.*not an integer"):
        ColumnMap.default().apply(next(read_dump_local(p)))
    p2 = write(tmp_path / "nan.dump", dump_local_text(
        [(0, cell, np.array([[1, 2, np.nan, 0.2]]))], ["id1", "id2", "fx", "fy"]))
    with pytest.raises(InputError, match="nan.dump.*fx.*NaN"):
        ColumnMap.default().apply(next(read_dump_local(p2)))


# ---------------------------------------------------------------------------------------
# Snapshots: pairing by timestep
# ---------------------------------------------------------------------------------------

def test_read_snapshots_pairs_by_timestep(system_files):
    apath, cpath, frames_c = system_files
    snaps = list(read_snapshots(apath, cpath, columns=GRANULAR_MAP))
    assert [(s.frame, s.timestep) for s in snaps] == [(0, 0), (1, 100)]
    s = snaps[1]
    assert str(apath) in s.source and str(cpath) in s.source
    assert s.n_particles == 16 and s.n_contacts == 32
    np.testing.assert_allclose(s.contacts.force, frames_c[1][2][:, 2:4] + frames_c[1][2][:, 4:6])
    # branch vectors consistent with positions (validated() checked them)
    np.testing.assert_allclose(s.branch_vectors(), -s.contacts.branch, atol=1e-12)
    one = read_snapshot(apath, cpath, columns=GRANULAR_MAP, timestep=100)
    assert one.timestep == 100 and one.frame == 1
    with pytest.raises(InputError, match="no frame with timestep 55"):
        read_snapshot(apath, cpath, columns=GRANULAR_MAP, timestep=55)


def test_read_snapshots_timestep_mismatch(tmp_path, system_files):
    apath, cpath, _ = system_files
    other = write(tmp_path / "late.dump", cpath.read_text().replace(
        "ITEM: TIMESTEP\n100\n", "ITEM: TIMESTEP\n200\n"))
    it = read_snapshots(apath, other, columns=GRANULAR_MAP)
    next(it)
    with pytest.raises(InputError) as e:
        next(it)
    msg = str(e.value)
    assert "timestep 100" in msg and "atoms.dump" in msg and "late.dump" in msg
    # one file with an extra frame
    text = cpath.read_text()
    extra = write(tmp_path / "extra.dump", text + text.split("ITEM: TIMESTEP\n100\n")[0]
                  .replace("ITEM: TIMESTEP\n0\n", "ITEM: TIMESTEP\n300\n"))
    with pytest.raises(InputError, match="timestep 300 is in .*extra.dump but not in .*atoms"):
        list(read_snapshots(apath, extra, columns=GRANULAR_MAP))


def test_snapshot_validation_errors_carry_location(tmp_path, system_files):
    apath, cpath, _ = system_files
    bad = write(tmp_path / "unknown.dump", cpath.read_text().replace(
        "ITEM: ENTRIES c_pr[1]", "ITEM: ENTRIES c_pr[1]", 1))
    text = bad.read_text().split("\n")
    k = text.index("ITEM: ENTRIES c_pr[1] c_pr[2] c_pl[1] c_pl[2] c_pl[3] c_pl[4] "
                   "c_pl[5] c_pl[6]")
    fields = text[k + 1].split()
    fields[0] = "99"
    text[k + 1] = " ".join(fields)
    bad.write_text("\n".join(text))
    with pytest.raises(InputError) as e:
        list(read_snapshots(apath, bad, columns=GRANULAR_MAP))
    msg = str(e.value)
    assert "unknown.dump" in msg and "frame 0" in msg and "unknown particle id 99" in msg


def test_duplicate_atom_ids_rejected(tmp_path, system_files):
    apath, cpath, _ = system_files
    dup = write(tmp_path / "dup.dump", apath.read_text().replace("\n2 1 ", "\n1 1 "))
    with pytest.raises(InputError, match="dup.dump.*frame 0.*duplicate particle id 1"):
        list(read_snapshots(dup, cpath, columns=GRANULAR_MAP))


def test_walls_from_box(tmp_path):
    cell = Cell.from_bounds(0, 4, 0, 2)
    # fix wx wall/gran ... xplane EDGE EDGE contacts: the walls are the box faces
    atoms = np.array([[1, 1.0, 1.0, 1.0, 1, 2.5, 0.1, 0, 0.0, 1.0, 0, 1.0],
                      [2, 3.0, 1.0, 1.0, 1, -1.5, 0.0, 0, 4.0, 1.0, 0, 1.0]])
    a = write(tmp_path / "a.dump", dump_custom_text(
        [(0, cell, atoms)], ["id", "x", "y", "radius"] + [f"f_wx[{k}]" for k in range(1, 9)],
        flags="fm fm pp"))
    c = write(tmp_path / "c.dump", dump_local_text(
        [(0, cell, np.array([[1, 2, -1.0, 0.0, -2.0, 0.0]]))],
        ["id1", "id2", "fx", "fy", "dx", "dy"], flags="fm fm pp"))
    s = read_snapshot(a, c, walls="box")
    assert s.walls == WallBox(0, 4, 0, 2) and not s.cell.periodic
    np.testing.assert_array_equal(s.wall_contacts.wall, [0, 1])
    np.testing.assert_array_equal(s.wall_contacts.force, [[2.5, 0.1], [-1.5, 0.0]])
    s2 = read_snapshot(a, c, walls=lambda f: WallBox(-1, 5, -1, 3))
    assert s2.area == 24


# ---------------------------------------------------------------------------------------
# Bad input: always InputError with the file name
# ---------------------------------------------------------------------------------------

def _good_dump(cell=None):
    cell = cell or Cell.from_bounds(0, 10, 0, 10)
    rows = np.array([[1, 1.0, 1.0, 0.0, 0.5], [2, 2.0, 2.0, 0.0, 0.5],
                     [3, 3.0, 3.0, 0.0, 0.5]])
    return dump_custom_text([(0, cell, rows), (10, cell, rows)],
                            ["id", "x", "y", "z", "radius"])


@pytest.mark.parametrize("case, pattern", [
    ("missing", "file not found"),
    ("empty", "empty"),
    ("truncated_eof", "truncated frame: file ends after 2 of the 3 atoms the header promised"),
    ("truncated_item", "truncated frame: header says 4 atoms, found 3"),
    ("cut_header", "truncated frame"),
    ("no_positions", "needs positions.*present: id xx yy z radius"),
    ("no_id", "needs an 'id' column"),
    ("nan", "'x' has a NaN or infinite value on line"),
    ("inf", "'radius' has a NaN or infinite value"),
    ("z3d", "3D data"),
    ("text", "non-numeric value"),
    ("extra_field", "has 6 values, expected 5"),
    ("short_last", "has 4 values, expected 5"),
    ("general_tri", "general triclinic"),
    ("local_file", "dump local"),
    ("not_dump", "expected an 'ITEM:' line"),
    ("bad_gzip", "cannot read file"),
])
def test_bad_dump_custom(tmp_path, case, pattern):
    good = _good_dump()
    lines = good.split("\n")
    path = tmp_path / f"{case}.dump"
    if case == "missing":
        pass
    elif case == "empty":
        path.write_text("")
    elif case == "truncated_eof":
        path.write_text("\n".join(lines[:-2]) + "\n")
    elif case == "truncated_item":
        path.write_text(good.replace("NUMBER OF ATOMS\n3", "NUMBER OF ATOMS\n4", 1))
    elif case == "cut_header":
        path.write_text("\n".join(lines[:13 + 5]) + "\n")
    elif case == "no_positions":
        path.write_text(good.replace("id x y z radius", "id xx yy z radius"))
    elif case == "no_id":
        path.write_text(good.replace("id x y z radius", "ident x y z radius"))
    elif case == "nan":
        path.write_text(good.replace("\n2 2.0", "\n2 nan"))
    elif case == "inf":
        path.write_text(good.replace("0.0 0.5 \n2", "0.0 inf \n2", 1))
    elif case == "z3d":
        path.write_text(good.replace("\n2 2.0 2.0 0.0", "\n2 2.0 2.0 0.3"))
    elif case == "text":
        path.write_text(good.replace("\n2 2.0", "\n2 abc"))
    elif case == "extra_field":
        path.write_text(good.replace("\n2 2.0 2.0 0.0 0.5", "\n2 2.0 2.0 0.0 0.5 7"))
    elif case == "short_last":
        path.write_text(good[:good.rstrip().rfind(" ")] + "\n")
    elif case == "general_tri":
        path.write_text(good.replace("BOX BOUNDS pp pp pp", "BOX BOUNDS abc origin pp pp pp"))
    elif case == "local_file":
        path.write_text(good.replace("NUMBER OF ATOMS", "NUMBER OF ENTRIES"))
    elif case == "not_dump":
        path.write_text("3\nAtoms\n1 0 0 0\n")
    elif case == "bad_gzip":
        path.write_bytes(gzip.compress(good.encode())[:40])
    with pytest.raises(InputError, match=pattern) as e:
        list(read_dump_custom(path))
    assert path.name in str(e.value)


def test_bad_dump_local(tmp_path):
    cell = Cell.from_bounds(0, 1, 0, 1)
    good = dump_local_text([(0, cell, np.array([[1, 2, 0.1, 0.2], [2, 3, 0.1, 0.2]]))],
                           ["id1", "id2", "fx", "fy"])
    p = write(tmp_path / "trunc.dump", good.replace("ENTRIES\n2", "ENTRIES\n3"))
    with pytest.raises(InputError, match="trunc.dump.*after 2 of the 3 entries the header promised"):
        list(read_dump_local(p))
    p = write(tmp_path / "atoms.dump", good.replace("NUMBER OF ENTRIES", "NUMBER OF ATOMS"))
    with pytest.raises(InputError, match="atoms.dump.*dump custom"):
        list(read_dump_local(p))
    p = write(tmp_path / "nonames.dump", good.replace("ITEM: ENTRIES id1 id2 fx fy",
                                                      "ITEM: ENTRIES"))
    with pytest.raises(InputError, match="names no columns"):
        list(read_dump_local(p))
    f = next(read_dump_local(p, names=["id1", "id2", "fx", "fy"]))
    np.testing.assert_array_equal(f["id2"], [2, 3])
    with pytest.raises(InputError, match="nonames.dump.*no column 'dx'"):
        f["dx"]


# ---------------------------------------------------------------------------------------
# Data files
# ---------------------------------------------------------------------------------------

SPHERE_DATA = """LAMMPS data file via write_data, version 22 Jul 2025, timestep = 1200, units = si

3 atoms
2 atom types

2.0 12.0 xlo xhi
-1.0 7.0 ylo yhi
-0.5 0.5 zlo zhi
1.5 0 0 xy xz yz

Atoms # sphere

1 1 1.0 2500 3.0 0.5 0 0 0 0
3 2 0.8 2500 5.5 6.0 0 -1 2 0
2 1 1.2 2500 11.0 3.0 0 0 0 0

Velocities

1 0.1 0.2 0 0 0 0.5
2 0 0 0 0 0 0
3 -0.1 0.3 0 0 0 -1

Masses

1 3.0 # big
2 1.5
"""

BPM_DATA = """LAMMPS data file

4 atoms
4 bonds
1 atom types
1 bond types

0 2 xlo xhi
0 2 ylo yhi
-0.5 0.5 zlo zhi

Masses

1 1.0

Pair Coeffs # granular

1 hertz/material 1e5 0.1 0.3 tangential linear_history 1.0 0.0 0.1

Atoms # bpm/sphere

1 1 1 1.0 1.0 0.5 0.5 0.0
2 1 1 1.0 1.0 1.5 0.5 0.0
3 1 1 1.0 1.0 0.5 1.5 0.0
4 1 1 1.0 1.0 1.5 1.5 0.0

Bonds

1 1 1 2
2 1 2 4
3 1 4 3
4 1 3 1
"""


def test_data_file_sphere_triclinic(tmp_path):
    d = read_data(write(tmp_path / "s.data", SPHERE_DATA))
    assert d.atom_style == "sphere" and d.timestep == 1200
    np.testing.assert_allclose(d.cell.origin, [2.0, -1.0])
    np.testing.assert_allclose(d.cell.matrix, [[10.0, 1.5], [0.0, 8.0]])
    assert d.cell.periodic
    np.testing.assert_array_equal(d.ids, [1, 3, 2])
    np.testing.assert_array_equal(d.types, [1, 2, 1])
    np.testing.assert_allclose(d.radii, [0.5, 0.4, 0.6])
    np.testing.assert_array_equal(d.image, [[0, 0], [-1, 2], [0, 0]])
    np.testing.assert_allclose(d.positions[1], [5.5, 6.0])
    # velocities follow the Atoms row order (ids 1, 3, 2)
    np.testing.assert_allclose(d.velocities, [[0.1, 0.2], [-0.1, 0.3], [0, 0]])
    np.testing.assert_allclose(d.omega, [0.5, -1, 0])
    assert d.masses == {1: 3.0, 2: 1.5}
    s = d.snapshot()
    assert s.n_contacts == 0 and s.source == str(tmp_path / "s.data")
    assert not read_data(tmp_path / "s.data", periodic=False).cell.periodic


def test_data_file_bpm_bonds_gz_and_inferred_style(tmp_path):
    d = read_data(write(tmp_path / "b.data.gz", BPM_DATA, gz=True))
    assert d.atom_style == "bpm/sphere"
    np.testing.assert_array_equal(d.molecule, [1, 1, 1, 1])
    np.testing.assert_array_equal(d.bonds, [[1, 2], [2, 4], [4, 3], [3, 1]])
    assert d.bonds.dtype == np.int64
    np.testing.assert_array_equal(d.bond_types, [1, 1, 1, 1])
    assert d.counts["bonds"] == 4 and d.image is None
    s = d.snapshot()
    assert s.n_contacts == 4
    np.testing.assert_allclose(np.abs(s.branch_vectors()).sum(axis=1), 1.0)
    # without the style comment: 8 columns are bpm/sphere, 10 are sphere
    d2 = read_data(write(tmp_path / "n.data", BPM_DATA.replace("Atoms # bpm/sphere", "Atoms")))
    assert d2.atom_style == "bpm/sphere"
    d3 = read_data(write(tmp_path / "n3.data", SPHERE_DATA.replace("Atoms # sphere", "Atoms")))
    assert d3.atom_style == "sphere"
    amb = SPHERE_DATA.replace("Atoms # sphere", "Atoms").replace(" 0 0 0 0\n", " 0 0 0\n") \
        .replace(" 0 -1 2 0\n", " 0 -1 2\n")
    with pytest.raises(InputError, match="amb.data.*9 columns.*cannot tell"):
        read_data(write(tmp_path / "amb.data", amb))


@pytest.mark.parametrize("case, pattern", [
    ("count", "section Atoms .* has 3 rows, header says 4 atoms"),
    ("columns", "line 14 has 9 values, expected 10"),
    ("z", "3D data"),
    ("header", "line 4: cannot read header line"),
    ("no_atoms", "no Atoms section"),
    ("bond_atom", "Bonds .* unknown atom id 9"),
    ("bonds_missing", "no Bonds section"),
    ("general", "general triclinic"),
    ("nan", "NaN"),
    ("style", "atom style 'full'"),
    ("empty", "empty"),
    ("missing", "not found"),
])
def test_bad_data_file(tmp_path, case, pattern):
    text = SPHERE_DATA
    if case == "count":
        text = text.replace("3 atoms", "4 atoms")
    elif case == "columns":
        text = text.replace("3 2 0.8 2500 5.5 6.0 0 -1 2 0", "3 2 0.8 2500 5.5 6.0 0 -1 2")
    elif case == "z":
        text = text.replace("5.5 6.0 0 -1", "5.5 6.0 0.25 -1")
    elif case == "header":
        text = text.replace("2 atom types", "2 atom types extra")
        text = text.replace("2 atom types extra", "two atom types")
    elif case == "no_atoms":
        text = text.split("Atoms # sphere")[0]
    elif case == "bond_atom":
        text = BPM_DATA.replace("4 1 3 1\n", "4 1 3 9\n")
    elif case == "bonds_missing":
        text = BPM_DATA.split("Bonds\n\n")[0]
    elif case == "general":
        text = text.replace("1.5 0 0 xy xz yz", "1 0 0 avec")
    elif case == "nan":
        text = text.replace("5.5 6.0", "nan 6.0")
    elif case == "style":
        text = text.replace("# sphere", "# full")
    elif case == "empty":
        text = ""
    path = tmp_path / f"{case}.data"
    if case != "missing":
        path.write_text(text)
    with pytest.raises(InputError, match=pattern) as e:
        read_data(path)
    assert path.name in str(e.value)


# ---------------------------------------------------------------------------------------
# Real LAMMPS output
# ---------------------------------------------------------------------------------------

@pytest.mark.lammps
def test_real_lammps_dumps(tmp_path):
    """A tiny 2D granular run: read its dumps back and check against the LAMMPS arrays."""
    import ctypes
    import sys
    lib = os.path.join(sys.prefix, "lib", "libmpi.so.12")
    if os.path.exists(lib):
        ctypes.CDLL(lib, ctypes.RTLD_GLOBAL)
    lammps_mod = pytest.importorskip("lammps")
    lmp = lammps_mod.lammps(cmdargs=["-log", "none", "-screen", "none"])
    try:
        atoms_path = tmp_path / "atoms.dump.gz"
        pairs_path = tmp_path / "pairs.dump"
        data_path = tmp_path / "final.data"
        lmp.commands_string(f"""
            units si
            dimension 2
            atom_style sphere
            boundary p p p
            comm_modify vel yes
            lattice sq 1.0
            region box prism 0 6 0 6 -0.5 0.5 0.3 0 0
            create_box 1 box
            create_atoms 1 box
            set type 1 diameter 1.05
            set type 1 density 1.0
            displace_atoms all random 0.02 0.02 0 4821 units box
            pair_style granular
            pair_coeff * * hooke 1000.0 0.5 tangential linear_history 500.0 0.5 0.5
            compute pr all property/local patom1 patom2 cutoff radius
            compute pl all pair/local fx fy p1 p2 p10 p11 cutoff radius
            fix 1 all nve/sphere
            fix 2 all enforce2d
            timestep 0.001
            dump a all custom 5 {atoms_path} id type x y z ix iy radius
            dump b all local 5 {pairs_path} c_pr[1] c_pr[2] &
                 c_pl[1] c_pl[2] c_pl[3] c_pl[4] c_pl[5] c_pl[6]
            dump_modify a sort id format float %.17g
            dump_modify b format float %.17g
            run 10
            write_data {data_path}
        """)
    finally:
        lmp.close()
    snaps = list(read_snapshots(atoms_path, pairs_path, columns=GRANULAR_MAP))
    assert [s.timestep for s in snaps] == [0, 5, 10]
    s = snaps[-1]
    assert s.n_particles == 36 and s.n_contacts > 0
    assert abs(s.cell.xy - 0.3) < 1e-12
    # branch vectors from LAMMPS agree with positions + image shifts (checked in validated)
    np.testing.assert_allclose(s.branch_vectors(), -s.contacts.branch, atol=1e-9)
    d = read_data(data_path)
    assert d.atom_style == "sphere" and d.n_atoms == 36
    order = np.argsort(d.ids)
    np.testing.assert_allclose(d.positions[order], s.positions, atol=1e-9)


@pytest.mark.lammps
def test_real_lammps_bpm_data_file(tmp_path):
    """write_data of bonded bpm/sphere disks in a tilted cell reads back with its bonds."""
    import ctypes
    import sys
    lib = os.path.join(sys.prefix, "lib", "libmpi.so.12")
    if os.path.exists(lib):
        ctypes.CDLL(lib, ctypes.RTLD_GLOBAL)
    lammps_mod = pytest.importorskip("lammps")
    lmp = lammps_mod.lammps(cmdargs=["-log", "none", "-screen", "none"])
    data_path = tmp_path / "bpm.data"
    try:
        lmp.commands_string(f"""
            units si
            dimension 2
            atom_style bpm/sphere
            boundary p p p
            comm_modify vel yes
            lattice hex 1.0
            region box prism 0 4 0 3 -0.5 0.5 0.5 0 0
            create_box 1 box bond/types 1 extra/bond/per/atom 6 extra/special/per/atom 20
            create_atoms 1 box
            set type 1 diameter 1.0
            set type 1 density 1.0
            special_bonds lj/coul 0 1 1
            bond_style bpm/rotational break no smooth no
            bond_coeff 1 1000 500 0 0 1 1 1 1 0 0 0 0
            pair_style bpm/spring
            pair_coeff * * 1.0 1.0 1.0
            neighbor 0.5 bin
            create_bonds many all all 1 0.0 1.1
            write_data {data_path}
        """)
        nbonds = lmp.extract_global("nbonds")
        natoms = lmp.get_natoms()
    finally:
        lmp.close()
    d = read_data(data_path)
    assert d.atom_style == "bpm/sphere" and d.n_atoms == natoms
    assert len(d.bonds) == nbonds
    assert abs(d.cell.xy - 0.5) < 1e-12
    s = d.snapshot()
    lengths = np.linalg.norm(s.branch_vectors(), axis=1)
    assert lengths.max() <= 1.1 + 1e-12


@settings(max_examples=40, deadline=None)
@given(sizes=st.lists(st.integers(0, 40), min_size=1, max_size=4),
       xy=st.sampled_from([0.0, 0.4, -1.3]), chunk=st.sampled_from([16, 100, 1 << 22]),
       gz=st.booleans(), perm_seed=st.integers(0, 1000))
def test_round_trip_property(tmp_path_factory, sizes, xy, chunk, gz, perm_seed):
    """Random frames, column orders, tilts, read-chunk sizes: read back exactly."""
    rng = np.random.default_rng(perm_seed)
    cell = Cell.from_bounds(-2.0, 3.0, 1.0, 4.5, xy=xy)
    names = ["id", "type", "x", "y", "ix", "iy", "diameter"]
    order = rng.permutation(len(names))
    frames = []
    for k, n in enumerate(sizes):
        n = max(n, 1)
        rows = np.column_stack([rng.permutation(n) + 1, rng.integers(1, 3, n),
                                cell.cartesian(rng.random((n, 2))),
                                rng.integers(-5, 6, (n, 2)), rng.random(n) + 0.1])
        frames.append((10 * k, cell, rows[:, order]))
    path = tmp_path_factory.mktemp("rt") / ("f.dump.gz" if gz else "f.dump")
    write(path, dump_custom_text(frames, [names[i] for i in order]), gz=gz)
    old = _io.CHUNK
    _io.CHUNK = chunk
    try:
        got = list(read_dump_custom(path))
    finally:
        _io.CHUNK = old
    assert [g.timestep for g in got] == [f[0] for f in frames]
    inv = np.argsort(order)
    for g, (_, _, rows) in zip(got, frames):
        rows = rows[:, inv]
        np.testing.assert_array_equal(g.ids, rows[:, 0])
        np.testing.assert_array_equal(g.positions, rows[:, 2:4])
        np.testing.assert_array_equal(g.image, rows[:, 4:6])
        np.testing.assert_array_equal(g.radii, rows[:, 6] / 2)
        np.testing.assert_allclose(g.cell.matrix, cell.matrix, rtol=1e-15)


@pytest.mark.parametrize("gz", [False, True])
def test_named_pipes_are_read_once(tmp_path, gz):
    # `--atoms <(zcat atoms.dump.gz)`: a pipe can be read only once, so the reader must not
    # reopen it to sniff for gzip (it used to hang), nor map or seek it.
    import threading
    cell = Cell.from_bounds(0, 10, 0, 10)
    rows = np.array([[1, 1, 1.5, 2.5, 0.0, 0.5], [2, 1, 3.25, 1.0, 0.0, 0.5]])
    text = dump_custom_text([(0, cell, rows), (5, cell, rows)],
                            ["id", "type", "x", "y", "z", "radius"]).encode()
    data = gzip.compress(text) if gz else text
    fifo = tmp_path / "atoms.pipe"
    os.mkfifo(fifo)

    def feed():
        with open(fifo, "wb") as fh:
            fh.write(data)

    writer = threading.Thread(target=feed, daemon=True)
    writer.start()
    frames = list(read_dump_custom(fifo))
    writer.join(timeout=10)
    assert [f.timestep for f in frames] == [0, 5]
    np.testing.assert_array_equal(frames[1].positions, rows[:, 2:4])


# ---------------------------------------------------------------------------------------
# file sets: globs, lists, folders in time order (the LAMMPS versions: test_dropin.py)
# ---------------------------------------------------------------------------------------

def _per_frame_files(folder, steps=(0, 2, 10, 100)):
    from dem_strain.scenes import random_periodic_network
    from dem_strain.testing import deformed
    from dem_strain.writers import write_dump_custom, write_dump_local
    snaps = [random_periodic_network(30, seed=3)]
    for t in steps[1:]:
        snaps.append(deformed(snaps[-1], [[0.001, 0.002], [0.0, -0.001]], 0.005, seed=t,
                              timestep=t))
    for s in snaps:  # the gzip of one file changes nothing
        suffix = ".gz" if s.timestep == 10 else ""
        write_dump_custom(folder / f"atoms.{s.timestep}.dump{suffix}", [s])
        write_dump_local(folder / f"contacts.{s.timestep}.dump", [s])
    return snaps


def test_per_frame_files_are_read_in_timestep_order_not_name_order(tmp_path):
    from dem_strain.readers.sources import expand_sources, time_ordered
    _per_frame_files(tmp_path)
    names = expand_sources(str(tmp_path / "atoms.*"))
    assert [os.path.basename(n) for n in names] == [
        "atoms.0.dump", "atoms.10.dump.gz", "atoms.100.dump", "atoms.2.dump"]
    ordered = time_ordered(str(tmp_path / "atoms.*"))
    assert [os.path.basename(n).split(".")[1] for n in ordered] == ["0", "2", "10", "100"]
    snaps = list(read_snapshots(str(tmp_path / "atoms.*"), str(tmp_path / "contacts.*")))
    assert [s.timestep for s in snaps] == [0, 2, 10, 100]


def test_file_sets_that_name_nothing_or_a_file_twice_are_refused(tmp_path):
    from dem_strain.readers.sources import expand_sources
    _per_frame_files(tmp_path)
    with pytest.raises(InputError, match="no file matches"):
        expand_sources(str(tmp_path / "nothing.*.dump"))
    with pytest.raises(InputError, match="given twice"):
        expand_sources([str(tmp_path / "atoms.0.dump"), str(tmp_path / "atoms.*.dump")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no dump files"):
        expand_sources(str(tmp_path / "empty"))


def _without_branch(path):
    """Rewrite a dump local of ours (id1 id2 fx fy dx dy) without its dx dy columns."""
    out = []
    for line in path.read_text().splitlines():
        if line.startswith("ITEM: ENTRIES"):
            line = "ITEM: ENTRIES id1 id2 fx fy"
        elif line and not line.startswith("ITEM") and len(line.split()) == 6:
            line = " ".join(line.split()[:4])
        out.append(line)
    path.write_text("\n".join(out) + "\n")


@pytest.mark.parametrize("walls", [False, True])
def test_missing_branch_in_a_deforming_cell_warns_once_and_not_between_walls(tmp_path, walls):
    import warnings

    from dem_strain.errors import DemStrainWarning
    from dem_strain.scenes import deformed, random_periodic_network, walled_lattice
    from dem_strain.writers import write_dump_custom, write_dump_local
    if walls:
        base = walled_lattice(6, jitter=0.05, seed=1)
        snaps = [base, replace(base, timestep=10, _cache={})]
        snaps[1] = replace(snaps[1], cell=Cell.from_bounds(0, 6.01, 0, 6, periodic=False))
    else:
        snaps = [random_periodic_network(30, seed=3)]
        for t in (10, 20):
            snaps.append(deformed(snaps[-1], [[0.001, 0.002], [0.0, -0.001]], 0.0, timestep=t))
    write_dump_custom(tmp_path / "a.dump", snaps)
    write_dump_local(tmp_path / "c.dump", snaps)
    _without_branch(tmp_path / "c.dump")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        frames = list(read_snapshots(tmp_path / "a.dump", tmp_path / "c.dump"))
    assert all(f.contacts.branch is None for f in frames)
    ours = [w for w in caught if issubclass(w.category, DemStrainWarning)]
    if walls:
        assert ours == []
    else:
        assert len(ours) == 1 and "no dx dy" in str(ours[0].message)


def test_read_snapshots_hands_each_frame_the_frame_before(tmp_path):
    """The reader validates each frame like the one before (``Snapshot.validated(like=)``):
    the same ids and contact pairs, so the contact rows are taken over; the frames equal
    those validated alone."""
    from dem_strain.scenes import random_periodic_network
    from dem_strain.testing import deformed, write_dumps
    snaps = [random_periodic_network(50, seed=9)]
    for k in range(2):
        snaps.append(deformed(snaps[-1], [[0.003, 0.01], [0.0, -0.004]], 0.01, seed=k,
                              timestep=10 * (k + 1)))
    a, c = write_dumps(tmp_path, snaps)
    got = list(read_snapshots(a, c))
    assert len(got) == 3
    for before, s in zip(got, got[1:]):
        assert s._cache["contact_indices"] is before._cache["contact_indices"]
        alone = replace(s, _cache={}).validated()
        for x, y in zip(s.contact_indices(), alone.contact_indices()):
            assert np.array_equal(x, y)
        assert np.array_equal(s.contact_shifts(), alone.contact_shifts())


@pytest.mark.parametrize("bad_row", [0, 3, 4, 9])
@pytest.mark.parametrize("spacing", [" ", "  ", "\t"])
def test_non_numeric_value_names_its_own_line_in_any_chunk(monkeypatch, bad_row, spacing):
    monkeypatch.setattr(_io, "_SCAN_LINES", 4)   # chunks of 4 lines: 10 rows cross two
    rows = [spacing.join(f"{r}.{c}5" for c in range(3)) for r in range(10)]
    rows[bad_row] = rows[bad_row].replace(f"{bad_row}.15", "1.5.5", 1)
    block = "\n".join(rows).encode()          # the last row without a newline
    with pytest.raises(InputError) as info:
        _io.parse_block(block, 3, file="f.dump", first_line=20, frame=2)
    assert str(info.value) == (f"f.dump, frame 2: line {20 + bad_row}: non-numeric value "
                               f"'1.5.5' in {rows[bad_row]!r}")
