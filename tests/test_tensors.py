"""Stress (8)/(4), displacement gradient (19)/(15), identity (25), uniform fields (27)/(28),
group averages (9)/(22), fabric and anisotropy."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from dem_strain.scenes import deformed
from conftest import ROUND_OFF, with_zero_images

from dem_strain.fabric import (anisotropy, fabric_tensor, group_average_gradient,
                               group_average_stress, orientation_classes)
from dem_strain.scenes import lattice, random_periodic_network, random_planar_network, walled_lattice
from dem_strain.network import ContactNetwork
from dem_strain.snapshot import Contacts, Snapshot, WallBox, WallContacts
from dem_strain.tensor2 import Tensor2
from dem_strain.strain import Increment, identity_tensor, uniform_strain_displacements
from dem_strain.stress import (network_contact_forces, non_uniform_forces, stress_boundary,
                               stress_equilibrium_gap, stress_internal, uniform_stress_forces)


def _upper(rng, scale):
    return np.triu(scale * rng.standard_normal((2, 2)))


@pytest.mark.parametrize("image_flags", [True, False])
@pytest.mark.parametrize("scale", [1e-7, 1e-3, 0.3])
@pytest.mark.parametrize("seed", range(3))
def test_periodic_increment_equals_cell_deformation(seed, scale, image_flags):
    rng = np.random.default_rng(seed)
    s0 = with_zero_images(random_periodic_network(150, seed=seed))
    grad = _upper(rng, scale)
    s1 = deformed(s0, grad, fluctuation=0.2, seed=seed, image_flags=image_flags, contacts=False)
    inc = Increment(ContactNetwork().compute(s0)).compute(s1)
    np.testing.assert_allclose(np.asarray(inc.displacement_gradient), grad, rtol=0,
                               atol=ROUND_OFF * max(1.0, scale))
    np.testing.assert_allclose(np.asarray(inc.boundary_displacement_gradient), grad, rtol=0,
                               atol=ROUND_OFF)


@pytest.mark.parametrize("image_flags", [True, False])
def test_increment_is_the_same_whatever_the_order_of_the_current_rows(image_flags):
    """The current frame's particles found by id: in the reference's order (the rows taken
    as they are) or in another order (looked up id by id), the same relative displacements
    to the bit."""
    s0 = with_zero_images(random_periodic_network(150, seed=5))
    s1 = deformed(s0, _upper(np.random.default_rng(5), 1e-3), fluctuation=0.2, seed=5,
                  image_flags=image_flags, contacts=False)
    perm = np.random.default_rng(6).permutation(s1.n_particles)
    shuffled = replace(s1, ids=s1.ids[perm], positions=s1.positions[perm],
                       image=None if s1.image is None else s1.image[perm],
                       radii=None if s1.radii is None else s1.radii[perm], _cache={})
    net = ContactNetwork().compute(s0)
    same = Increment(net).compute(s1)
    other = Increment(net).compute(shuffled)
    assert np.array_equal(same.relative_displacements, other.relative_displacements)
    assert np.array_equal(np.asarray(same.displacement_gradient),
                          np.asarray(other.displacement_gradient))


def test_increment_with_particles_crossing_the_boundary():
    s0 = with_zero_images(random_periodic_network(120, seed=4))
    # move everything by a third of the cell: many particles wrap and change image flags
    s1 = deformed(s0, np.zeros((2, 2)), fluctuation=0.0, contacts=False)
    s1 = replace(s1, positions=s1.positions + s0.cell.matrix[:, 0] / 3.0, _cache={})
    inc = Increment(ContactNetwork().compute(s0)).compute(s1)
    assert np.abs(np.asarray(inc.displacement_gradient)).max() < ROUND_OFF


def test_planar_rigid_rotation_gives_no_stretch_and_the_right_angle():
    s0 = random_planar_network(150, seed=2)
    w = 0.7
    R = np.array([[np.cos(w), -np.sin(w)], [np.sin(w), np.cos(w)]])
    s1 = replace(s0, positions=s0.positions @ R.T + np.array([5.0, -2.0]), _cache={})
    inc = Increment(ContactNetwork().compute(s0)).compute(s1)
    F = np.eye(2) + np.asarray(inc.displacement_gradient)
    np.testing.assert_allclose(F, R, atol=ROUND_OFF)
    # polar decomposition: stretch = identity, rotation angle = w
    np.testing.assert_allclose(F.T @ F, np.eye(2), atol=ROUND_OFF)
    assert np.arctan2(F[1, 0], F[0, 0]) == pytest.approx(w, abs=ROUND_OFF)
    small = replace(s0, positions=s0.positions @ (np.eye(2) + [[0, -1e-6], [1e-6, 0]]).T,
                    _cache={})
    inc = Increment(ContactNetwork().compute(s0)).compute(small)
    assert inc.strain.max_abs() < 1e-15
    assert inc.rotation.rotation_angle == pytest.approx(1e-6, rel=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_planar_internal_equals_boundary_form_for_any_displacement(seed):
    rng = np.random.default_rng(seed)
    s0 = random_planar_network(100 + 10 * seed, seed=seed)
    s1 = replace(s0, positions=s0.positions + 0.3 * rng.standard_normal(s0.positions.shape),
                 _cache={})
    inc = Increment(ContactNetwork().compute(s0)).compute(s1)
    np.testing.assert_allclose(np.asarray(inc.displacement_gradient),
                               np.asarray(inc.boundary_displacement_gradient), atol=ROUND_OFF)


def test_planar_affine_field_is_recovered_exactly(rng):
    s0 = random_planar_network(200, seed=11)
    A = 0.4 * rng.standard_normal((2, 2))
    s1 = replace(s0, positions=s0.positions @ (np.eye(2) + A).T, _cache={})
    inc = Increment(ContactNetwork().compute(s0)).compute(s1)
    np.testing.assert_allclose(np.asarray(inc.displacement_gradient), A, atol=ROUND_OFF)
    assert np.abs(inc.non_affine).max() < 1e-12


def _walled_motion(snap: Snapshot, F_box, jitter, seed):
    rng = np.random.default_rng(seed)
    w = snap.walls
    walls1 = WallBox(w.xlo * F_box[0], w.xhi * F_box[0], w.ylo * F_box[1], w.yhi * F_box[1])
    pos1 = snap.positions * np.asarray(F_box) + jitter * rng.standard_normal(snap.positions.shape)
    return replace(snap, positions=pos1, walls=walls1, _cache={})


def test_walls_identity_area_and_internal_equals_boundary():
    s0 = walled_lattice(8, jitter=0.1, seed=1)
    net = ContactNetwork().compute(s0)
    assert net.area == pytest.approx(s0.walls.area, rel=1e-14)
    np.testing.assert_allclose(np.asarray(identity_tensor(net)), np.eye(2), atol=ROUND_OFF)
    s1 = _walled_motion(s0, (1.02, 0.97), jitter=0.05, seed=2)
    inc = Increment(net).compute(s1)
    np.testing.assert_allclose(np.asarray(inc.displacement_gradient),
                               np.asarray(inc.boundary_displacement_gradient), atol=ROUND_OFF)


def test_walls_affine_motion_gives_the_box_strain():
    s0 = walled_lattice(6, jitter=0.1, seed=3)
    s1 = _walled_motion(s0, (1.05, 0.9), jitter=0.0, seed=0)
    inc = Increment(ContactNetwork().compute(s0)).compute(s1)
    np.testing.assert_allclose(np.asarray(inc.displacement_gradient),
                               np.diag([0.05, -0.1]), atol=ROUND_OFF)


@pytest.mark.parametrize("kinematics", ["box", "particle"])
def test_walls_19_equals_15_under_either_kinematics(kinematics):
    s0 = walled_lattice(7, jitter=0.1, seed=4)
    s1 = _walled_motion(s0, (1.01, 0.96), jitter=0.04, seed=6)
    inc = Increment(ContactNetwork().compute(s0), wall_kinematics=kinematics).compute(s1)
    np.testing.assert_allclose(np.asarray(inc.displacement_gradient),
                               np.asarray(inc.boundary_displacement_gradient), atol=ROUND_OFF)


def test_walls_box_kinematics_gives_the_box_for_any_particle_motion():
    """The paper's box test: boundary vertices with the box, micro = box to round-off, off
    the diagonal too, however non-affinely the particles move (and the walls translate)."""
    s0 = walled_lattice(6, jitter=0.1, seed=3)
    s1 = _walled_motion(s0, (1.0, 0.95), jitter=0.03, seed=5)
    w = s1.walls
    s1 = replace(s1, walls=WallBox(w.xlo + 0.3, w.xhi + 0.3, w.ylo - 0.2, w.yhi - 0.2),
                 _cache={})
    inc = Increment(ContactNetwork().compute(s0)).compute(s1)
    np.testing.assert_allclose(np.asarray(inc.displacement_gradient), np.diag([0.0, -0.05]),
                               atol=ROUND_OFF)
    np.testing.assert_allclose(np.asarray(inc.box_displacement_gradient),
                               np.diag([0.0, -0.05]), atol=ROUND_OFF)
    assert np.abs(inc.non_affine).max() > 1e-3  # the particles did move non-affinely


def test_walls_particle_kinematics_differs_from_the_box_by_the_wall_slip():
    """Wall-contact points that follow their particles: diagonal = box (the slips along a
    straight wall telescope to the corners), off-diagonal = the slip, reported as such."""
    s0 = walled_lattice(6, jitter=0.1, seed=3)
    s1 = _walled_motion(s0, (1.0, 0.95), jitter=0.03, seed=5)
    net = ContactNetwork().compute(s0)
    box = Increment(net).compute(s1)
    follow = Increment(net, wall_kinematics="particle").compute(s1)
    theta = np.asarray(follow.displacement_gradient)
    np.testing.assert_allclose(np.diag(theta), [0.0, -0.05], atol=ROUND_OFF)
    assert abs(theta[0, 1]) > 1e-6
    for inc in (box, follow):  # the same slip whichever kinematics the increment used
        np.testing.assert_allclose(np.asarray(inc.wall_slip),
                                   theta - np.asarray(box.displacement_gradient),
                                   atol=ROUND_OFF)
    np.testing.assert_allclose(np.diag(np.asarray(box.wall_slip)), 0.0, atol=ROUND_OFF)
    with pytest.raises(ValueError, match="unknown wall kinematics"):
        Increment(net, wall_kinematics="slip")


def test_walls_affine_particles_have_no_slip():
    s0 = walled_lattice(6, jitter=0.1, seed=3)
    s1 = _walled_motion(s0, (1.05, 0.9), jitter=0.0, seed=0)
    inc = Increment(ContactNetwork().compute(s0), wall_kinematics="particle").compute(s1)
    assert np.abs(np.asarray(inc.wall_slip)).max() < ROUND_OFF


def test_uniform_stress_forces_are_in_equilibrium_and_reproduce_sigma(rng):
    s0 = random_periodic_network(150, seed=6)
    net = ContactNetwork().compute(s0)
    sigma = rng.standard_normal((2, 2))
    sigma = sigma + sigma.T
    f = uniform_stress_forces(net, sigma)
    snap = replace(s0, contacts=Contacts(s0.contacts.id1, s0.contacts.id2, f,
                                         s0.contacts.branch), _cache={})
    assert np.abs(snap.net_forces()).max() < 1e-12
    np.testing.assert_allclose(np.asarray(stress_internal(snap)), sigma, atol=ROUND_OFF)
    np.testing.assert_allclose(np.asarray(stress_boundary(snap)), sigma, atol=ROUND_OFF)
    assert stress_equilibrium_gap(snap).max_abs() < ROUND_OFF
    assert np.abs(non_uniform_forces(ContactNetwork().compute(snap))).max() < 1e-12


@pytest.mark.parametrize("periodic", [True, False])
def test_stress_forms_differ_by_the_net_force_moment(periodic, rng):
    s0 = random_periodic_network(100, seed=7) if periodic else walled_lattice(6, 0.1, seed=7)
    f = rng.standard_normal((s0.n_contacts, 2))
    wc = s0.wall_contacts
    if wc is not None:
        wc = WallContacts(wc.particle, wc.point, rng.standard_normal((len(wc), 2)))
    snap = replace(s0, contacts=Contacts(s0.contacts.id1, s0.contacts.id2, f, s0.contacts.branch),
                   wall_contacts=wc, _cache={})
    diff = np.asarray(stress_internal(snap)) - np.asarray(stress_boundary(snap))
    np.testing.assert_allclose(diff, np.asarray(stress_equilibrium_gap(snap)), atol=ROUND_OFF)
    assert np.abs(diff).max() > 1e-3  # not in equilibrium: the forms do differ


def test_walls_constructed_equilibrium_internal_equals_boundary_stress(rng):
    s0 = walled_lattice(7, jitter=0.1, seed=8)
    net = ContactNetwork().compute(s0)
    sigma = np.array([[-2.0, 0.3], [0.3, -1.0]])
    f = uniform_stress_forces(net, sigma)
    g = net.graph
    contact_f = np.zeros((s0.n_contacts, 2))
    contact_f[g.contact[g.edge_kind == 0]] = f[g.edge_kind == 0]
    wall_f = np.zeros((len(s0.wall_contacts), 2))
    wall_f[g.contact[g.edge_kind == 1]] = f[g.edge_kind == 1]
    snap = replace(s0, contacts=Contacts(s0.contacts.id1, s0.contacts.id2, contact_f,
                                         s0.contacts.branch),
                   wall_contacts=WallContacts(s0.wall_contacts.particle, s0.wall_contacts.point,
                                              wall_f), _cache={})
    assert np.abs(snap.net_forces()).max() < 1e-12
    np.testing.assert_allclose(np.asarray(stress_internal(snap)),
                               np.asarray(stress_boundary(snap)), atol=ROUND_OFF)
    np.testing.assert_allclose(network_contact_forces(ContactNetwork().compute(snap)),
                               np.where((g.edge_kind == 2)[:, None], 0.0, f), atol=1e-14)


def test_uniform_strain_reproduces_the_gradient(rng):
    net = ContactNetwork().compute(random_periodic_network(120, seed=9))
    theta = rng.standard_normal((2, 2))
    dl = uniform_strain_displacements(net, theta)
    got = np.einsum("ci,cj->ij", dl, net.polygon_vectors) / net.area
    np.testing.assert_allclose(got, theta, atol=ROUND_OFF)


def test_non_affine_part_carries_no_average_gradient():
    s0 = with_zero_images(random_periodic_network(120, seed=10))
    s1 = deformed(s0, [[0.01, 0.02], [0.0, -0.01]], fluctuation=0.1, seed=3, contacts=False)
    net = ContactNetwork().compute(s0)
    inc = Increment(net).compute(s1)
    na = inc.non_affine
    assert np.abs(na).max() > 1e-3
    avg = np.einsum("ci,cj->ij", na, net.polygon_vectors) / net.area
    assert np.abs(avg).max() < ROUND_OFF


def test_repulsive_contacts_give_compressive_stress():
    snap = lattice("triangular", 4, 4)
    l = snap.branch_vectors()
    f = -2.0 * l / np.linalg.norm(l, axis=1)[:, None]  # pushes id1 away from id2
    snap = replace(snap, contacts=Contacts(snap.contacts.id1, snap.contacts.id2, f,
                                           snap.contacts.branch), _cache={})
    sigma = np.asarray(stress_internal(snap))
    assert sigma[0, 0] < 0 and sigma[1, 1] < 0
    np.testing.assert_allclose(sigma, sigma[0, 0] * np.eye(2), atol=1e-12)
    # 3 contacts per unit cell of area sqrt(3)/2, each contributing -2 * 1 * (1/2) per axis
    assert sigma[0, 0] == pytest.approx(-2.0 * 3 / 2 / (np.sqrt(3) / 2), rel=1e-12)


@pytest.mark.parametrize("n_classes", [1, 7, 36, 180])
def test_group_averages_equal_the_sums(n_classes, rng):
    s0 = with_zero_images(random_periodic_network(150, seed=12))
    snap = replace(s0, contacts=Contacts(s0.contacts.id1, s0.contacts.id2,
                                         rng.standard_normal((s0.n_contacts, 2)),
                                         s0.contacts.branch), _cache={})
    np.testing.assert_allclose(np.asarray(group_average_stress(snap, n_classes)),
                               np.asarray(stress_internal(snap)), atol=ROUND_OFF)
    net = ContactNetwork().compute(s0)
    s1 = deformed(s0, [[0.02, 0.01], [0, 0.03]], 0.1, seed=1, contacts=False)
    inc = Increment(net).compute(s1)
    np.testing.assert_allclose(
        np.asarray(group_average_gradient(net, inc.relative_displacements, n_classes)),
        np.asarray(inc.displacement_gradient), atol=ROUND_OFF)


def test_orientation_distribution_integrates_to_one_and_is_symmetric():
    snap = random_periodic_network(200, seed=13)
    oc = orientation_classes(snap.branch_vectors(), 24)
    assert (oc.distribution * oc.width).sum() == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(oc.distribution[:12], oc.distribution[12:], atol=1e-14)


def test_triangular_lattice_is_isotropic():
    snap = lattice("triangular", 5, 5)
    np.testing.assert_allclose(np.asarray(fabric_tensor(snap.branch_vectors())), 0.5 * np.eye(2),
                               atol=1e-15)


def test_anisotropy_recovers_prescribed_force_harmonics():
    snap = random_periodic_network(400, seed=14)
    l = snap.branch_vectors()
    n = l / np.linalg.norm(l, axis=1)[:, None]
    t = np.column_stack([-n[:, 1], n[:, 0]])
    phi = np.arctan2(n[:, 1], n[:, 0])
    f0, a_n, th_n, a_t, th_t = 3.0, 0.4, 0.3, 0.2, -0.5
    fn = f0 * (1 + a_n * np.cos(2 * (phi - th_n)))
    ft = -f0 * a_t * np.sin(2 * (phi - th_t))
    f = -fn[:, None] * n + ft[:, None] * t
    snap = replace(snap, contacts=Contacts(snap.contacts.id1, snap.contacts.id2, f,
                                           snap.contacts.branch), _cache={})
    an = anisotropy(snap)
    assert an.f0 == pytest.approx(f0, rel=1e-12)
    assert an.a_n == pytest.approx(a_n, rel=1e-12)
    assert an.theta_n == pytest.approx(th_n, abs=1e-12)
    assert an.a_t == pytest.approx(a_t, rel=1e-12)
    assert an.theta_t == pytest.approx(th_t, abs=1e-12)
    fab = np.asarray(fabric_tensor(l))
    assert an.a == pytest.approx(2 * np.hypot(fab[0, 0] - fab[1, 1], 2 * fab[0, 1]), rel=1e-12)


def test_tensor2_parts():
    t = Tensor2([[1.0, 2.0], [4.0, 3.0]])
    np.testing.assert_allclose(np.asarray(t.symmetric), [[1, 3], [3, 3]])
    np.testing.assert_allclose(np.asarray(t.antisymmetric), [[0, -1], [1, 0]])
    assert t.trace == 4.0 and t.volumetric == 2.0
    np.testing.assert_allclose(np.asarray(t.deviatoric), [[-1, 2], [4, 1]])
    assert t.rotation_angle == 1.0
    with pytest.raises(ValueError):
        t.array[0, 0] = 5.0
