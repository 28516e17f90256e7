"""The compiled kernel against the numpy paths it replaces (and the package without it)."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from dem_strain import kernel
from dem_strain.errors import InputError, NetworkError
from dem_strain.scenes import (LATTICES, disordered_lattice, lattice, random_periodic_network,
                                 random_planar_network, retilt, walled_lattice)
from dem_strain.network import ContactNetwork
from dem_strain.readers import read_snapshot
from dem_strain.snapshot import Contacts, Snapshot
from dem_strain.writers import write_dump_custom, write_dump_local

compiled = kernel.get()
needs_kernel = pytest.mark.skipif(compiled is None, reason="compiled kernel not built")


# -- parse ----------------------------------------------------------------------------------

def _parse(text: bytes, ncols: int, split_bytes: int = 1 << 40) -> tuple[int, np.ndarray]:
    rows = text.count(b"\n") + (0 if text.endswith(b"\n") else 1)
    out = np.empty((rows, ncols))
    return compiled.parse_rows(text, 0, rows, ncols, out, split_bytes), out


def _values(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    raw = np.frombuffer(rng.bytes(8 * n), np.float64)  # every exponent, subnormals too
    return np.concatenate([rng.standard_normal(n), rng.random(n) * 1e-5,
                           rng.standard_normal(n) * 10.0 ** rng.integers(-300, 300, n),
                           raw[np.isfinite(raw)]])


@needs_kernel
@pytest.mark.parametrize("fmt", ["%.17g", "%.16g", "%.6g", "%.20e", "%.3e", "%r"])
def test_parse_is_correctly_rounded(fmt):
    values = _values(7, 5000)
    edge = [0.0, -0.0, 5e-324, 2.2250738585072011e-308, 2.2250738585072014e-308,
            1.7976931348623157e308, 9007199254740993.0, 0.1, 1 / 3, 123456789012345678.0]
    words = [fmt % v if fmt != "%r" else repr(float(v)) for v in np.r_[values, edge]]
    words += ["9007199254740993", "1e-400", "-1e400", "0.000000000000000000001234567",
              "123456789012345678901234567890", "7.", ".5", "+3", "1E5", "2.5e+01"]
    text = ("\n".join(words) + "\n").encode()
    end, out = _parse(text, 1)
    assert end == len(text)
    want = np.array([float(w) for w in words])  # Python's float(): correctly rounded
    assert np.array_equal(out[:, 0].view(np.int64), want.view(np.int64))


@needs_kernel
@pytest.mark.parametrize("bad_line", [None, 3, 700, 1399])
def test_parse_in_two_threads_equals_one(bad_line):
    # blocks above 8 MB are split at a line near the middle: forced here on a small one
    rng = np.random.default_rng(3)
    lines = [" ".join("%.17g" % v for v in row) for row in rng.standard_normal((1400, 6))]
    if bad_line is not None:
        lines[bad_line] = lines[bad_line].replace(" ", "  ", 1)
    text = ("\n".join(lines) + "\n").encode()
    one, a = _parse(text, 6)
    two, b = _parse(text, 6, split_bytes=1000)
    assert one == two
    if bad_line is None:
        assert one == len(text) and np.array_equal(a, b)
    else:
        assert one == -1 - bad_line


@needs_kernel
@pytest.mark.parametrize("text,ok", [
    (b"1 2 3\n4 5 6\n", True), (b"1 2 3 \n4 5 6 \n", True), (b"1 2 3\n4 5 6", True),
    (b"1  2 3\n", False), (b" 1 2 3\n", False), (b"1\t2 3\n", False), (b"1 2\n", False),
    (b"1 2 3 4\n", False), (b"1 nan 3\n", False), (b"1 inf 3\n", False), (b"1 2 3\r\n", False),
    (b"1 2 3\n\n4 5 6\n", False), (b"1 2 x\n", False), (b"1 2 3e\n", False),
    (b"1 - 3\n", False), (b"1 . 3\n", False)])
def test_parse_accepts_only_the_one_space_layout(text, ok):
    end, _ = _parse(text, 3)
    assert (end == len(text)) is ok


def _dump_pair(tmp_path, snap, name="s"):
    a, c = tmp_path / f"{name}.atoms", tmp_path / f"{name}.contacts"
    write_dump_custom(a, [snap])
    write_dump_local(c, [snap])
    return a, c


@needs_kernel
def test_line_end_finds_the_nth_newline_as_python_does():
    rng = np.random.default_rng(5)
    for text in (b"", b"\n", b"abc", b"a\nb", b"a\n\nb\n", bytes(rng.choice(
            np.frombuffer(b"ab \n", np.uint8), 5000))):
        newlines = [i for i, ch in enumerate(text) if ch == 10]
        for offset in sorted({0, len(text) // 3, len(text)}):
            after = [i for i in newlines if i >= offset]
            for n in (0, 1, 2, len(after), len(after) + 1):
                end, count = compiled.line_end(bytearray(text), offset, n)
                assert count == min(n, len(after))
                assert end == (offset if n == 0 else after[n - 1] + 1 if n <= len(after)
                               else -1)
    with pytest.raises(ValueError):
        compiled.line_end(b"abc", 4, 1)


@needs_kernel
@pytest.mark.parametrize("frames", [1, 3])
def test_reader_gives_the_same_snapshot_with_and_without_the_kernel(tmp_path, frames):
    snap = random_periodic_network(300, seed=2)
    snaps = [replace(snap, timestep=k, _cache={}) for k in range(frames)]
    a, c = tmp_path / "a.dump", tmp_path / "c.dump"
    write_dump_custom(a, snaps)  # 3 frames: the streaming path, 1 frame: from the file
    write_dump_local(c, snaps)
    got = read_snapshot(a, c, timestep=frames - 1)
    with kernel.disabled():
        want = read_snapshot(a, c, timestep=frames - 1)
    for name in ("ids", "positions", "radii", "image"):
        assert np.array_equal(getattr(got, name), getattr(want, name)), name
    for name in ("id1", "id2", "force", "branch"):
        assert np.array_equal(getattr(got.contacts, name), getattr(want.contacts, name)), name


@needs_kernel
@pytest.mark.parametrize("edit,msg", [
    (lambda t: t.replace(b" ", b"  ", 30), "values"),          # irregular spacing: pandas
    (lambda t: t.rsplit(b"\n", 3)[0] + b"\n", "truncated"),    # rows missing
    (lambda t: t + b"1 2 3 4 5 6\n", "rows"),                  # a row too many
    (lambda t: t.replace(b"\n", b"\n1 nan 3 4 5 6\n", 12), "NaN")])
def test_what_the_kernel_refuses_gets_the_same_error_as_without_it(tmp_path, edit, msg):
    snap = random_periodic_network(100, seed=4)
    a, c = _dump_pair(tmp_path, snap)
    c.write_bytes(edit(c.read_bytes()))
    errors = []
    for off in (False, True):
        with (kernel.disabled() if off else _nothing()):
            with pytest.raises(InputError) as err:
                read_snapshot(a, c)
        errors.append(str(err.value))
    assert errors[0] == errors[1]


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


# -- tessellation ---------------------------------------------------------------------------

def _scenes():
    yield "random torus", random_periodic_network(150, seed=1)
    yield "random plane", random_planar_network(120, seed=2)
    yield "walls", walled_lattice(7, jitter=0.1, seed=3)
    for kind in LATTICES:
        snap = lattice(kind, 4, 4)  # whole cell widths added to the tilt: the same lattice
        yield f"{kind} tilted", retilt(snap, snap.cell.xy + snap.cell.lx)
    yield "small torus, multi-edges", lattice("triangular", 2, 2)
    # rattlers, dangling chains and floating clusters (3 particles) of a sparse lattice
    yield "disordered lattice", disordered_lattice(1000, seed=1, removed=0.55).validated()
    base = lattice("triangular", 6, 6)  # a floating triangle in a void: Euler's formula
    c = base.contacts
    keep = (c.id1 != 15) & (c.id2 != 15)
    centre = base.positions[14]
    corners = centre + 0.05 * np.array([[0.0, 0.577], [-0.5, -0.289], [0.5, -0.289]])
    others = base.ids != 15
    new = np.array([1000, 1001, 1002])
    yield "floating cluster", Snapshot(
        cell=base.cell, ids=np.r_[base.ids[others], new],
        positions=np.vstack([base.positions[others], corners]),
        contacts=Contacts(np.r_[c.id1[keep], new], np.r_[c.id2[keep], np.roll(new, -1)],
                          np.zeros((keep.sum() + 3, 2)),
                          np.vstack([c.branch[keep], corners - np.roll(corners, -1, axis=0)])),
    ).validated()


@needs_kernel
@pytest.mark.parametrize("name,snap", list(_scenes()), ids=[n for n, _ in _scenes()])
def test_tessellation_by_the_kernel_equals_the_numpy_path(name, snap):
    got = ContactNetwork().compute(snap)
    with kernel.disabled():
        want = ContactNetwork().compute(snap)
    if name == "disordered lattice":
        assert want.graph.pruning.n_floating > 0 and want.graph.pruning.n_dangling > 0
    # the kernel finds floating clusters by union-find, the numpy path by Euler's formula
    # and a second pass: the same graph
    for field in ("positions", "vertex_kind", "particle", "wall_of_vertex", "tail", "head",
                  "edge_vector", "shift", "edge_kind", "contact"):
        assert np.array_equal(getattr(got.graph, field), getattr(want.graph, field)), field
    assert np.array_equal(got.graph.pruning.kept, want.graph.pruning.kept)
    assert (got.graph.pruning.n_rattlers, got.graph.pruning.n_dangling,
            got.graph.pruning.n_floating) == (want.graph.pruning.n_rattlers,
                                              want.graph.pruning.n_dangling,
                                              want.graph.pruning.n_floating)
    g, w = got.tessellation, want.tessellation
    for field in ("left_face", "right_face", "face_size"):
        assert np.array_equal(getattr(g, field), getattr(w, field)), field
    assert g.outer_face == w.outer_face
    assert got.n_rattlers == want.n_rattlers
    scale = max(got.snapshot.cell.lx, got.snapshot.cell.ly)
    assert np.abs(g.polygon_vectors - w.polygon_vectors).max() <= 1e-12 * scale
    assert np.abs(g.face_area - w.face_area).max() <= 1e-12 * scale ** 2
    assert abs(g.area - w.area) <= 1e-12 * w.area
    finite = np.isfinite(w.face_centroid)
    assert np.array_equal(finite, np.isfinite(g.face_centroid))
    assert np.abs(g.face_centroid[finite] - w.face_centroid[finite]).max() <= 1e-12 * scale


def _crossing():
    snap = lattice("square", 4, 4)
    pos = snap.positions
    id1 = np.concatenate([snap.contacts.id1, [6, 7]])
    id2 = np.concatenate([snap.contacts.id2, [11, 10]])
    branch = np.vstack([snap.contacts.branch, pos[5] - pos[10], pos[6] - pos[9]])
    return Snapshot(cell=snap.cell, ids=snap.ids, positions=pos,
                    contacts=Contacts(id1, id2, np.zeros((len(id1), 2)), branch)).validated()


def _strip():
    snap = lattice("square", 4, 4)
    c = snap.contacts
    h = np.abs(c.branch[:, 1]) < 1e-12
    return Snapshot(cell=snap.cell, ids=snap.ids, positions=snap.positions,
                    contacts=Contacts(c.id1[h], c.id2[h], c.force[h], c.branch[h])).validated()


def _same_direction():
    snap = lattice("square", 4, 4)
    pos = snap.positions.copy()
    pos[2] = pos[1] + 0.5 * (pos[1] - pos[0])  # 0 -> 1 and 0 -> 2 now share a direction
    c = snap.contacts
    return Snapshot(cell=snap.cell, ids=snap.ids, positions=pos,
                    contacts=Contacts(np.r_[c.id1, 1], np.r_[c.id2, 3],
                                      np.zeros((len(c) + 1, 2)))).validated()


@needs_kernel
@pytest.mark.parametrize("make", [_crossing, _strip, _same_direction])
def test_bad_networks_get_the_same_error_with_and_without_the_kernel(make):
    snap = make()
    with pytest.raises(NetworkError) as got:
        ContactNetwork().compute(snap)
    with kernel.disabled():
        with pytest.raises(NetworkError) as want:
            ContactNetwork().compute(snap)
    assert str(got.value) == str(want.value)


@needs_kernel
def test_duplicate_contacts_are_found_by_both_paths():
    snap = random_periodic_network(60, seed=5)
    c = snap.contacts
    for swap in (False, True):  # listed twice, the second time as id2-id1
        id1, id2 = (c.id2[:1], c.id1[:1]) if swap else (c.id1[:1], c.id2[:1])
        branch = -c.branch[:1] if swap else c.branch[:1]
        dup = Snapshot(cell=snap.cell, ids=snap.ids, positions=snap.positions,
                       contacts=Contacts(np.r_[c.id1, id1], np.r_[c.id2, id2],
                                         np.zeros((len(c) + 1, 2)),
                                         np.vstack([c.branch, branch])))
        for off in (False, True):
            with (kernel.disabled() if off else _nothing()):
                with pytest.raises(InputError, match="duplicate contact"):
                    replace(dup, _cache={}).validated()
    replace(snap, _cache={}).validated()  # and none in the original


# -- without the extension ------------------------------------------------------------------

_BLOCK = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name == "dem_strain._kernel":
            raise ImportError("no compiled kernel (test)")
sys.meta_path.insert(0, Block())
"""


def test_the_package_works_without_the_extension(tmp_path):
    a, c = _dump_pair(tmp_path, random_periodic_network(200, seed=6))
    code = _BLOCK + f"""
import json
from dem_strain import analyze, kernel
assert not kernel.available() and kernel.get() is None
r = analyze({str(a)!r}, {str(c)!r})
print(json.dumps(r.frames[0].stress.tolist()))
"""
    env = dict(os.environ)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True).stdout
    from dem_strain import analyze
    want = analyze(a, c).frames[0].stress
    np.testing.assert_allclose(np.array(eval(out)), np.asarray(want), rtol=1e-12, atol=0)


@needs_kernel
def test_cli_import_does_not_import_pandas():
    code = "import sys, dem_strain.cli; print('pandas' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "False"


def _thp_mode() -> str | None:
    try:
        text = open("/sys/kernel/mm/transparent_hugepage/enabled").read()
    except OSError:
        return None
    return text[text.index("[") + 1:text.index("]")]


_HEAP_VMAS = """
import json, dem_strain.kernel
vmas, cur = [], None
for line in open("/proc/self/smaps"):
    head = line.split()
    if "-" in head[0] and len(head) >= 5:  # a mapping's first line
        cur = {"heap": line.rstrip().endswith("[heap]")}
        vmas.append(cur)
    elif head[0] == "Size:":
        cur["size"] = int(head[1]) << 10
    elif head[0] == "VmFlags:":
        cur["huge"] = "hg" in head[1:]
rss = [int(l.split()[1]) << 10 for l in open("/proc/self/status") if l.startswith("VmRSS:")]
print(json.dumps({"heap": [v for v in vmas if v["heap"]], "rss": rss[0]}))
"""


@needs_kernel
@pytest.mark.skipif(not sys.platform.startswith("linux") or _thp_mode() in (None, "never"),
                    reason="Linux with transparent huge pages")
@pytest.mark.parametrize("heap_only", ["1", "0"])
def test_the_kernel_advises_huge_pages_on_a_heap_it_does_not_touch(heap_only):
    env = dict(os.environ, DEM_STRAIN_HEAP_ONLY=heap_only)
    env.pop("DEM_STRAIN_KERNEL", None)
    got = json.loads(subprocess.run([sys.executable, "-c", _HEAP_VMAS], capture_output=True,
                                    text=True, env=env, check=True).stdout)
    advised = sum(v["size"] for v in got["heap"] if v["huge"])
    if heap_only == "0":  # glibc's own mapping of large blocks: nothing advised
        assert advised == 0
        return
    # the reservation less its ends' alignment to 2 MB
    assert kernel.HUGEPAGE_HEAP - (4 << 20) <= advised <= kernel.HUGEPAGE_HEAP
    # address space only: the process is resident in far less than the reservation
    assert got["rss"] < kernel.HUGEPAGE_HEAP // 2


@pytest.mark.skipif(os.environ.get("DEM_STRAIN_REQUIRE_KERNEL") != "1",
                    reason="only where the build must have compiled it (CI: .ci/run)")
def test_the_extension_was_built():
    # the build skips an extension that fails to compile (optional=True): CI says so here
    assert kernel.available()


class _Rows:
    """What graph.prune reads of a snapshot: rows of contacts and wall contacts."""

    def __init__(self, n, i1, i2, walls):
        self.n_particles, self._rows, self._walls = n, (i1, i2), walls

    def contact_indices(self):
        return self._rows

    def wall_indices(self):
        return self._walls


def _ring(first, k):
    return np.arange(first, first + k), np.roll(np.arange(first, first + k), -1)


@needs_kernel
@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("with_walls", [True, False])
def test_floating_clusters_of_all_contacts_are_those_of_the_two_core(seed, with_walls):
    """prune_contacts joins the ends of every contact (and every wall contact to the walls'
    node) as it counts them, before the peeling: on sparse random multigraphs (many small
    components, trees and chains to peel, a chain that joins two rings) and rings of equal
    size, the same particles float as when numpy's passes peel first and scipy labels the
    2-core's components."""
    from dem_strain.network.graph import prune
    rng = np.random.default_rng(seed)
    n = 400
    rings = [_ring(5 * j, 5) for j in range(4)] + [_ring(30, 9)]      # ties of size
    path = np.arange(40, 60)                                          # ring 0 .. ring 4
    i1 = np.concatenate([r[0] for r in rings] + [path, rng.integers(100, n, 200)])
    i2 = np.concatenate([r[1] for r in rings] + [np.r_[0, path[:-1]],
                                                 rng.integers(100, n, 200)])
    i1, i2 = np.r_[i1, 30], np.r_[i2, 59]
    walls = rng.integers(100, n, 6) if with_walls else np.zeros(0, np.int64)
    snap = _Rows(n, i1.astype(np.int64), i2.astype(np.int64), walls.astype(np.int64))
    for floating in (True, False):
        got = prune(snap, floating)
        with kernel.disabled():
            want = prune(snap, floating)
        assert np.array_equal(got.kept, want.kept)
        assert (got.n_rattlers, got.n_dangling, got.n_floating) == (
            want.n_rattlers, want.n_dangling, want.n_floating)
        if floating:
            assert want.n_floating >= 15 and want.n_dangling > 20


@needs_kernel
def test_the_main_cluster_of_a_tie_is_the_one_with_the_smallest_alive_particle():
    """Two rings of 5 (particles 5-9 and 10-14), a tree of particles 0-4 hanging off the
    second: union-find over all the contacts roots the second ring's component at the dead
    particle 0, but the main one of a tie is the first in order of its smallest alive
    particle (graph.prune's numpy path: the 2-core's components numbered by smallest
    node), so the first ring stays and the second floats."""
    from dem_strain.network.graph import prune
    a, b = _ring(5, 5), _ring(10, 5)
    i1 = np.r_[a[0], b[0], 0, 1, 2, 3, 4].astype(np.int64)
    i2 = np.r_[a[1], b[1], 1, 2, 3, 4, 10].astype(np.int64)
    snap = _Rows(15, i1, i2, np.zeros(0, np.int64))
    got = prune(snap)
    with kernel.disabled():
        want = prune(snap)
    assert np.array_equal(got.kept, want.kept)
    assert np.flatnonzero(got.kept).tolist() == list(range(5, 10))
    assert (got.n_rattlers, got.n_dangling, got.n_floating) == (0, 5, 5)


@needs_kernel
@pytest.mark.parametrize("name,snap", list(_scenes()), ids=[n for n, _ in _scenes()])
def test_validation_by_the_kernel_equals_the_numpy_path(name, snap):
    got = replace(snap, _cache={}).validated()
    with kernel.disabled():
        want = replace(snap, _cache={}).validated()
    for a, b in zip(got.contact_indices(), want.contact_indices()):
        assert np.array_equal(a, b) and a.dtype == b.dtype == np.int64
    assert np.array_equal(got.contact_shifts(), want.contact_shifts())
    assert np.array_equal(got.branch_vectors(), want.branch_vectors())  # to the bit
    # the same rows; the kernel's table holds them as int32 (half the bytes it looks up)
    assert np.array_equal(got._id_table()[1], want._id_table()[1])
    assert got._id_table()[1] is None or got._id_table()[1].dtype == np.int32


@needs_kernel
def test_a_frame_takes_over_the_other_paths_id_table():
    """A frame validated after one whose id table the other path made (the kernel's holds
    int32 rows, numpy's int64) finds the same rows, as int64, either way round."""
    snap = disordered_lattice(300, seed=5)  # ids in no order: a table of rows
    c = snap.contacts
    fewer = replace(snap, _cache={}, contacts=Contacts(  # other contacts: rows looked up
        c.id1[1:], c.id2[1:], c.force[1:], c.branch[1:]))
    want = [np.searchsorted(np.sort(snap.ids), ids) for ids in (c.id1[1:], c.id2[1:])]
    want = [np.argsort(snap.ids)[w] for w in want]
    for first_kernel in (True, False):
        with contextlib.ExitStack() as stack:
            if not first_kernel:
                stack.enter_context(kernel.disabled())
            first = replace(snap, _cache={}).validated()
        with contextlib.ExitStack() as stack:
            if first_kernel:
                stack.enter_context(kernel.disabled())
            second = replace(fewer, _cache={}).validated(like=first)
        assert second._id_table() is first._id_table()  # taken over
        for got, rows in zip(second.contact_indices(), want):
            assert got.dtype == np.int64 and np.array_equal(got, rows)


def _bad_validations():
    snap = random_periodic_network(80, seed=4)
    c = snap.contacts
    branch = c.branch.copy()
    branch[7] += 0.3  # another pair's vector
    yield replace(snap, contacts=Contacts(c.id1, c.id2, c.force, branch), _cache={})
    id2 = c.id2.copy()
    id2[[3, 9]] = [999, -5]  # unknown ids, one below the smallest
    yield replace(snap, contacts=Contacts(c.id1, id2, c.force, c.branch), _cache={})
    ids = snap.ids.copy()
    ids[4] = ids[5]  # duplicate particle id
    yield replace(snap, ids=ids, _cache={})


@needs_kernel
@pytest.mark.parametrize("snap", list(_bad_validations()), ids=["branch", "unknown id",
                                                                 "duplicate id"])
def test_bad_snapshots_get_the_same_error_with_and_without_the_kernel(snap):
    with pytest.raises(InputError) as got:
        replace(snap, _cache={}).validated()
    with kernel.disabled():
        with pytest.raises(InputError) as want:
            replace(snap, _cache={}).validated()
    assert str(got.value) == str(want.value)


@needs_kernel
@pytest.mark.parametrize("m", [1, 3, 257, 1031])
def test_contact_sums_four_lanes_equal_two_lanes(m):
    """contact_sums takes four contacts at a time where the machine has AVX2 (asked at run
    time), else two: the same terms, summed in another order (to round-off), for any count
    of contacts left over by the lanes and the blocks; the first eight sums (8), (4) and the
    count are exact for integer-valued data."""
    rng = np.random.default_rng(m)
    f, l = rng.normal(size=(m, 2)), rng.normal(size=(m, 2))
    shift = rng.integers(-2, 3, size=(m, 2)).astype(np.int64)
    H = np.array([7.0, 0.5, 0.0, 6.0])
    four, two = np.empty(20), np.empty(20)
    compiled.contact_sums(f, l, -1.0, shift, H, four)
    compiled.contact_sums(f, l, -1.0, shift, H, two, 2)
    assert np.abs(four - two).max() <= 1e-13 * np.abs(two).max()
    assert four[8] == two[8] == m
    fi, li = np.rint(4 * f), np.rint(4 * l)  # small integers: every sum exact either way
    compiled.contact_sums(fi, li, 1.0, shift, H, four)
    compiled.contact_sums(fi, li, 1.0, shift, H, two, 2)
    assert np.array_equal(four[:9], two[:9])
    assert np.array_equal(four[:4], (fi[:, :, None] * li[:, None, :]).sum(axis=0).ravel())


@needs_kernel
@pytest.mark.parametrize("name,snap", list(_scenes()), ids=[n for n, _ in _scenes()])
def test_frame_sums_by_the_kernel_equal_the_numpy_path(name, snap):
    """Stress (8), (4), identity (25), fabric and anisotropy: the kernel's one pass over the
    contacts against numpy's products (the same terms, summed in another order)."""
    from dem_strain.trajectory import analyze_frame
    snap = replace(snap, _cache={}).validated()
    got = analyze_frame(snap, ContactNetwork().compute(snap), 0).as_dict()
    with kernel.disabled():
        snap = replace(snap, _cache={}).validated()
        want = analyze_frame(snap, ContactNetwork().compute(snap), 0).as_dict()
    assert got.keys() == want.keys()
    for key in ("stress", "stress_boundary", "fabric"):
        scale = max(np.abs(want[key]).max(), 1e-300)
        assert np.abs(np.subtract(got[key], want[key])).max() <= 1e-12 * scale, key
    amplitude = {"theta_a": "a", "theta_n": "a_n", "theta_t": "a_t"}
    for key, value in want["anisotropy"].items():
        if value is None or not np.isfinite(value):
            assert got["anisotropy"][key] == value
        elif key in amplitude:
            # a direction: compared as the harmonic a exp(2i theta) it belongs to, whose
            # round-off is that of the sums (the angle alone is ill-conditioned as a -> 0:
            # a fabric isotropic to 1e-6 turns a round-off of 1e-18 into 1e-12 radians)
            a_got, a_want = got["anisotropy"][amplitude[key]], want["anisotropy"][amplitude[key]]
            if a_want is None:  # no amplitude (no forces to normalise by): no direction
                assert a_got is None
                continue
            h_got = a_got * np.exp(2j * got["anisotropy"][key])
            h_want = a_want * np.exp(2j * value)
            assert abs(h_got - h_want) <= 1e-12 * max(abs(a_want), 1.0), key
        else:
            assert abs(got["anisotropy"][key] - value) <= 1e-12 * max(abs(value), 1.0), key
    assert got["identity_residual"] < 1e-12 and want["identity_residual"] < 1e-12


@needs_kernel
def test_outer_sum_by_the_kernel_equals_blas():
    from dem_strain.tensor2 import outer_sum
    rng = np.random.default_rng(3)
    a, b = rng.standard_normal((50_000, 2)), rng.standard_normal((50_000, 2)) * 1e3
    got = outer_sum(a, b)
    with kernel.disabled():
        want = outer_sum(a, b)
    assert not np.array_equal(got, np.zeros((2, 2)))
    # round-off of a sum: relative to the sum of the terms' magnitudes
    assert np.all(np.abs(got - want) <= 1e-12 * (np.abs(a).T @ np.abs(b)))


@needs_kernel
@pytest.mark.parametrize("images", [False, True])
@pytest.mark.parametrize("name", ["random torus", "triangular tilted", "disordered lattice"])
def test_increment_by_the_kernel_equals_the_numpy_path(name, images):
    from dem_strain.scenes import deformed
    from dem_strain.strain import Increment
    snap = dict(_scenes())[name]
    cur = deformed(snap, [[2e-3, 5e-4], [0.0, -1e-3]], 0.0, seed=2, image_flags=images)
    cur = replace(cur, timestep=cur.timestep, _cache={})
    got = Increment(ContactNetwork().compute(snap)).compute(replace(cur, _cache={}))
    with kernel.disabled():
        want = Increment(ContactNetwork().compute(replace(snap, _cache={}))).compute(
            replace(cur, _cache={}))
    assert np.array_equal(got.relative_displacements, want.relative_displacements)  # bits
    theta = np.asarray(want.displacement_gradient)
    assert np.abs(np.asarray(got.displacement_gradient) - theta).max() <= 1e-12 * np.abs(theta).max()


@needs_kernel
def test_image_shifts_round_half_to_even_like_numpy():
    from dem_strain.snapshot import Cell
    offsets = np.array([0.5, 1.5, 2.5, -0.5, -1.5, -2.5, 0.49999999999999994, 3.0, -7.25])
    n = len(offsets)
    pos = np.zeros((n + 1, 2))
    pos[1:, 0] = offsets  # particle 0 at the origin, the others at half-cell offsets
    snap = Snapshot(cell=Cell((0.0, 0.0), ((1.0, 0.0), (0.0, 1.0))), ids=np.arange(1, n + 2),
                    positions=pos, contacts=Contacts(np.ones(n, np.int64), np.arange(2, n + 2),
                                                     np.zeros((n, 2))))
    got = replace(snap, _cache={}).contact_shifts()
    with kernel.disabled():
        want = replace(snap, _cache={}).contact_shifts()
    assert np.array_equal(got, want)
    assert np.array_equal(want[:, 0], np.rint(-offsets).astype(np.int64))


@needs_kernel
def test_pruning_by_the_kernel_equals_the_numpy_passes():
    """Rattlers and dangling chains (wall contacts count towards the degree): the kernel's
    queue of leaves (prune_contacts) against numpy's passes, on a walled assembly made
    sparse."""
    from dem_strain.network.graph import prune
    snap = walled_lattice(9, jitter=0.1, seed=3)
    c, w = snap.contacts, snap.wall_contacts
    rng = np.random.default_rng(11)
    keep = rng.random(len(c)) < 0.6
    keep_w = rng.random(len(w.particle)) < 0.7
    sparse = replace(snap, contacts=Contacts(c.id1[keep], c.id2[keep], c.force[keep],
                                             c.branch[keep]),
                     wall_contacts=replace(w, particle=w.particle[keep_w],
                                           point=w.point[keep_w], force=w.force[keep_w],
                                           wall=None if w.wall is None else w.wall[keep_w]),
                     _cache={})
    got = prune(sparse)
    with kernel.disabled():
        want = prune(replace(sparse, _cache={}))
    assert want.n_dangling > 5 and want.n_rattlers > 0
    assert np.array_equal(got.kept, want.kept)
    assert (got.n_rattlers, got.n_dangling, got.n_floating) == (
        want.n_rattlers, want.n_dangling, want.n_floating)


@needs_kernel
@pytest.mark.parametrize("seed", range(4))
def test_peeling_on_multigraphs_equals_the_numpy_passes(seed):
    """prune_contacts peels leaves by the XOR of their live contacts: on random sparse
    multigraphs (repeated contacts, self-contacts, wall contacts, chains and trees to peel)
    the same particles and contacts survive as under numpy's passes, and every particle
    peeled is counted once as dangling."""
    rng = np.random.default_rng(seed)
    n, m = 300, 330
    i1, i2 = rng.integers(0, n, m), rng.integers(0, n, m)
    i1[:20], i2[:20] = i1[20:40], i2[20:40]          # repeated contacts
    i2[40:45] = i1[40:45]                            # self-contacts
    chain = np.arange(n - 30, n - 1)                 # a chain hanging off the rest
    i1, i2 = np.r_[i1, chain], np.r_[i2, chain + 1]
    walls = rng.integers(0, n, 25)
    alive, edge_alive = np.empty(n, bool), np.empty(len(i1), bool)
    rattlers, dangling, floating = compiled.prune_contacts(i1, i2, walls, False, alive,
                                                           edge_alive)
    degree = np.bincount(i1, minlength=n) + np.bincount(i2, minlength=n) + \
        np.bincount(walls, minlength=n)
    want = degree > 0
    while True:  # numpy's passes: remove every leaf, recount
        e = want[i1] & want[i2]
        d = np.bincount(i1[e], minlength=n) + np.bincount(i2[e], minlength=n) + \
            np.bincount(walls[want[walls]], minlength=n)
        leaves = want & (d < 2)
        if not leaves.any():
            break
        want &= ~leaves
    assert rattlers == int(np.count_nonzero(degree == 0))
    assert 0 < np.count_nonzero(want) < n - rattlers
    assert np.array_equal(alive, want)
    assert np.array_equal(edge_alive, want[i1] & want[i2])
    assert dangling == n - rattlers - int(np.count_nonzero(want)) and floating == 0


@needs_kernel
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_pruning_with_floating_clusters_by_the_kernel_equals_numpy_and_scipy(seed):
    """Periodic and free assemblies cut into pieces (floating clusters, ties of size among
    them), with and without the floating search: the kernel's one call (prune_contacts:
    union-find over all the contacts, in the pass that counts them) against numpy's passes
    and scipy's connected components of the 2-core."""
    from dem_strain.network.graph import prune
    for snap in (disordered_lattice(400, seed=seed, removed=0.1),
                 random_planar_network(300, seed=seed)):
        c = snap.contacts
        mid = snap.positions[:, 0].mean()
        x1, x2 = snap.index_of(c.id1), snap.index_of(c.id2)
        # cut along two vertical lines: the strips between them float (or tie)
        a, b = snap.positions[x1, 0], snap.positions[x2, 0]
        cut = ((a < mid) != (b < mid)) | ((a < mid + 3) != (b < mid + 3))
        keep = ~cut & (np.random.default_rng(seed).random(len(c)) < 0.9)
        sparse = replace(snap, contacts=Contacts(c.id1[keep], c.id2[keep], c.force[keep],
                                                 None if c.branch is None else c.branch[keep]),
                         _cache={})
        for floating in (True, False):
            got = prune(sparse, floating)
            with kernel.disabled():
                want = prune(replace(sparse, _cache={}), floating)
            assert np.array_equal(got.kept, want.kept)
            assert (got.n_rattlers, got.n_dangling, got.n_floating) == (
                want.n_rattlers, want.n_dangling, want.n_floating)
            if floating:
                assert want.n_floating > 0


@needs_kernel
def test_duplicate_check_keys_and_what_does_not_fit_them():
    i1, i2 = np.array([0, 1, 2, 2]), np.array([1, 2, 0, 0])
    shift = np.array([[0, 0], [0, 0], [1, 0], [0, 1]])
    assert not compiled.has_duplicate_contacts(i1, i2, shift, 3)
    # 2-0 with shift (0, 1) is 0-2 with shift (0, -1): the same contact listed twice
    assert compiled.has_duplicate_contacts(np.r_[i1, 0], np.r_[i2, 2],
                                           np.vstack([shift, [0, -1]]), 3)
    # a shift beyond the keys' 16 bits: "maybe", the exact numpy check decides
    assert compiled.has_duplicate_contacts(i1, i2, np.vstack([shift[:3], [2 ** 40, 0]]), 3)
    assert compiled.has_duplicate_contacts(i1, i2, np.vstack([shift[:3], [0, -40000]]), 3)
    assert not compiled.has_duplicate_contacts(i1, i2, np.vstack([shift[:3], [0, -32767]]), 3)
    with pytest.raises(ValueError, match="row out of range"):
        compiled.has_duplicate_contacts(np.r_[i1, 3], np.r_[i2, 0], np.vstack([shift, [0, 0]]), 3)


@needs_kernel
def test_duplicate_check_says_whether_a_pair_repeats_whatever_its_shifts():
    """The optional output: 1 when two contacts join the same pair (2-0 twice, through two
    images: no duplicate), 0 when every pair is listed once, 1 for what does not fit."""
    i1, i2 = np.array([0, 1, 2, 2]), np.array([1, 2, 0, 0])
    shift = np.array([[0, 0], [0, 0], [1, 0], [0, 1]])

    def repeats(a, b, n):
        out = np.full(1, 7, np.uint8)
        dup = compiled.has_duplicate_contacts(a, b, n, 3, out)
        return dup, int(out[0])
    assert repeats(i1, i2, shift) == (False, 1)
    assert repeats(i1[:3], i2[:3], shift[:3]) == (False, 0)
    assert repeats(np.r_[i1, 0], np.r_[i2, 2], np.vstack([shift, [0, -1]])) == (True, 1)
    assert repeats(i1[:3], i2[:3], np.vstack([shift[:2], [2 ** 40, 0]])) == (True, 1)
    # a hub (more than 32 contacts on its lower row: sorted, not compared pairwise)
    hub1, hub2 = np.zeros(40, np.int64), np.arange(1, 41)
    hub_shift = np.zeros((40, 2), np.int64)
    assert compiled.has_duplicate_contacts(hub1, hub2, hub_shift, 41, out := np.ones(1, np.uint8)) \
        is False and out[0] == 0
    hub2[7] = 3
    hub_shift[7] = [1, 0]
    assert compiled.has_duplicate_contacts(hub1, hub2, hub_shift, 41, out) is False and out[0] == 1


@needs_kernel
def test_network_indices_are_int32_and_shifts_int64_when_one_does_not_fit():
    """The network's vertices, image shifts and contact rows are int32; a contact whose
    branch vector spans more than 2^31 cells (absurd, but valid input) keeps int64 shifts,
    on both paths alike."""
    from dem_strain.network.graph import build_graph
    snap = lattice("triangular", 4, 4)
    g = build_graph(snap.validated())
    assert g.shift.dtype == g.contact.dtype == g.tail.dtype == g.head.dtype == np.int32
    c = snap.contacts
    branch = c.branch.copy()
    far = np.array([2 ** 31 + 3, 0])
    branch[5] -= snap.cell.matrix @ far  # l = -branch gains H far
    huge = replace(snap, contacts=Contacts(c.id1, c.id2, c.force, branch), _cache={})
    got = build_graph(huge.validated())
    with kernel.disabled():
        want = build_graph(replace(huge, _cache={}).validated())
    assert got.shift.dtype == want.shift.dtype == np.int64
    assert got.contact.dtype == want.contact.dtype == np.int32
    row = int(np.flatnonzero(got.contact == 5)[0])
    assert np.array_equal(got.shift[row], want.shift[row])
    assert got.shift[row, 0] - np.rint(snap.contact_shifts()[5, 0]) == 2 ** 31 + 3
    for field in ("tail", "head", "edge_vector", "shift", "contact"):
        assert np.array_equal(getattr(got, field), getattr(want, field)), field


@needs_kernel
def test_kernels_refuse_indices_out_of_range():
    """The kernels check their indices in their main loops (no passes of their own): an
    index out of range is a ValueError, never a read or write outside the arrays."""
    tail, head = np.array([0, 1, 2], np.int32), np.array([1, 2, 0], np.int32)
    vec = np.array([[1.0, 0.0], [-0.5, 0.8], [-0.5, -0.8]])
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.8]])
    nxt = np.empty(6, np.int32)
    assert compiled.next_half_edges(tail, head, vec, 3, nxt) == -1
    outs = lambda: (np.empty(6, np.int32), np.empty(6, np.int64), np.empty(6),  # noqa: E731
                    np.empty((6, 2)), np.empty((3, 2)))
    shift, H = np.zeros((3, 2), np.int32), np.eye(2).ravel()
    assert compiled.walk_faces(tail, head, vec, shift, nxt, pos, H, *outs())[0] == 2
    bad_head = np.array([1, 2, 7], np.int32)
    with pytest.raises(ValueError, match="vertex out of range"):
        compiled.next_half_edges(tail, bad_head, vec, 3, np.empty(6, np.int32))
    with pytest.raises(ValueError, match="vertex out of range"):
        compiled.walk_faces(tail, bad_head, vec, shift, nxt, pos, H, *outs())
    bad_next = nxt.copy()
    bad_next[4] = 99
    with pytest.raises(ValueError, match="next out of range"):
        compiled.walk_faces(tail, head, vec, shift, bad_next, pos, H, *outs())
    i1, i2 = np.array([0, 1, 2]), np.array([1, 2, 5])
    m = len(i1)
    with pytest.raises(ValueError, match="row out of range"):
        compiled.network_edges(i1, i2, np.arange(3, dtype=np.int32), pos, False, H,
                               np.zeros((m, 2), np.int64), np.empty(m, np.int32),
                               np.empty(m, np.int32), np.empty((m, 2)),
                               np.empty((m, 2), np.int32), np.empty(m, np.int32))
    with pytest.raises(ValueError, match="row out of range"):
        compiled.contact_geometry(pos, i1, i2, b"", False, H, H, np.empty((m, 2), np.int64),
                                  np.empty(0), 1e-2, 1e-9)
    with pytest.raises(ValueError, match="id out of range"):
        compiled.id_table(np.array([5, 2, 6]), 3, np.empty(5, np.int32))
    with pytest.raises(ValueError, match="vertex out of range"):
        compiled.edge_differences(pos, tail, bad_head, np.empty((3, 2)))
    with pytest.raises(ValueError, match="row out of range"):
        compiled.periodic_displacements(pos, i2, np.zeros(2), H, pos, i1, np.zeros(2), H, H,
                                        np.empty((m, 2)))
    with pytest.raises(ValueError, match="row out of range"):
        compiled.prune_contacts(i1, i2, np.zeros(0, np.int64), True, np.empty(3, bool),
                                np.empty(m, bool))


@needs_kernel
@pytest.mark.parametrize("name,snap", list(_scenes()), ids=[n for n, _ in _scenes()])
def test_rotation_holds_exactly_for_the_sorted_rotation_system(name, snap):
    """rotation_holds says yes to next_half_edges' permutation and no to any other: a
    vertex's ring turned one place (the same cycle, started elsewhere: still sorted, so
    still yes), reversed, or two rings' entries swapped (no longer a rotation system)."""
    g = ContactNetwork().compute(snap).graph
    tail, head = np.ascontiguousarray(g.tail, np.int32), np.ascontiguousarray(g.head, np.int32)
    vec = np.ascontiguousarray(g.edge_vector)
    nxt = np.empty(2 * len(tail), np.int32)
    assert compiled.next_half_edges(tail, head, vec, g.n_vertices, nxt) == -1
    assert compiled.rotation_holds(tail, head, vec, g.n_vertices, nxt)
    degree = np.bincount(tail, minlength=g.n_vertices) + np.bincount(head, minlength=g.n_vertices)
    v = int(np.argmax(degree >= 3))
    out = np.r_[2 * np.flatnonzero(tail == v), 2 * np.flatnonzero(head == v) + 1]
    ring = [int(out[0])]  # the ring of v in rotation order, from the previous pointers
    while len(ring) < len(out):
        ring.append(int(nxt[ring[-1] ^ 1]))
    ring = np.array(ring)
    reversed_ = nxt.copy()
    reversed_[ring ^ 1] = np.roll(ring, 1)  # prev(s) = the one after s: the order reversed
    assert not compiled.rotation_holds(tail, head, vec, g.n_vertices, reversed_)
    other = int(np.argmax((degree >= 2) & (np.arange(g.n_vertices) != v)))
    swapped = nxt.copy()
    a = int(ring[0]) ^ 1
    b = int(2 * np.flatnonzero(tail == other)[0]) ^ 1 if np.any(tail == other) else \
        int(2 * np.flatnonzero(head == other)[0] + 1) ^ 1
    swapped[[a, b]] = swapped[[b, a]]
    assert not compiled.rotation_holds(tail, head, vec, g.n_vertices, swapped)
    out_of_range = nxt.copy()
    out_of_range[0] = len(nxt)
    assert not compiled.rotation_holds(tail, head, vec, g.n_vertices, out_of_range)


@needs_kernel
def test_rotation_holds_not_where_two_half_edges_share_a_direction():
    g = ContactNetwork().compute(lattice("square", 4, 4)).graph
    tail, head = np.ascontiguousarray(g.tail, np.int32), np.ascontiguousarray(g.head, np.int32)
    vec = np.ascontiguousarray(g.edge_vector).copy()
    nxt = np.empty(2 * len(tail), np.int32)
    compiled.next_half_edges(tail, head, vec, g.n_vertices, nxt)
    # edge 0's direction given to another edge leaving the same vertex: a tie there
    e = int(np.flatnonzero((tail == tail[0]) & (np.arange(len(tail)) > 0))[0])
    vec[e] = vec[0] * 2.0
    assert compiled.next_half_edges(tail, head, vec, g.n_vertices,
                                    np.empty_like(nxt)) == tail[0]
    assert not compiled.rotation_holds(tail, head, vec, g.n_vertices, nxt)


@pytest.mark.parametrize("use_kernel", [True, False])
def test_equal_integers_is_array_equal(use_kernel):
    rng = np.random.default_rng(40)
    a = rng.integers(0, 1000, 5000)
    cases = [(a, a.copy(), True), (a, a[::-1].copy(), False), (a, a[:-1], False),
             (a, a.astype(np.int32), True), (a[::2], a[::2].copy(), True),
             (a.reshape(50, 100), a.reshape(100, 50), False), (a[:0], a[:0].copy(), True)]
    b = a.copy()
    b[-1] += 1  # the last byte differs
    cases.append((a, b, False))
    from contextlib import nullcontext
    with kernel.disabled() if not use_kernel else nullcontext():
        for x, y, want in cases:
            assert kernel.equal_integers(x, y) is want
            assert bool(np.array_equal(x, y)) is want


@needs_kernel
@pytest.mark.parametrize("name,snap", list(_scenes()), ids=[n for n, _ in _scenes()])
def test_walk_from_known_faces_equals_the_walk(name, snap):
    """walk_faces given the faces its own walk found for the same next (a rotation system
    kept from the frame before) skips the chase and gives every output to the bit; labels
    that are not a walk's are an error."""
    from dem_strain.network import fast
    net = ContactNetwork().compute(snap)
    g, t = net.graph, net.tessellation
    args = (np.ascontiguousarray(g.tail, np.int32), np.ascontiguousarray(g.head, np.int32),
            np.ascontiguousarray(g.edge_vector), fast._shift_for_kernel(g.shift),
            t.rotation, np.ascontiguousarray(g.positions), np.ascontiguousarray(g.cell_matrix))
    n = len(t.rotation)

    def outs():
        return (np.empty(n, np.int32), np.empty(n, np.int64), np.empty(n), np.empty((n, 2)),
                np.empty((g.n_edges, 2)))
    want, got = outs(), outs()
    assert compiled.walk_faces(*args, *want) == compiled.walk_faces(
        *args, *got, t.half_edge_face, t.n_faces)
    nf = t.n_faces
    for a, b, rows in zip(want, got, (n, nf, nf, nf, g.n_edges)):
        assert np.array_equal(a[:rows], b[:rows])
    if g.periodic:
        assert np.any(g.shift != 0)  # faces crossing the cell were walked for their shifts
    bad = t.half_edge_face.copy()
    bad[0] = nf  # beyond the faces
    with pytest.raises(ValueError, match="not a permutation"):
        compiled.walk_faces(*args, *outs(), bad, nf)
    swapped = t.half_edge_face.copy()
    first = int(np.argmax(swapped == 1))
    swapped[:first + 1] = np.where(swapped[:first + 1] == 0, 1, swapped[:first + 1])
    swapped[first] = 0  # face 1's root before face 0's: not numbered by root
    with pytest.raises(ValueError):
        compiled.walk_faces(*args, *outs(), swapped, nf)
