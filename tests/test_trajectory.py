"""Trajectories: increments between frames, exact composition, log strain, shear angle."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from dem_strain.scenes import deformed
from conftest import ROUND_OFF, with_zero_images

from dem_strain.errors import InputError
from dem_strain.scenes import periodic_delaunay, random_periodic_network
from dem_strain.network import ContactNetwork
from dem_strain.snapshot import Contacts, Snapshot
from dem_strain.strain import Increment
from dem_strain.trajectory import Trajectory, compose, log_strain, shear_angle


def _frames_from(s0: Snapshot, gradients, fluctuation=0.05, seed=0):
    """A sequence of snapshots, each re-triangulated: the contact network changes."""
    frames = [s0]
    cur = s0
    for k, g in enumerate(gradients):
        nxt = deformed(cur, g, fluctuation, seed=seed + k, timestep=(k + 1) * 100, contacts=False)
        nxt = _retriangulated(nxt)
        frames.append(nxt)
        cur = nxt
    return frames


def _retriangulated(snap: Snapshot) -> Snapshot:
    return replace(snap, contacts=periodic_delaunay(snap.positions, snap.cell),
                   _cache={}).validated()


def test_composed_increments_reproduce_the_cell_exactly():
    rng = np.random.default_rng(1)
    s0 = with_zero_images(random_periodic_network(150, seed=1))
    grads = [np.triu(0.02 * rng.standard_normal((2, 2))) for _ in range(12)]
    frames = _frames_from(s0, grads)
    traj = Trajectory().compute(frames)
    F_cell = frames[-1].cell.matrix @ np.linalg.inv(frames[0].cell.matrix)
    np.testing.assert_allclose(traj.deformation_gradient, F_cell, atol=ROUND_OFF)
    for inc, a, b in zip(traj.increments, frames[:-1], frames[1:]):
        expected = b.cell.matrix @ np.linalg.inv(a.cell.matrix) - np.eye(2)
        np.testing.assert_allclose(np.asarray(inc.displacement_gradient), expected, atol=ROUND_OFF)
        assert inc.identity_residual < ROUND_OFF
    # the additive sum is only first order
    additive = np.eye(2) + traj.result.additive_gradient
    assert np.abs(additive - F_cell).max() > 1e-4


def test_biaxial_log_strain_and_shear_angle():
    F = np.diag([1.1, 0.8])
    np.testing.assert_allclose(np.asarray(log_strain(F)), np.diag(np.log([1.1, 0.8])), atol=1e-15)
    assert shear_angle([[1.0, 0.3], [0.0, 1.0]]) == pytest.approx(np.arctan(0.3), abs=1e-15)


def test_compose_orders_later_increments_on_the_left():
    a = np.array([[0.0, 0.1], [0.0, 0.0]])
    b = np.array([[0.2, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(compose([a, b]), (np.eye(2) + b) @ (np.eye(2) + a))


def test_biaxial_sequence_matches_paper_eq29():
    s0 = with_zero_images(random_periodic_network(120, seed=2))
    steps = [np.diag([0.004, -0.01])] * 10
    frames = _frames_from(s0, steps, fluctuation=0.02)
    traj = Trajectory().compute(frames)
    B0, H0 = frames[0].cell.lx, frames[0].cell.ly
    B, H = frames[-1].cell.lx, frames[-1].cell.ly
    np.testing.assert_allclose(np.asarray(log_strain(traj.deformation_gradient)),
                               np.diag([np.log(B / B0), np.log(H / H0)]), atol=ROUND_OFF)


def test_shear_sequence_matches_paper_eq30():
    s0 = with_zero_images(random_periodic_network(120, seed=3))
    frames = [s0]
    cur = s0
    gamma_step = 0.01
    for k in range(15):
        # constant-volume simple shear of the cell: xy grows by gamma_step * ly each frame
        g = np.array([[0.0, gamma_step * s0.cell.ly / cur.cell.ly], [0.0, 0.0]])
        nxt = _retriangulated(deformed(cur, g, 0.02, seed=k, timestep=k + 1, contacts=False))
        frames.append(nxt)
        cur = nxt
    traj = Trajectory().compute(frames)
    tan_alpha = (frames[-1].cell.xy - frames[0].cell.xy) / frames[0].cell.ly
    F = traj.deformation_gradient
    np.testing.assert_allclose(F - np.eye(2), [[0.0, tan_alpha], [0.0, 0.0]], atol=ROUND_OFF)
    assert np.tan(shear_angle(F)) == pytest.approx(tan_alpha, rel=1e-12)


def test_results_stream_through_the_callback():
    s0 = with_zero_images(random_periodic_network(80, seed=4))
    frames = _frames_from(s0, [np.diag([0.01, 0.0])] * 3)
    seen = []
    Trajectory(on_frame=lambda f, i: seen.append((f.timestep, i is None))).compute(iter(frames))
    assert seen == [(0, True), (100, False), (200, False), (300, False)]


def test_missing_particle_in_the_current_frame_is_an_error():
    s0 = random_periodic_network(60, seed=5)
    net = ContactNetwork().compute(s0)
    s1 = Snapshot(cell=s0.cell, ids=s0.ids[1:], positions=s0.positions[1:],
                  contacts=Contacts.empty(), source="b.dump", frame=3)
    with pytest.raises(InputError, match=r"b.dump, frame 3.*: particle id 1 of the reference "
                       r"frame's network is missing from this frame \(1 such particle\)"):
        Increment(net).compute(s1)


def test_tables_have_one_row_per_frame_and_increment():
    s0 = with_zero_images(random_periodic_network(80, seed=6))
    traj = Trajectory().compute(_frames_from(s0, [np.diag([0.01, 0.0])] * 2))
    frames, incs = traj.result.frames_table(), traj.result.increments_table()
    assert list(frames["timestep"]) == [0, 100, 200]
    assert len(incs) == 2 and incs["t_xx"].iloc[0] == pytest.approx(0.01, rel=1e-10)


def test_add_is_the_step_and_compute_a_loop_over_it():
    rng = np.random.default_rng(4)
    s0 = with_zero_images(random_periodic_network(120, seed=4))
    frames = _frames_from(s0, [np.triu(0.01 * rng.standard_normal((2, 2))) for _ in range(4)])
    stepped = Trajectory()
    first, none = stepped.add(frames[0])
    assert none is None and first.timestep == frames[0].timestep
    for k, snap in enumerate(frames[1:], start=1):
        frame, inc = stepped.add(snap)
        assert frame is stepped.result.frames[k] and inc is stepped.result.increments[k - 1]
        assert (inc.start, inc.end) == (frames[k - 1].timestep, snap.timestep)
    looped = Trajectory().compute(frames)
    assert looped.as_dict() == stepped.as_dict()


def test_a_trajectory_pickles_midway_and_goes_on_to_the_same_numbers():
    # what the next increment needs travels with it: a worker process can take over
    import pickle
    rng = np.random.default_rng(5)
    s0 = with_zero_images(random_periodic_network(120, seed=5))
    frames = _frames_from(s0, [np.triu(0.01 * rng.standard_normal((2, 2))) for _ in range(5)])
    whole = Trajectory().compute(frames)
    half = Trajectory().compute(frames[:3])
    moved = pickle.loads(pickle.dumps(half))
    _, inc = moved.add(frames[3])
    assert np.array_equal(np.asarray(inc.displacement_gradient),
                          np.asarray(whole.increments[2].displacement_gradient))
    moved.compute(frames[4:])
    assert moved.as_dict() == whole.as_dict()


# begin / finish: the geometry first (a snapshot without forces), the forces after --------
def _with_forces(snap: Snapshot, seed: int) -> Snapshot:
    """``snap`` with random contact forces (the stress is then not zero)."""
    rng = np.random.default_rng(seed)
    c = snap.contacts
    return replace(snap, contacts=Contacts(c.id1, c.id2, rng.standard_normal((len(c), 2)),
                                           c.branch), _cache={}).validated()


def _geometry_twin(snap: Snapshot) -> Snapshot:
    """What the LAMMPS runner has before pair/local: the same pairs, zero forces, no branch
    vectors (so its image shifts are the minimum image)."""
    c = snap.contacts
    return replace(snap, contacts=Contacts(c.id1, c.id2, np.zeros((len(c), 2))), _cache={})


def _walled_frames(n_frames: int) -> list[Snapshot]:
    from dem_strain.scenes import walled_lattice
    return [replace(walled_lattice(6, jitter=0.05, seed=k), timestep=100 * k)
            for k in range(n_frames)]


def _periodic_frames(n_frames: int) -> list[Snapshot]:
    rng = np.random.default_rng(7)
    s0 = with_zero_images(random_periodic_network(100, seed=7))
    return _frames_from(s0, [np.triu(0.01 * rng.standard_normal((2, 2)))
                             for _ in range(n_frames - 1)])


@pytest.mark.parametrize("scene", [_periodic_frames, _walled_frames])
def test_begin_on_the_geometry_then_finish_with_the_forces_is_add_to_the_bit(scene):
    frames = [_with_forces(s, k) for k, s in enumerate(scene(4))]
    plain = Trajectory().compute(frames)
    staged = Trajectory()
    for snap in frames:
        twin = _geometry_twin(snap)
        begun = staged.begin(twin)
        assert begun.snapshot is twin and begun.same_geometry(snap)
        staged.finish(begun, snap)
        assert staged.previous.snapshot is snap  # the network holds the complete frame
    assert staged.as_dict() == plain.as_dict()
    assert np.abs(np.asarray(plain.frames[-1].stress)).max() > 0.0  # forces did count


def test_finish_begins_again_when_the_geometry_differs():
    frames = [_with_forces(s, k) for k, s in enumerate(_periodic_frames(3))]
    plain = Trajectory().compute(frames)
    staged = Trajectory().compute(frames[:2])
    moved = replace(frames[2], positions=frames[2].positions + 1e-9, _cache={})
    begun = staged.begin(_geometry_twin(moved))
    assert not begun.same_geometry(frames[2])
    staged.finish(begun, frames[2])
    assert staged.as_dict() == plain.as_dict()


def _same_contact_frames(n_frames: int) -> list[Snapshot]:
    """Frames of one network sheared a little at a time: the same contacts in each."""
    frames = [with_zero_images(random_periodic_network(100, seed=8))]
    for k in range(1, n_frames):
        frames.append(deformed(frames[-1], [[1e-3, 2e-3], [0.0, -1e-3]], 0.001, seed=k,
                               timestep=100 * k))
    return frames


@pytest.mark.parametrize("scene", [_periodic_frames, _walled_frames, _same_contact_frames])
def test_frames_with_the_contacts_of_the_frame_before_give_the_numbers_from_scratch(
        scene, monkeypatch):
    """Trajectory.begin hands the previous network to the next one (ContactNetwork.compute
    ``like``): its pruning and rotation system are reused while the contacts stay the same.
    The trajectory's numbers are those of networks made from scratch, to the bit."""
    import dem_strain.network as network
    frames = [_with_forces(s, k) for k, s in enumerate(scene(4))]
    reused = Trajectory()
    calls = []
    compute = network.ContactNetwork.compute

    def spy(self, snapshot, like=None):
        out = compute(self, snapshot, like=like)
        calls.append(like is not None and out.graph.pruning is like.graph.pruning)
        return out
    monkeypatch.setattr(network.ContactNetwork, "compute", spy)
    reused.compute(frames)
    monkeypatch.setattr(network.ContactNetwork, "compute",
                        lambda self, snapshot, like=None: compute(self, snapshot))
    fresh = Trajectory().compute(frames)
    assert reused.as_dict() == fresh.as_dict()
    if scene is _same_contact_frames and network.kernel.get() is not None:
        assert calls == [False, True, True, True]  # the same contacts in every frame
    if scene is _periodic_frames:
        assert not any(calls)  # re-triangulated: other contacts in every frame


# threads=2: the network in a helper thread beside the increment and the stresses --------
@pytest.mark.parametrize("scene", [_periodic_frames, _walled_frames, _same_contact_frames])
def test_the_network_in_a_second_thread_gives_the_same_numbers(scene):
    import threading
    import dem_strain.network as network
    frames = [_with_forces(s, k) for k, s in enumerate(scene(4))]
    where = []
    compute = network.ContactNetwork.compute

    def spy(self, snapshot, like=None):
        where.append(threading.current_thread() is threading.main_thread())
        return compute(self, snapshot, like=like)
    two = Trajectory(threads=2, keep_contacts=True)
    try:
        network.ContactNetwork.compute = spy
        two.compute(frames)
    finally:
        network.ContactNetwork.compute = compute
    one = Trajectory(keep_contacts=True).compute(frames)
    assert two.as_dict() == one.as_dict()
    assert all(a.equals(b) for a, b in zip(two.result.contact_tables, one.result.contact_tables))
    assert where == [True, False, False, False]  # the first frame has no increment to share


def test_the_network_in_a_second_thread_raises_what_one_thread_raises():
    from dem_strain.errors import NetworkError
    frames = [_with_forces(s, k) for k, s in enumerate(_periodic_frames(2))]
    s0, s1 = frames
    # the network fails (every contact gone) and so would the increment (a particle gone):
    # the network's error, as in one thread
    gone = replace(s1, ids=s1.ids[1:], positions=s1.positions[1:],
                   image=None if s1.image is None else s1.image[1:],
                   radii=None if s1.radii is None else s1.radii[1:],
                   contacts=Contacts.empty(), _cache={})
    errors = []
    for threads in (1, 2):
        t = Trajectory(threads=threads).compute([s0])
        with pytest.raises((NetworkError, InputError)) as info:
            t.add(gone)
        errors.append((type(info.value), str(info.value)))
        assert len(t.frames) == 1 and not t.increments  # nothing of the frame kept
    assert errors[0] == errors[1] and errors[0][0] is NetworkError
    # only the increment fails (a particle gone, the contacts fine): its error in both
    c = s1.contacts
    keep = (c.id1 != s1.ids[0]) & (c.id2 != s1.ids[0])
    fewer = replace(gone, contacts=Contacts(c.id1[keep], c.id2[keep], c.force[keep],
                                            c.branch[keep]), _cache={})
    errors = []
    for threads in (1, 2):
        t = Trajectory(threads=threads).compute([s0])
        with pytest.raises(InputError) as info:
            t.add(fewer)
        errors.append(str(info.value))
    assert errors[0] == errors[1] and "is missing from this frame" in errors[0]


def test_threads_is_one_or_two():
    with pytest.raises(ValueError, match="threads must be 1 or 2"):
        Trajectory(threads=4)


# a free assembly: S is its network's area, not the dump box's ---------------------------
@pytest.mark.parametrize("threads", [1, 2])
def test_a_free_assemblys_stress_is_over_its_networks_area_whatever_the_dump_box(threads):
    from dem_strain.network import ContactNetwork
    from dem_strain.scenes import random_planar_network
    from dem_strain.snapshot import Cell
    from dem_strain.tensor2 import outer_sum
    s0 = _with_forces(random_planar_network(80, seed=4), 3)
    rng = np.random.default_rng(2)
    pos1 = s0.positions @ np.array([[1.002, 1e-3], [0.0, 0.998]]).T
    pos1 += 1e-3 * rng.standard_normal(pos1.shape)
    row = {int(i): k for k, i in enumerate(s0.ids)}
    c = s0.contacts
    p, q = (np.array([row[int(i)] for i in ids]) for ids in (c.id1, c.id2))
    s1 = replace(s0, positions=pos1, timestep=100, _cache={},
                 contacts=Contacts(c.id1, c.id2, c.force, pos1[p] - pos1[q])).validated()
    frames = [s0, s1]
    # the same data in a dump box three times as wide and tall (the empty space LAMMPS's
    # box may leave round a free cluster)
    def in_big_box(s):
        m = s.cell.matrix
        return replace(s, cell=Cell(origin=s.cell.origin - m.sum(axis=1), matrix=3.0 * m,
                                    periodic=False), _cache={}).validated()
    big = [in_big_box(s) for s in frames]
    assert big[0].area == pytest.approx(9.0 * s0.area)
    small_run = Trajectory(threads=threads).compute(frames)
    big_run = Trajectory(threads=threads).compute(big)
    for snap, f_small, f_big in zip(frames, small_run.result.frames, big_run.result.frames):
        net = ContactNetwork().compute(snap)
        assert net.area < 0.95 * snap.area  # the hull of the points is not the dump box
        assert f_small.area == f_big.area == net.area
        c = snap.contacts
        expected = -outer_sum(c.force, c.branch) / net.area  # (8), l = -branch
        np.testing.assert_allclose(np.asarray(f_small.stress), expected, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(np.asarray(f_small.stress), np.asarray(f_big.stress))
        assert not np.asarray(f_small.stress_boundary).any()  # no boundary forces
    np.testing.assert_array_equal(np.asarray(small_run.result.increments[0].displacement_gradient),
                                  np.asarray(big_run.result.increments[0].displacement_gradient))
    assert small_run.result.largest_micro_minus_box() is None  # no box to test against
