"""The LAMMPS runner's frame assembly (dem_strain.protocols.frames) on raw arrays shaped as
LAMMPS hands them over: the compiled kernels against the numpy path they replace, and what a
frame records about itself against what its snapshot would find out."""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import replace

import numpy as np
import pytest

from dem_strain import kernel
from dem_strain.errors import InputError
from dem_strain.protocols.frames import (_frame_atoms, _frame_contacts, _frame_contacts_geometry,
                                         _frame_geometry, _max_overlap, blowup_reason,
                                         build_frame, canonical_contacts)
from dem_strain.snapshot import Cell, Snapshot

compiled = kernel.get()
needs_kernel = pytest.mark.skipif(compiled is None, reason="compiled kernel not built")


def _raw_rows(rng, n_ids: int, m: int, lo: int = 1, repeats: int = 0, self_contact=False):
    """property/local rows (float64 ids, either order) and pair/local rows (fnx fny ftx fty
    dx dy) in a shuffled, partly sorted order, as a neighbour list gives them; ``repeats``
    pairs listed a second time with another branch (a pair seen through two images)."""
    a = rng.integers(lo, lo + n_ids, m)
    b = a + rng.integers(1, 7, m)
    b = np.where(b >= lo + n_ids, a - rng.integers(1, 7, m), b)
    _, once = np.unique(np.minimum(a, b) * 10 ** 6 + np.maximum(a, b), return_index=True)
    once = np.sort(once)  # each pair once (then ``repeats`` of them twice)
    a, b = a[once], b[once]
    m = len(a)
    pairs = np.column_stack([a, b]).astype(float)
    flip = rng.random(m) < 0.5
    pairs[flip] = pairs[flip][:, ::-1]
    forces = rng.standard_normal((m, 6))
    forces[:, :4] *= 10.0 ** rng.integers(-3, 4, (m, 1))
    if repeats:
        k = rng.integers(0, m, repeats)
        pairs = np.concatenate([pairs, pairs[k][:, ::-1]])
        extra = rng.standard_normal((repeats, 6))
        extra[: repeats // 2, 4] = -forces[k[: repeats // 2], 4]  # equal x: y decides
        forces = np.concatenate([forces, extra])
    if self_contact:
        pairs[len(pairs) // 2, 1] = pairs[len(pairs) // 2, 0]
    order = np.argsort(rng.random(len(pairs)) + 0.02 * np.arange(len(pairs)))
    return pairs[order], forces[order]


def _same(a, b) -> bool:
    return (a.dtype == b.dtype and a.shape == b.shape
            and np.array_equal(np.asarray(a).view(np.uint8), np.asarray(b).view(np.uint8)))


def _numpy_canonical(c) -> bool:
    """The numpy duplicate check's canonical test (Snapshot._check_duplicate_contacts)."""
    id1, id2 = c.id1, c.id2
    if not (np.all(id1[1:] >= id1[:-1]) and np.all(id1 < id2)):
        return False
    return not np.any((id1[1:] == id1[:-1]) & (id2[1:] <= id2[:-1]))


@needs_kernel
@pytest.mark.parametrize("n_ids,m,lo,repeats,self_contact", [
    (500, 1400, 1, 0, False), (500, 1400, 1, 40, False), (300, 900, 1000, 0, False),
    (300, 900, 1, 0, True), (50, 3, 7, 0, False), (40, 1, 1, 0, False),
    (20, 300, 1, 30, False)])  # a hub (>32 contacts of one id1): its sort is qsort's
def test_frame_contacts_by_the_kernel_equal_the_numpy_path(n_ids, m, lo, repeats,
                                                           self_contact):
    rng = np.random.default_rng(n_ids + m + repeats)
    pairs, forces = _raw_rows(rng, n_ids, m, lo, repeats, self_contact)
    want = canonical_contacts(pairs, forces)
    got, rows, canonical = _frame_contacts(pairs, forces, lo, n_ids)
    for name in ("id1", "id2", "force", "branch"):
        assert _same(getattr(got, name), getattr(want, name)), name
    assert rows is not None
    assert _same(rows[0], want.id1 - lo) and _same(rows[1], want.id2 - lo)
    assert canonical == _numpy_canonical(want) == (not repeats and not self_contact)
    # ids outside lo .. lo + n - 1 (or no dense ids): the same contacts, no rows
    got, rows, _ = _frame_contacts(pairs, forces, lo + n_ids, n_ids)
    assert rows is None and _same(got.id1, want.id1) and _same(got.branch, want.branch)
    assert _frame_contacts(pairs, forces, lo, 0)[1] is None


@needs_kernel
def test_what_the_frame_kernel_declines_goes_the_numpy_way():
    rng = np.random.default_rng(5)
    pairs, forces = _raw_rows(rng, 200, 600, repeats=10)
    m = len(pairs)
    # a repeated pair with a NaN branch (numpy's lexsort puts NaN last), ids spread wider
    # than the counting sort takes, an id beyond 2^53
    nan = forces.copy()
    a, b = pairs[:, 0], pairs[:, 1]
    key = np.minimum(a, b) * 1000 + np.maximum(a, b)
    _, first, counts = np.unique(key, return_index=True, return_counts=True)
    nan[first[counts > 1][0], 4] = np.nan
    wide = pairs.copy()
    wide[0] = [1e12 + 1, 1e12]  # id1 spread over 10^12
    huge = pairs.copy()
    huge[2, 1] = 2.0 ** 60
    for p, f in ((pairs, nan), (wide, forces), (huge, forces)):
        out = [np.empty(m, np.int64) for _ in range(4)]
        status, _ = compiled.frame_contacts(np.ascontiguousarray(p), np.ascontiguousarray(f),
                                            1, 200, out[0], out[1], np.empty((m, 2)),
                                            np.empty((m, 2)), out[2], out[3])
        assert status == 1
        got, rows, canonical = _frame_contacts(p, f, 1, 200)
        want = canonical_contacts(p, f)
        assert rows is None and not canonical
        for name in ("id1", "id2", "force", "branch"):
            assert np.array_equal(getattr(got, name), getattr(want, name), equal_nan=True)


@needs_kernel
@pytest.mark.parametrize("n_ids,m,lo,repeats,self_contact,periodic,tilt", [
    (500, 1400, 1, 0, False, True, 0.0), (500, 1400, 1, 40, False, True, 3.1),
    (300, 900, 1000, 0, False, False, 0.0), (300, 900, 1, 0, True, True, -2.0),
    (50, 3, 7, 0, False, True, 0.0), (20, 300, 1, 30, False, True, 0.5),
    (40, 0, 1, 0, False, True, 0.0)])
def test_one_pass_frame_kernel_equals_the_two_kernels(n_ids, m, lo, repeats, self_contact,
                                                      periodic, tilt):
    """frame_contacts_geometry = frame_contacts, then frame_geometry on the snapshot: the
    same arrays to the bit, the same cache entries (shifts, largest overlap, finiteness),
    with bad branch vectors (not cached), a NaN force and NaN radius among them."""
    rng = np.random.default_rng(n_ids + m + repeats + int(periodic))
    pairs, forces = _raw_rows(rng, n_ids, m, lo, repeats, self_contact)
    cell = Cell.from_bounds(0.0, 17.0, -1.0, 12.0, tilt, periodic=periodic)
    x = rng.uniform(-5.0, 20.0, (n_ids, 2))
    radius = rng.uniform(0.4, 0.6, n_ids)
    if len(pairs) > 10:
        forces[5, 4] += 100.0  # a branch vector off the positions
        forces[6, 1] = np.nan
        radius[3] = np.nan
    for radii in (radius, None):
        got = _frame_contacts_geometry(pairs, forces, lo, x, radii, cell)
        assert got is not None
        contacts, rows, canonical, cache, (kept_pairs, order) = got
        want_order = np.empty(len(pairs), np.int64)
        want, want_rows, want_canonical = _frame_contacts(pairs, forces, lo, n_ids,
                                                          want_order)
        # the sort's order, and the pairs it sorted (for the next frame's build_frame)
        assert _same(order, want_order) and _same(kept_pairs, pairs.reshape(-1, 2))
        for name in ("id1", "id2", "force", "branch"):
            assert _same(getattr(contacts, name), getattr(want, name)), name
        assert _same(rows[0], want_rows[0]) and _same(rows[1], want_rows[1])
        assert canonical == want_canonical
        snap = Snapshot(cell, np.arange(lo, lo + n_ids), x, want, radii=radii)
        snap._cache["contact_indices"] = want_rows
        _frame_geometry(snap)
        want_cache = {k: snap._cache[k] for k in ("finite", "contact_shifts", "max_overlap")
                      if k in snap._cache}
        assert set(cache) == set(want_cache)
        assert cache["finite"] == want_cache["finite"]
        if "contact_shifts" in cache:
            assert _same(cache["contact_shifts"], want_cache["contact_shifts"])
        if "max_overlap" in cache:
            assert np.array_equal(cache["max_overlap"], want_cache["max_overlap"],
                                  equal_nan=True)
    # an id outside the atoms' range, or not finite: declined, for the two-step path
    for bad in (lo + n_ids, lo - 1, np.nan):
        if len(pairs):
            beyond = pairs.copy()
            beyond[len(pairs) // 2, 1] = bad
            assert _frame_contacts_geometry(beyond, forces, lo, x, radius, cell) is None


@needs_kernel
@pytest.mark.parametrize("int_type,columns,lo", [(np.int32, 3, 1), (np.int64, 2, 1000),
                                                 (np.int32, 3, -5)])
def test_frame_atoms_by_the_kernel_equal_the_numpy_path(int_type, columns, lo):
    """Atoms as LAMMPS hands them over (positions an (N, 2) view of an (nmax, 3) array,
    int32 or int64 ids, types and packed image flags): the same frame with and without
    the kernel; ids that are not lo .. lo + N - 1 once each go the numpy way."""
    rng = np.random.default_rng(abs(int(lo)) + columns)
    raw, meta, _ = _raw_frame(rng, shuffle_ids=True, id_offset=lo)
    n = len(raw["id"])
    store = rng.standard_normal((n + 7, columns))  # LAMMPS's nmax rows
    store[:n, :2] = raw["x"]
    raw["x"] = store[:n, :2]
    raw["id"] = raw["id"].astype(int_type)
    raw["type"] = rng.integers(1, 4, n).astype(int_type)
    ix, iy = rng.integers(-3, 4, n), rng.integers(-3, 4, n)
    raw["image"] = ((ix + 512) | ((iy + 512) << 10) | (512 << 20)).astype(int_type)
    got = _frame_atoms(raw)
    assert got is not None and got[0] == lo
    frame = build_frame(raw, meta)
    with kernel.disabled():
        want = build_frame(raw, meta)
    a, b = frame.snapshot, want.snapshot
    for name in ("ids", "positions", "radii", "image"):
        assert _same(getattr(a, name), getattr(b, name)), name
    assert _same(frame.atom_types, want.atom_types)
    assert np.array_equal(a.image, np.column_stack([ix, iy])[np.argsort(raw["id"])])
    for edit in ("twice", "gap"):
        bad = dict(raw, id=raw["id"].copy())
        bad["id"][3] = bad["id"][4] if edit == "twice" else lo + n + 10
        assert _frame_atoms(bad) is None
        frame = build_frame(bad, meta)
        with kernel.disabled():
            want = build_frame(bad, meta)
        assert _same(frame.snapshot.ids, want.snapshot.ids)
        assert _same(frame.snapshot.positions, want.snapshot.positions)


@needs_kernel
def test_no_contacts_in_a_frame():
    got, rows, canonical = _frame_contacts(np.zeros((0, 2)), np.zeros((0, 6)), 1, 10)
    want = canonical_contacts(np.zeros((0, 2)), np.zeros((0, 6)))
    assert len(got) == 0 and got.branch.shape == want.branch.shape == (0, 2)
    assert rows is not None and len(rows[0]) == 0 and canonical


@needs_kernel
def test_largest_overlap_by_the_kernel_equals_numpy():
    rng = np.random.default_rng(2)
    n, m = 300, 900
    radii = rng.uniform(0.4, 0.6, n)
    i1, i2 = rng.integers(0, n, m), rng.integers(0, n, m)
    branch = rng.standard_normal((m, 2))
    want = _max_overlap(radii, i1, i2, branch)
    with kernel.disabled():
        numpy_value = _max_overlap(radii, i1, i2, branch)
    assert want == numpy_value
    radii[i1[5]] = np.nan
    assert np.isnan(_max_overlap(radii, i1, i2, branch))
    with kernel.disabled():
        assert np.isnan(_max_overlap(radii, i1, i2, branch))
    with pytest.raises(ValueError, match="row out of range"):
        compiled.max_overlap(radii, np.array([n]), np.array([0]), np.zeros((1, 2)))


def _raw_frame(rng, n: int = 400, shuffle_ids: bool = True, id_offset: int = 1):
    """Raw arrays of a small periodic frame as LAMMPS gives them: a jittered triangular
    lattice, neighbours in contact, ids in a spatial order, branch = x_i - x_j of the
    interacting image (one image of a pair)."""
    from dem_strain.scenes import SQRT3_2
    nx = int(np.sqrt(n))
    ny = nx + (nx % 2)
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy")
    x = np.column_stack([(i + 0.5 * (j % 2)).ravel(), (j * SQRT3_2).ravel()])
    x += rng.uniform(-1e-3, 1e-3, x.shape)
    lx, ly = float(nx), float(ny * SQRT3_2)
    N = len(x)
    ids = np.arange(id_offset, id_offset + N)
    if shuffle_ids:
        ids = rng.permutation(ids)
    H = np.array([[lx, 0.0], [0.0, ly]])
    sep = x[None, :, :] - x[:, None, :]  # x_j - x_i
    sep -= np.rint(sep / [lx, ly]) * [lx, ly]
    d = np.hypot(sep[..., 0], sep[..., 1])
    a, b = np.nonzero(np.triu(d < 1.05, 1))
    branch = -sep[a, b]  # x_i - x_j(image)
    forces = np.column_stack([rng.standard_normal((len(a), 4)), branch])
    pairs = np.column_stack([ids[a], ids[b]]).astype(float)
    swap = rng.random(len(a)) < 0.5
    pairs[swap] = pairs[swap][:, ::-1]
    forces[swap] *= -1.0  # the pair seen from the other side
    image = np.full(N, 512 | (512 << 10) | (512 << 20), np.int64)
    raw = {"id": ids.astype(np.int32), "type": np.ones(N, np.int32), "x": x,
           "radius": np.full(N, 0.51), "image": image.astype(np.int32), "pairs": pairs,
           "forces": forces}
    meta = {"timestep": 10, "bounds": (0.0, lx, 0.0, ly, 0.0), "periodic": True,
            "natoms": N, "pressure": (1.0, 1.0, 0.0), "kinetic_energy": 0.0,
            "walls": None, "n_walls": 0}
    return raw, meta, H


@pytest.mark.parametrize("shuffle_ids,id_offset", [(True, 1), (False, 1), (True, 500)])
def test_a_frame_knows_what_its_snapshot_would_find(shuffle_ids, id_offset):
    rng = np.random.default_rng(11)
    raw, meta, _ = _raw_frame(rng, shuffle_ids=shuffle_ids, id_offset=id_offset)
    frame = build_frame(raw, meta)
    snap = frame.snapshot
    fresh = replace(snap, _cache={})  # the same arrays, nothing known
    if compiled is not None:
        assert snap._cache["id_table"] == (id_offset, None)
        assert snap._cache.get("canonical_contacts") is True
        i1, i2 = snap._cache["contact_indices"]
        f1, f2 = fresh.contact_indices()
        assert _same(i1, f1) and _same(i2, f2)
    assert fresh._id_table() == snap._id_table()
    with kernel.disabled():
        reference = build_frame(raw, meta).snapshot
    for name in ("id1", "id2", "force", "branch"):
        assert _same(getattr(snap.contacts, name), getattr(reference.contacts, name))
    assert _same(snap.ids, reference.ids) and _same(snap.positions, reference.positions)
    if compiled is not None:  # what the frame's one pass cached, recomputed
        assert set(snap._cache["finite"]) == {"positions", "radii", "force", "branch"}
        want = fresh.validated().contact_shifts()
        assert _same(snap._cache["contact_shifts"], want)
        assert "branch_vectors" not in snap._cache  # the contacts carry them
        with kernel.disabled():
            numpy_fresh = replace(snap, _cache={}).validated()
            assert _same(numpy_fresh.contact_shifts(), want)
            i1, i2 = numpy_fresh.contact_indices()
            assert snap._cache["max_overlap"] == _max_overlap(snap.radii, i1, i2,
                                                              snap.contacts.branch)
    snap.validated()
    assert _same(snap.contact_shifts(), fresh.validated().contact_shifts())
    assert blowup_reason(frame, 0.5, 1e4) is None


@pytest.mark.parametrize("edit,msg", [
    ("branch", "branch vector of contact .* does not match the positions"),
    ("nan_branch", "contact branch vectors contain NaN"),
    ("nan_force", "contact forces contain NaN"),
    ("nan_position", "particle positions contain NaN"),
    ("nan_radius", "radii contain NaN"),
    ("self", "contact of particle .* with itself")])
def test_a_bad_frame_gets_the_same_error_with_and_without_the_kernel(edit, msg):
    rng = np.random.default_rng(14)
    raw, meta, _ = _raw_frame(rng)
    if edit == "branch":
        raw["forces"][7, 4] += 0.3
    elif edit == "nan_branch":
        raw["forces"][7, 5] = np.nan
    elif edit == "nan_force":
        raw["forces"][7, 2] = np.inf
    elif edit == "nan_position":
        raw["x"][5, 1] = np.nan
    elif edit == "nan_radius":
        raw["radius"][5] = np.nan
    else:
        raw["pairs"][7, 1] = raw["pairs"][7, 0]
    errors = []
    for disabled in (False, True):
        with (kernel.disabled() if disabled else nullcontext()):
            with pytest.raises(InputError, match=msg) as err:
                build_frame(raw, meta).snapshot.validated()
            errors.append(str(err.value))
    assert errors[0] == errors[1]
    if edit in ("nan_force", "nan_position"):
        for disabled in (False, True):
            with (kernel.disabled() if disabled else nullcontext()):
                bad = blowup_reason(build_frame(raw, meta), 0.5, 1e4)
            assert bad == ("non-finite contact forces" if edit == "nan_force"
                           else "non-finite positions")


def test_a_frame_with_a_pair_twice_still_gets_the_duplicate_check():
    rng = np.random.default_rng(12)
    raw, meta, _ = _raw_frame(rng)
    raw["pairs"] = np.concatenate([raw["pairs"], raw["pairs"][:1]])
    raw["forces"] = np.concatenate([raw["forces"], raw["forces"][:1]])
    frame = build_frame(raw, meta)
    assert "canonical_contacts" not in frame.snapshot._cache
    with pytest.raises(InputError, match="duplicate contact"):
        frame.snapshot.validated()


def test_a_blown_up_frame_is_named_with_and_without_the_kernel():
    rng = np.random.default_rng(13)
    raw, meta, _ = _raw_frame(rng)
    raw["forces"][3, 4:6] *= 0.1  # a pair 10x closer: (1.02 - 0.1) / 0.51 = 1.8 radii
    for disabled in (False, True):
        if disabled:
            with kernel.disabled():
                bad = blowup_reason(build_frame(raw, meta), 0.5, 1e4)
        else:
            bad = blowup_reason(build_frame(raw, meta), 0.5, 1e4)
        assert bad is not None and bad.startswith("overlap 1.8 of the smaller radius")


@needs_kernel
def test_rows_with_a_non_zero_shift_by_the_kernel_equal_numpy():
    rng = np.random.default_rng(15)
    for e in (0, 1, 7, 2000):
        a = rng.integers(-2, 3, (e, 2)) * (rng.random((e, 1)) < 0.1)
        want = np.flatnonzero((a[:, 0] != 0) | (a[:, 1] != 0))
        for dtype in (np.int64, np.int32):  # a network's shifts are int32
            out = np.empty(e, np.int64)
            k = compiled.nonzero_rows(np.ascontiguousarray(a, dtype), out)
            assert np.array_equal(out[:k], want), dtype
    with pytest.raises(ValueError, match="int32 or int64"):
        compiled.nonzero_rows(np.zeros((3, 2), np.int16), np.empty(3, np.int64))


# the overlapped frame: made without forces, completed with them ----------------------------
def _frames_equal(a, b) -> None:
    sa, sb = a.snapshot, b.snapshot
    for name in ("ids", "positions", "radii", "image"):
        assert _same(getattr(sa, name), getattr(sb, name)), name
    for name in ("id1", "id2", "force", "branch"):
        assert _same(getattr(sa.contacts, name), getattr(sb.contacts, name)), name
    assert _same(sa.cell.matrix, sb.cell.matrix) and sa.timestep == sb.timestep
    for key in ("id_table", "canonical_contacts", "max_overlap"):
        assert sa._cache.get(key) == sb._cache.get(key), key
    assert set(sa._cache["finite"]) == set(sb._cache["finite"])
    for k in (0, 1):
        assert _same(sa._cache["contact_indices"][k], sb._cache["contact_indices"][k])
    assert _same(sa._cache["contact_shifts"], sb._cache["contact_shifts"])
    assert _same(a.pressure, b.pressure) and a.natoms == b.natoms


@needs_kernel
@pytest.mark.parametrize("shuffle_ids,id_offset", [(True, 1), (False, 1), (True, 500)])
def test_a_frame_completed_with_its_forces_is_the_frame_made_at_once(shuffle_ids, id_offset):
    from dem_strain.protocols.frames import complete_frame
    rng = np.random.default_rng(21)
    raw, meta, _ = _raw_frame(rng, shuffle_ids=shuffle_ids, id_offset=id_offset)
    geometry = build_frame({k: v for k, v in raw.items() if k != "forces"}, meta,
                           geometry_only=True)
    c = geometry.snapshot.contacts
    assert c.branch is None and not c.force.any()
    whole = complete_frame(geometry, raw["forces"])
    assert whole is not None
    _frames_equal(whole, build_frame(raw, meta))
    # the geometry frame's own image shifts (minimum image) are the complete frame's
    assert _same(geometry.snapshot.contact_shifts(), whole.snapshot.contact_shifts())


@needs_kernel
def test_a_frame_with_a_pair_twice_is_not_completed_but_made_afresh():
    from dem_strain.protocols.frames import complete_frame
    rng = np.random.default_rng(22)
    raw, meta, _ = _raw_frame(rng)
    raw["pairs"] = np.concatenate([raw["pairs"], raw["pairs"][:1, ::-1]])
    raw["forces"] = np.concatenate([raw["forces"], -raw["forces"][:1]])
    geometry = build_frame({k: v for k, v in raw.items() if k != "forces"}, meta,
                           geometry_only=True)
    assert complete_frame(geometry, raw["forces"]) is None
    assert complete_frame(geometry, raw["forces"][:-1]) is None  # rows do not match


def test_frame_forces_orders_like_the_sort():
    if compiled is None:
        pytest.skip("compiled kernel not built")
    rng = np.random.default_rng(23)
    pairs, forces = _raw_rows(rng, 500, 1400)
    m = len(pairs)
    id1, id2, rows1, rows2, order = (np.empty(m, np.int64) for _ in range(5))
    force, branch = np.empty((m, 2)), np.empty((m, 2))
    status, _ = compiled.frame_contacts(pairs, forces, 1, 500, id1, id2, force, branch,
                                        rows1, rows2, order)
    assert status == 0 and sorted(order.tolist()) == list(range(m))
    # the pairs alone (before pair/local) sort the same way: no pair is there twice
    ids_only = [np.empty(m, np.int64) for _ in range(5)]
    nothing = np.empty(0)
    assert compiled.frame_contacts(pairs, b"", 1, 500, ids_only[0], ids_only[1], nothing,
                                   nothing, *ids_only[2:])[0] == 0
    for got, want in zip(ids_only, (id1, id2, rows1, rows2, order)):
        assert _same(got, want)
    again, again_branch = np.empty((m, 2)), np.empty((m, 2))
    compiled.frame_forces(pairs, forces, order, again, again_branch)
    assert _same(again, force) and _same(again_branch, branch)
    order[3] = m
    with pytest.raises(ValueError, match="order out of range"):
        compiled.frame_forces(pairs, forces, order, again, again_branch)


# the next frame in the contact order of the frame before (build_frame's like) -------------
def _moved(raw, meta, rng, pairs=None):
    """The next step's raw arrays: atoms moved a little, new forces, the same pairs (or
    ``pairs``), the same branch vectors."""
    nxt = dict(raw, x=raw["x"] + rng.uniform(-1e-5, 1e-5, raw["x"].shape),
               forces=np.column_stack([rng.standard_normal((len(raw["forces"]), 4)),
                                       raw["forces"][:, 4:]]))
    if pairs is not None:
        nxt["pairs"] = pairs
    return nxt, dict(meta, timestep=meta["timestep"] + 10)


@needs_kernel
@pytest.mark.parametrize("shuffle_ids,id_offset", [(True, 1), (False, 1), (True, 500)])
def test_a_frame_with_the_pairs_of_the_frame_before_is_the_frame_made_at_once(
        shuffle_ids, id_offset):
    rng = np.random.default_rng(31)
    raw, meta, _ = _raw_frame(rng, shuffle_ids=shuffle_ids, id_offset=id_offset)
    first = build_frame(raw, meta)
    order = first.snapshot._cache["pair_rows"][1]
    raw2, meta2 = _moved(raw, meta, rng)
    ordered = build_frame(raw2, meta2, like=first)
    _frames_equal(ordered, build_frame(raw2, meta2))
    # the order taken over, not sorted again
    assert ordered.snapshot._cache["pair_rows"][1] is order
    # the pairs kept are a copy: LAMMPS rewrites its own arrays on the next step
    raw["pairs"][:] = -1.0
    assert not np.any(first.snapshot._cache["pair_rows"][0] == -1.0)


@needs_kernel
def test_a_frame_whose_pairs_changed_is_sorted_afresh():
    rng = np.random.default_rng(32)
    raw, meta, _ = _raw_frame(rng)
    first = build_frame(raw, meta)
    swapped = raw["pairs"].copy()
    swapped[[3, 4]] = swapped[[4, 3]]  # the neighbour list rebuilt: another row order
    for pairs in (swapped, raw["pairs"][:-1]):
        raw2, meta2 = _moved(raw, meta, rng, pairs)
        if len(pairs) < len(raw["pairs"]):
            raw2["forces"] = raw2["forces"][:-1]  # a contact broken
        else:
            raw2["forces"][[3, 4]] = raw2["forces"][[4, 3]]
        got = build_frame(raw2, meta2, like=first)
        _frames_equal(got, build_frame(raw2, meta2))
        assert got.snapshot._cache["pair_rows"][1] is not first.snapshot._cache["pair_rows"][1]


@needs_kernel
def test_pairs_compared_whatever_their_layout():
    """The pairs of the frame before are found in a strided view (LAMMPS's arrays need not
    be contiguous) as in a contiguous copy (a changed pair: the test above)."""
    rng = np.random.default_rng(33)
    raw, meta, _ = _raw_frame(rng)
    first = build_frame(raw, meta)
    order = first.snapshot._cache["pair_rows"][1]
    wide = np.column_stack([raw["pairs"], np.zeros(len(raw["pairs"]))])
    for pairs, same in ((wide[:, :2], True), (raw["pairs"].copy(), True)):
        raw2, meta2 = _moved(raw, meta, rng, pairs)
        got = build_frame(raw2, meta2, like=first)
        _frames_equal(got, build_frame(raw2, meta2))
        assert (got.snapshot._cache["pair_rows"][1] is order) == same


def test_in_situ_analysis_takes_a_second_thread_only_where_a_core_is_spare(monkeypatch):
    import sys
    import types
    from dem_strain.protocols import insitu
    monkeypatch.setattr(insitu.os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    monkeypatch.delitem(sys.modules, "mpi4py.MPI", raising=False)
    assert insitu.spare_core_threads() == 2
    monkeypatch.setattr(insitu.os, "sched_getaffinity", lambda pid: {0}, raising=False)
    assert insitu.spare_core_threads() == 1                     # one core
    monkeypatch.setattr(insitu.os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    fake = types.SimpleNamespace(Is_initialized=lambda: True,
                                 COMM_WORLD=types.SimpleNamespace(Get_size=lambda: 2))
    monkeypatch.setitem(sys.modules, "mpi4py.MPI", fake)
    assert insitu.spare_core_threads() == 1                     # two MPI ranks
    fake.COMM_WORLD = types.SimpleNamespace(Get_size=lambda: 1)
    assert insitu.spare_core_threads() == 2                     # MPI, one rank
    monkeypatch.setattr(insitu, "IN_ANALYSIS_WORKER", True)
    assert insitu.spare_core_threads() == 1                     # the worker, beside LAMMPS
    # one thread unless asked; None decides on the first frame
    assert insitu.InSituTrajectory().threads == 1
    assert insitu.InSituTrajectory(threads=None).threads is None
    assert insitu.InSituTrajectory(threads=2).trajectory.threads == 2
