"""Contact network: pruning, faces, areas, polygon vectors; fast path = reference path."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dem_strain.errors import NetworkError
from dem_strain.scenes import (FACES_PER_CELL, LATTICES, lattice, random_periodic_network,
                                 random_planar_network, retilt, walled_lattice)
from dem_strain.network import ContactNetwork
from dem_strain.snapshot import Cell, Contacts, Snapshot
from dem_strain.strain import identity_residual

METHODS = ["fast", "reference"]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("kind", LATTICES)
def test_lattice_faces_obey_euler_on_the_torus(kind, method):
    snap = lattice(kind, 5, 4)
    net = ContactNetwork(method).compute(snap)
    assert net.tessellation.n_faces == FACES_PER_CELL[kind] * 20
    assert net.euler_characteristic() == 0
    assert net.tessellation.outer_face == -1


@pytest.mark.parametrize("tilt", [0.0, 1.0, -2.0])
@pytest.mark.parametrize("kind", LATTICES)
def test_lattice_areas_sum_to_cell_and_identity_holds(kind, tilt):
    snap = lattice(kind, 4, 4)
    if tilt:
        # adding whole cell widths to the tilt keeps the same periodic lattice
        snap = retilt(snap, snap.cell.xy + tilt * snap.cell.lx)
    net = ContactNetwork().compute(snap)
    t = net.tessellation
    assert np.all(t.face_area > 0)
    assert t.face_area.sum() == pytest.approx(snap.cell.area, rel=1e-13)
    assert identity_residual(net) < 1e-12


def test_triangular_polygon_vectors_are_parallel_and_a_over_root3():
    snap = lattice("triangular", 6, 6, spacing=2.0)
    net = ContactNetwork().compute(snap)
    l, h = net.branch_vectors, net.polygon_vectors
    cross = l[:, 0] * h[:, 1] - l[:, 1] * h[:, 0]
    assert np.abs(cross).max() < 1e-12
    assert np.all((l * h).sum(axis=1) > 0)
    np.testing.assert_allclose(np.linalg.norm(h, axis=1), 2.0 / np.sqrt(3), rtol=1e-13)


def test_square_lattice_polygon_vectors_equal_contact_vectors():
    net = ContactNetwork().compute(lattice("square", 4, 3, spacing=1.5))
    np.testing.assert_allclose(net.polygon_vectors, net.branch_vectors, atol=1e-13)


@pytest.mark.parametrize("seed", range(20))
def test_fast_equals_reference_on_random_torus(seed):
    snap = random_periodic_network(60 + 7 * seed, seed=seed)
    a = ContactNetwork("fast").compute(snap)
    b = ContactNetwork("reference").compute(snap)
    np.testing.assert_allclose(a.polygon_vectors, b.polygon_vectors, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.sort(a.tessellation.face_area),
                               np.sort(b.tessellation.face_area), atol=1e-12)
    assert identity_residual(a) < 1e-12 and identity_residual(b) < 1e-12


@pytest.mark.parametrize("seed", range(20))
def test_fast_equals_reference_on_random_plane(seed):
    snap = random_planar_network(50 + 5 * seed, seed=100 + seed)
    a = ContactNetwork("fast").compute(snap)
    b = ContactNetwork("reference").compute(snap)
    np.testing.assert_allclose(a.polygon_vectors, b.polygon_vectors, rtol=0, atol=1e-12)
    assert a.area == pytest.approx(b.area, rel=1e-13)
    assert a.euler_characteristic() == 2
    assert identity_residual(a) < 1e-12


def test_planar_area_is_the_hull_of_a_delaunay_network():
    from scipy.spatial import ConvexHull
    snap = random_planar_network(120, seed=5)
    net = ContactNetwork().compute(snap)
    assert net.area == pytest.approx(ConvexHull(snap.positions).volume, rel=1e-12)


def _add_rattlers_and_chains(snap: Snapshot, rng) -> Snapshot:
    """Append isolated particles and a dangling chain (with forces) hanging off particle 1."""
    n = snap.n_particles
    base = int(snap.ids.max())
    rattlers = snap.positions[:3] + 0.01
    anchor = snap.positions[0]
    chain = anchor + np.array([[0.01, 0.02], [0.02, 0.03], [0.03, 0.05]])
    positions = np.vstack([snap.positions, rattlers, chain])
    ids = np.concatenate([snap.ids, base + 1 + np.arange(6)])
    chain_ids = base + 4 + np.arange(3)
    new1 = np.array([snap.ids[0], chain_ids[0], chain_ids[1]])
    new2 = chain_ids
    pos_of = dict(zip(ids.tolist(), positions))
    branch = np.array([pos_of[a] - pos_of[b] for a, b in zip(new1, new2)])
    c = snap.contacts
    contacts = Contacts(np.concatenate([c.id1, new1]), np.concatenate([c.id2, new2]),
                        np.vstack([c.force, rng.standard_normal((3, 2))]),
                        np.vstack([-snap.branch_vectors(), branch]))
    del n
    return Snapshot(cell=snap.cell, ids=ids, positions=positions, contacts=contacts).validated()


@pytest.mark.parametrize("periodic", [True, False])
def test_rattlers_and_dangling_chains_change_nothing(periodic, rng):
    snap = random_periodic_network(80, seed=3) if periodic else random_planar_network(80, seed=3)
    more = _add_rattlers_and_chains(snap, rng)
    a = ContactNetwork().compute(snap)
    b = ContactNetwork().compute(more)
    assert b.graph.pruning.n_rattlers == 3
    assert b.graph.pruning.n_dangling == 3
    assert b.n_rattlers == 6 + a.n_rattlers
    np.testing.assert_allclose(b.polygon_vectors, a.polygon_vectors, atol=1e-13)
    assert b.area == pytest.approx(a.area, rel=1e-14)


def test_floating_cluster_is_dropped_and_counted():
    snap = lattice("triangular", 6, 6)
    # remove all contacts of particle 1 except a triangle with a new pair of particles
    c = snap.contacts
    keep = (c.id1 != 1) & (c.id2 != 1)
    p = snap.positions[0]
    extra_pos = np.array([p + [0.3, 0.0], p + [0.15, 0.26]])
    ids = np.concatenate([snap.ids, [1000, 1001]])
    pos = np.vstack([snap.positions, extra_pos])
    id1 = np.concatenate([c.id1[keep], [1, 1, 1000]])
    id2 = np.concatenate([c.id2[keep], [1000, 1001, 1001]])
    lookup = dict(zip(ids.tolist(), pos))
    branch_new = np.array([lookup[a] - lookup[b] for a, b in zip([1, 1, 1000], [1000, 1001, 1001])])
    branch = np.vstack([c.branch[keep], branch_new])
    s2 = Snapshot(cell=snap.cell, ids=ids, positions=pos,
                  contacts=Contacts(id1, id2, np.zeros((len(id1), 2)), branch)).validated()
    net = ContactNetwork().compute(s2)
    assert net.graph.pruning.n_floating == 3
    assert identity_residual(net) < 1e-12


def _with_floating_triangle(snap, pid, side):
    """``snap`` without particle ``pid`` (and its contacts) and with a triangle of three new
    particles, touching only each other, where it was: a floating cluster inside a void."""
    c = snap.contacts
    keep = (c.id1 != pid) & (c.id2 != pid)
    row = int(np.flatnonzero(snap.ids == pid)[0])
    centre = snap.positions[row]
    others = np.flatnonzero(snap.ids != pid)
    holed = replace(snap, ids=snap.ids[others], positions=snap.positions[others],
                    radii=None, image=None, _cache={},
                    contacts=Contacts(c.id1[keep], c.id2[keep], c.force[keep],
                                      c.branch[keep] if c.branch is not None else None))
    corners = centre + side * np.array([[0.0, 0.577], [-0.5, -0.289], [0.5, -0.289]])
    new_ids = np.array([10 ** 6, 10 ** 6 + 1, 10 ** 6 + 2])
    tri_1, tri_2 = np.array([0, 1, 2]), np.array([1, 2, 0])
    branch = None if c.branch is None else np.vstack(
        [c.branch[keep], corners[tri_1] - corners[tri_2]])
    floating = replace(holed, ids=np.concatenate([holed.ids, new_ids]),
                       positions=np.vstack([holed.positions, corners]), _cache={},
                       contacts=Contacts(np.concatenate([holed.contacts.id1, new_ids[tri_1]]),
                                         np.concatenate([holed.contacts.id2, new_ids[tri_2]]),
                                         np.zeros((len(keep[keep]) + 3, 2)), branch))
    return holed.validated(), floating.validated()


@pytest.mark.parametrize("scene", ["periodic", "walls", "free"])
def test_floating_cluster_in_a_void_is_caught_by_the_tessellation(scene):
    # The fast path skips the connected components: a second component must make the
    # tessellation fail (second outer face, V - E + F off), and then be pruned.
    from dem_strain.network import fast
    from dem_strain.network.graph import build_graph
    base = {"periodic": lambda: lattice("triangular", 6, 6),
            "walls": lambda: walled_lattice(6, jitter=0.1, seed=3),
            "free": lambda: random_planar_network(60, seed=5)}[scene]()
    pid = int(base.ids[np.argmin(np.linalg.norm(
        base.positions - base.positions.mean(axis=0), axis=1))])  # an interior particle
    holed, floating = _with_floating_triangle(base, pid, side=0.05)
    with pytest.raises(NetworkError):
        fast.tessellate(build_graph(floating, floating=False))
    # dropped from the rotation system already built: the same graph and faces as pruned
    # before tessellating
    graph, tess = fast.tessellate_main_component(build_graph(floating, floating=False))
    pruned = build_graph(floating)
    for name in ("positions", "vertex_kind", "particle", "tail", "head", "edge_vector",
                 "shift", "edge_kind", "contact"):
        assert np.array_equal(getattr(graph, name), getattr(pruned, name)), name
    assert np.array_equal(graph.pruning.kept, pruned.pruning.kept)
    want_tess = fast.tessellate(pruned)
    assert np.array_equal(tess.polygon_vectors, want_tess.polygon_vectors)
    assert np.array_equal(tess.left_face, want_tess.left_face)
    want = ContactNetwork().compute(holed)
    for method in ("fast", "reference"):
        net = ContactNetwork(method).compute(floating)
        assert net.graph.pruning.n_floating == 3
        assert net.n_particles == want.n_particles
        np.testing.assert_allclose(net.polygon_vectors, want.polygon_vectors, atol=1e-13)
        assert abs(net.area - want.area) < 1e-12 * want.area


def test_non_percolating_strip_is_an_error():
    snap = lattice("square", 4, 4)
    c = snap.contacts
    horizontal = np.abs(c.branch[:, 1]) < 1e-12
    strip = Snapshot(cell=snap.cell, ids=snap.ids, positions=snap.positions,
                     contacts=Contacts(c.id1[horizontal], c.id2[horizontal],
                                       c.force[horizontal], c.branch[horizontal]),
                     source="strip.dump", frame=0).validated()
    with pytest.raises(NetworkError, match="percolate") as err:
        ContactNetwork().compute(strip)
    assert "strip.dump" in str(err.value)


@pytest.mark.parametrize("method", METHODS)
def test_crossing_contacts_are_reported_by_name(method):
    snap = lattice("square", 4, 4)
    pos = snap.positions
    # add both diagonals of one square: they cross each other
    i, j, k, m = 5, 10, 6, 9  # ids of a unit square's corners: (1,1),(2,2),(2,1),(1,2)
    id1 = np.concatenate([snap.contacts.id1, [i + 1, k + 1]])
    id2 = np.concatenate([snap.contacts.id2, [j + 1, m + 1]])
    branch = np.vstack([snap.contacts.branch, pos[i] - pos[j], pos[k] - pos[m]])
    bad = Snapshot(cell=snap.cell, ids=snap.ids, positions=pos,
                   contacts=Contacts(id1, id2, np.zeros((len(id1), 2)), branch)).validated()
    with pytest.raises(NetworkError, match="cross"):
        ContactNetwork(method).compute(bad)


def test_crossing_error_names_the_two_contacts():
    snap = random_planar_network(30, seed=1)
    pos = snap.positions.copy()
    # move one particle far across the network: its contacts now cross others
    pos[0] = pos[0] + np.array([0.0, 3.0]) * np.sign(pos[:, 1].mean() - pos[0, 1] + 1e-9)
    bad = Snapshot(cell=snap.cell, ids=snap.ids, positions=pos,
                   contacts=Contacts(snap.contacts.id1, snap.contacts.id2,
                                     snap.contacts.force)).validated()
    with pytest.raises(NetworkError, match=r"contacts \S+-\S+ and \S+-\S+ cross"):
        ContactNetwork().compute(bad)


def test_multi_edges_on_a_small_torus_fast_path():
    # a 2x2 triangular lattice holds pairs that touch through two images
    snap = lattice("triangular", 2, 2)
    net = ContactNetwork("fast").compute(snap)
    assert identity_residual(net) < 1e-12
    with pytest.raises(NetworkError, match="simple graph"):
        ContactNetwork("reference").compute(snap)


def test_translation_invariance(rng):
    snap = random_periodic_network(100, seed=8)
    moved = replace(snap, positions=snap.positions + np.array([3.7, -11.2]),
                    cell=Cell(snap.cell.origin + np.array([3.7, -11.2]), snap.cell.matrix),
                    _cache={})
    a = ContactNetwork().compute(snap)
    b = ContactNetwork().compute(moved)
    np.testing.assert_allclose(a.polygon_vectors, b.polygon_vectors, atol=1e-12)


def test_relabelling_invariance(rng):
    snap = random_periodic_network(100, seed=9)
    perm = rng.permutation(snap.n_particles)
    new_ids = rng.permutation(np.arange(1000, 1000 + snap.n_particles))
    id_map = dict(zip(snap.ids.tolist(), new_ids.tolist()))
    c = snap.contacts
    corder = rng.permutation(len(c))
    flip = rng.random(len(c)) < 0.5
    id1 = np.where(flip, c.id2, c.id1)[corder]
    id2 = np.where(flip, c.id1, c.id2)[corder]
    branch = np.where(flip[:, None], -c.branch, c.branch)[corder]
    relabelled = Snapshot(cell=snap.cell, ids=new_ids[perm], positions=snap.positions[perm],
                          contacts=Contacts([id_map[i] for i in id1], [id_map[i] for i in id2],
                                            np.zeros((len(c), 2)), branch)).validated()
    a = ContactNetwork().compute(snap)
    b = ContactNetwork().compute(relabelled)
    sign = np.where(flip, -1.0, 1.0)[corder][:, None]
    np.testing.assert_allclose(b.polygon_vectors, a.polygon_vectors[corder] * sign, atol=1e-12)


def test_network_counts_and_coordination_of_triangular_lattice():
    net = ContactNetwork().compute(lattice("triangular", 5, 5))
    assert net.n_particles == 25 and net.n_contacts == 75
    assert net.coordination == pytest.approx(6.0)
    assert net.n_polygons == 50


def test_compute_required_before_access():
    with pytest.raises(RuntimeError):
        ContactNetwork().polygon_vectors
    with pytest.raises(ValueError):
        ContactNetwork("magic")


# -- the next frame's network from the previous one's (ContactNetwork.compute(like=)) ---------
def _same_network(a: ContactNetwork, b: ContactNetwork) -> None:
    """Every array of the two networks equal to the bit."""
    for field in ("positions", "vertex_kind", "particle", "wall_of_vertex", "tail", "head",
                  "edge_vector", "shift", "edge_kind", "contact"):
        assert np.array_equal(getattr(a.graph, field), getattr(b.graph, field)), field
    pa, pb = a.graph.pruning, b.graph.pruning
    assert np.array_equal(pa.kept, pb.kept)
    assert (pa.n_rattlers, pa.n_dangling, pa.n_floating) == (pb.n_rattlers, pb.n_dangling,
                                                             pb.n_floating)
    ta, tb = a.tessellation, b.tessellation
    for field in ("left_face", "right_face", "face_area", "face_size", "polygon_vectors",
                  "rotation", "half_edge_face"):
        assert np.array_equal(getattr(ta, field), getattr(tb, field)), field
    assert np.array_equal(ta.face_centroid, tb.face_centroid, equal_nan=True)
    assert (ta.outer_face, ta.area) == (tb.outer_face, tb.area)


def _next_frames():
    from dem_strain.scenes import deformed, disordered_lattice
    # rattlers, dangling chains and floating clusters: the pruning reused is theirs
    base = disordered_lattice(400, seed=3, removed=0.5).validated()
    yield "disordered lattice", base, deformed(base, [[1e-3, 2e-4], [0.0, -1e-3]], 0.002,
                                               seed=1, image_flags=False)
    torus = random_periodic_network(80, seed=4)
    yield "random torus", torus, deformed(torus, [[2e-3, 0.0], [0.0, 1e-3]],
                                          image_flags=False)
    walls = walled_lattice(6, jitter=0.1, seed=2)
    moved = replace(walls, positions=walls.positions * (1.0 + 1e-9))
    yield "walls", walls, moved


@pytest.mark.skipif(not __import__("dem_strain.kernel", fromlist=["available"]).available(),
                    reason="the compiled kernel was not built")
@pytest.mark.parametrize("name", [n for n, *_ in _next_frames()])
def test_network_like_the_previous_frame_is_the_network_from_scratch(name):
    _, first, second = next(f for f in _next_frames() if f[0] == name)
    like = ContactNetwork().compute(first)
    reused = ContactNetwork().compute(second, like=like)
    fresh = ContactNetwork().compute(second)
    _same_network(reused, fresh)
    # the same contacts, slightly moved: the pruning and the rotation system carried over
    assert reused.graph.pruning is like.graph.pruning
    assert reused.tessellation.rotation is like.tessellation.rotation
    assert not reused.tessellation.rotation.flags.writeable


@pytest.mark.skipif(not __import__("dem_strain.kernel", fromlist=["available"]).available(),
                    reason="the compiled kernel was not built")
def test_a_rotation_system_that_no_longer_holds_is_sorted_again():
    _, first, second = next(_next_frames())
    like = ContactNetwork().compute(first)
    fresh = ContactNetwork().compute(second)
    # a vertex whose contacts turned round it: its cyclic order reversed (still a rotation
    # system of the same edges, but not the sorted one)
    rot = like.tessellation.rotation.copy()
    g = like.graph
    out = np.r_[2 * np.flatnonzero(g.tail == 0), 2 * np.flatnonzero(g.head == 0) + 1]
    angle = np.arctan2(*(np.where((out % 2 == 0)[:, None], 1.0, -1.0)
                         * g.edge_vector[out // 2])[:, ::-1].T)
    ring = out[np.argsort(angle)]
    assert len(ring) >= 3
    assert np.array_equal(rot[ring ^ 1], np.roll(ring, 1))  # sorted: prev = the one before
    rot[ring ^ 1] = np.roll(ring, -1)
    rot.flags.writeable = False
    like._tess = replace(like._tess, rotation=rot)
    reused = ContactNetwork().compute(second, like=like)
    _same_network(reused, fresh)
    assert reused.tessellation.rotation is not rot


def test_network_like_another_frame_with_other_contacts_is_made_from_scratch():
    _, first, second = next(_next_frames())
    c = second.contacts
    fewer = replace(second, contacts=Contacts(c.id1[1:], c.id2[1:], c.force[1:],
                                              c.branch[1:]))
    like = ContactNetwork().compute(first)
    _same_network(ContactNetwork().compute(fewer, like=like), ContactNetwork().compute(fewer))
    # and without the kernel the previous network is not looked at
    from dem_strain import kernel
    with kernel.disabled():
        a = ContactNetwork().compute(second, like=like)
        b = ContactNetwork().compute(second)
    for field in ("left_face", "right_face", "polygon_vectors"):
        assert np.array_equal(getattr(a.tessellation, field), getattr(b.tessellation, field))


@pytest.mark.skipif(not __import__("dem_strain.kernel", fromlist=["available"]).available(),
                    reason="the compiled kernel was not built")
@pytest.mark.parametrize("case", ["a particle across the cell", "a free assembly"])
def test_network_like_the_frame_before_where_shifts_change_or_there_is_an_outer_face(case):
    """The previous faces taken over while the image shifts change (a particle wrapped
    into the next image: its contacts' shifts change, the faces crossing the cell with
    them), and on a free assembly (an outer face): the network from scratch, to the bit."""
    if case == "a free assembly":
        first = random_planar_network(120, seed=6)
        second = replace(first, positions=first.positions * (1.0 + 1e-6), _cache={})
    else:
        first = random_periodic_network(80, seed=9)
        pos = first.positions.copy()
        k = int(np.argmin(pos[:, 0]))  # the leftmost particle, moved one cell to the right
        pos[k] += first.cell.matrix[:, 0]
        second = replace(first, positions=pos, _cache={})
        assert not np.array_equal(second.contact_shifts(), first.contact_shifts())
    like = ContactNetwork().compute(first)
    reused = ContactNetwork().compute(second, like=like)
    _same_network(reused, ContactNetwork().compute(second))
    assert reused.tessellation.rotation is like.tessellation.rotation
