"""The shortcuts of the vectorised fast path give what the plain formulations give."""

from __future__ import annotations

import numpy as np
import pytest

from dem_strain import scenes
from dem_strain.errors import InputError
from dem_strain.network import fast, graph
from dem_strain.readers._io import parse_block
from dem_strain.snapshot import Cell, Contacts, Snapshot


def test_pseudo_angle_orders_like_atan2():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(5000, 2))
    v[:8] = [[1, 0], [-1, 0], [0, 1], [0, -1], [-1, -0.0], [2, 2], [-3, 3], [0, 0]]
    p = fast.pseudo_angle(v)
    a = np.arctan2(v[:, 1], v[:, 0])
    assert np.array_equal(np.argsort(p, kind="stable"), np.argsort(a, kind="stable"))
    assert p[7] == 0.0 and abs(p).max() <= 2.0


def test_vertex_angle_order_matches_lexsort_and_falls_back():
    rng = np.random.default_rng(2)
    tail = rng.integers(0, 300, 4000)
    angle = rng.uniform(-2, 2, 4000)
    order, _, _, _ = fast._order_by_vertex_and_angle(tail, angle)
    assert np.array_equal(order, np.lexsort((angle, tail)))
    # two angles at one vertex closer than the float key resolves: exact order still
    tail = np.array([5, 5, 5, 1])
    angle = np.array([0.3 + 1e-15, 0.3, -1.0, 0.0])
    order, t, _, _ = fast._order_by_vertex_and_angle(tail, angle)
    assert t is not None  # the tie sent it down the exact path
    assert np.array_equal(order, np.lexsort((angle, tail)))


def _reference_next(graph_, tail, vec):
    """The textbook rotation system: lexsort by (vertex, atan2), previous ccw of the twin."""
    n = len(tail)
    angle = np.arctan2(vec[:, 1], vec[:, 0])
    order = np.lexsort((angle, tail))
    rank = np.empty(n, np.int64)
    rank[order] = np.arange(n)
    degree = np.bincount(tail, minlength=graph_.n_vertices)
    start = np.concatenate([[0], np.cumsum(degree)[:-1]])
    twin = np.arange(n) ^ 1
    r, v = rank[twin], tail[twin]
    return order[np.where(r > start[v], r - 1, start[v] + degree[v] - 1)]


def _reference_prefix(nxt, face, root, shift):
    succ = nxt.copy()
    succ[root[face[nxt]] == nxt] = -1
    suffix = shift.copy()
    active = succ >= 0
    while active.any():
        idx = np.flatnonzero(active)
        s = succ[idx]
        suffix[idx] += suffix[s]
        succ[idx] = succ[s]
        active = succ >= 0
    return -suffix


@pytest.mark.parametrize("kind", ["lattice", "delaunay"])
def test_rotation_system_faces_and_shifts_match_plain_versions(kind):
    s = (scenes.disordered_lattice(500) if kind == "lattice" else scenes.random_loaded_network(300))
    g = graph.build_graph(s.validated())
    tail, vec, shift = fast.half_edges(g)
    nxt = fast.next_half_edge(g, tail, vec)
    assert np.array_equal(nxt, _reference_next(g, tail, vec))
    n_faces, face = fast.label_cycles(nxt)
    root = fast.face_roots(face, n_faces)
    slow_root = np.full(n_faces, len(face))
    np.minimum.at(slow_root, face, np.arange(len(face)))
    assert np.array_equal(root, slow_root)
    assert np.array_equal(fast.prefix_shifts(nxt, face, root, shift),
                          _reference_prefix(nxt, face, root, shift))


def _plain_cycle_labels(nxt):
    label = np.full(len(nxt), -1)
    count = 0
    for start in range(len(nxt)):  # smallest member first: labels in that order
        if label[start] < 0:
            i = start
            while label[i] < 0:
                label[i] = count
                i = nxt[i]
            count += 1
    return count, label


@pytest.mark.parametrize("seed", range(6))
def test_cycle_labels_by_pointer_jumping_match_a_plain_walk(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 3000))
    # a random permutation made of cycles of mixed lengths (fixed points to a few hundred)
    perm = rng.permutation(n)
    nxt = np.empty(n, np.int64)
    cuts = np.unique(np.r_[0, rng.integers(0, n, size=int(rng.integers(1, 60))), n])
    for a, b in zip(cuts[:-1], cuts[1:]):
        members = perm[a:b]
        nxt[members] = np.roll(members, -1)
    count, label = fast.label_cycles(nxt)
    want_count, want = _plain_cycle_labels(nxt)
    assert count == want_count
    assert np.array_equal(label, want)


def test_sparse_ids_use_the_sorted_search_and_name_unknown_ids():
    cell = Cell((0, 0), ((10, 0), (0, 10)))
    ids = np.array([10 ** 9, 5, 77])
    s = Snapshot(cell, ids, np.zeros((3, 2)), Contacts.empty())
    assert s._id_table() is None
    assert np.array_equal(s.index_of(np.array([77, 10 ** 9])), [2, 0])
    dense = Snapshot(cell, np.array([3, 1, 2]), np.zeros((3, 2)), Contacts.empty())
    assert dense._id_table() is not None
    assert np.array_equal(dense.index_of(np.array([1, 2, 3])), [1, 2, 0])
    with pytest.raises(InputError, match="unknown particle id 9"):
        dense.index_of(np.array([1, 9]))
    dup = Snapshot(cell, np.array([1, 1, 2]), np.zeros((3, 2)), Contacts.empty())
    assert dup._id_table() is None
    with pytest.raises(InputError, match="duplicate particle id 1"):
        dup.validated()


@pytest.mark.parametrize("text", [
    b"1 2 3\n4 5 6\n",            # ours: no trailing space
    b"1 2 3 \n4 5 6 \n",          # LAMMPS: one trailing space
    b"1  2 3\n4 5 6\n",           # two spaces: general path
    b" 1 2 3\n\t4 5 6\n",         # leading space, tab: general path
    b"1 2 3\r\n4 5 6\r\n",        # CRLF
    b"1 2 3 \n4 5 6\n",           # mixed trailing spaces
])
def test_single_space_fast_path_equals_general_parse(text):
    arr = parse_block(bytearray(text), 3, file="f", first_line=1)
    np.testing.assert_array_equal(arr, [[1, 2, 3], [4, 5, 6]])


@pytest.mark.parametrize("text, msg", [
    (b"1 2 3 \n4 5 \n", "line 2 has 2 values"),
    (b"1 2 3\n4 5 6 7\n", "line 2 has 4 values"),
    (b"1 2 3\n4 x 6\n", "non-numeric"),
])
def test_fast_path_leaves_the_errors_to_the_general_path(text, msg):
    with pytest.raises(InputError, match=msg):
        parse_block(bytearray(text), 3, file="f", first_line=1)


@pytest.mark.parametrize("seed", [0, 1])
def test_orientation_statistics_equal_the_fabric_module(seed):
    from dem_strain.fabric import anisotropy, fabric_tensor
    from dem_strain.trajectory import _orientation_statistics
    s = scenes.disordered_lattice(600, seed=seed).validated()
    # anisotropic forces so the fits have something to find
    l = s.contact_vectors()
    n = l / np.linalg.norm(l, axis=1)[:, None]
    phi = np.arctan2(n[:, 1], n[:, 0])
    fn = 1.0 + 0.4 * np.cos(2 * (phi - 0.3))
    ft = -0.2 * np.sin(2 * (phi - 0.1))
    force = -fn[:, None] * n + ft[:, None] * np.column_stack([-n[:, 1], n[:, 0]])
    s = Snapshot(s.cell, s.ids, s.positions, Contacts(s.contacts.id1, s.contacts.id2, force,
                                                       s.contacts.branch)).validated()
    fast_ = _orientation_statistics(s)
    np.testing.assert_allclose(np.asarray(fast_["fabric"]), np.asarray(fabric_tensor(l)),
                               atol=1e-14)
    ref = anisotropy(s).as_dict()
    for k, v in ref.items():
        assert fast_["anisotropy"][k] == pytest.approx(v, rel=1e-10, abs=1e-12), k


def test_orientation_statistics_without_branch_vectors():
    from dem_strain.fabric import anisotropy, fabric_tensor
    from dem_strain.trajectory import _orientation_statistics
    s = scenes.random_loaded_network(300, seed=3).validated()
    # anisotropic normal and tangential forces, so that every direction is defined
    l = s.contact_vectors()
    n = l / np.linalg.norm(l, axis=1)[:, None]
    phi = np.arctan2(n[:, 1], n[:, 0])
    force = (-(1.0 + 0.4 * np.cos(2 * (phi - 0.3)))[:, None] * n
             - (0.2 * np.sin(2 * (phi - 0.1)))[:, None] * np.column_stack([-n[:, 1], n[:, 0]]))
    s = Snapshot(s.cell, s.ids, s.positions, Contacts(s.contacts.id1, s.contacts.id2, force,
                                                       s.contacts.branch)).validated()
    bare = Snapshot(s.cell, s.ids, s.positions, Contacts(s.contacts.id1, s.contacts.id2,
                                                          force)).validated()
    fast_ = _orientation_statistics(bare)
    np.testing.assert_allclose(np.asarray(fast_["fabric"]),
                               np.asarray(fabric_tensor(bare.contact_vectors())), atol=1e-14)
    for k, v in anisotropy(bare).as_dict().items():
        assert fast_["anisotropy"][k] == pytest.approx(v, rel=1e-10, abs=1e-12), k
    # the same contacts with their branch vectors: the same numbers
    with_branch = _orientation_statistics(s)
    for k, v in fast_["anisotropy"].items():
        assert with_branch["anisotropy"][k] == pytest.approx(v, rel=1e-12, abs=1e-14), k


def test_ids_in_row_order_need_no_table_and_name_unknown_ids():
    cell = Cell((0, 0), ((10, 0), (0, 10)))
    s = Snapshot(cell, np.arange(5, 15), np.zeros((10, 2)), Contacts.empty())
    assert s._id_table() == (5, None)
    assert np.array_equal(s.index_of(np.array([14, 5, 9])), [9, 0, 4])
    for bad in (4, 15):
        with pytest.raises(InputError, match=f"unknown particle id {bad}"):
            s.index_of(np.array([5, bad]))
    # consecutive but not in row order: the table
    t = Snapshot(cell, np.array([6, 5, 7]), np.zeros((3, 2)), Contacts.empty())
    assert t._id_table()[1] is not None
    assert np.array_equal(t.index_of(np.array([5, 6, 7])), [1, 0, 2])


@pytest.mark.parametrize("rows", [[(1, 2), (1, 3), (1, 3), (2, 3)],    # canonical order
                                  [(1, 3), (2, 3), (1, 2), (3, 1)]])   # any order, reversed
def test_duplicate_contacts_are_found_in_any_order(rows):
    cell = Cell((0, 0), ((10, 0), (0, 10)))
    x = np.array([[1.0, 1.0], [2.0, 1.0], [1.5, 1.8]])
    id1, id2 = np.array(rows).T
    snap = Snapshot(cell, np.array([1, 2, 3]), x, Contacts(id1, id2, np.zeros((4, 2))))
    with pytest.raises(InputError, match="duplicate contact between particles"):
        snap.validated()
    ok = Snapshot(cell, np.array([1, 2, 3]), x,
                  Contacts([1, 1, 2], [2, 3, 3], np.zeros((3, 2)))).validated()
    assert ok.n_contacts == 3


def test_periodic_boundary_stress_is_the_sum_over_crossing_contacts():
    from dem_strain.stress import stress_boundary
    s = scenes.random_loaded_network(300, seed=4).validated()
    s = Snapshot(Cell(s.cell.origin, s.cell.matrix + [[0, 0.3], [0, 0]]), s.ids, s.positions,
                 Contacts(s.contacts.id1, s.contacts.id2, s.contacts.force)).validated()
    n = s.contact_shifts()
    assert np.any(n != 0)
    f, H = s.contacts.force, s.cell.matrix
    want = sum(np.outer(f[c], H @ n[c]) for c in range(len(f))) / s.area
    np.testing.assert_allclose(np.asarray(stress_boundary(s)), want, rtol=0,
                               atol=1e-13 * np.abs(want).max())
