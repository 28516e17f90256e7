"""Orientation statistics: group averages (9), (22), E(phi), fabric and anisotropy.

Contacts have no direction: each contact is counted once along l and once along -l
(f l and Delta l h are unchanged by that flip), so E(phi) covers [0, 2 pi) and is centrally
symmetric, with integral 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .network import ContactNetwork
from .snapshot import Snapshot
from .tensor2 import Tensor2


@dataclass(frozen=True)
class OrientationClasses:
    """Contacts grouped by the orientation phi of their contact vector (both senses)."""

    edges: np.ndarray        # class boundaries, n + 1 values from 0 to 2 pi
    index: np.ndarray        # class of each of the 2M directed contacts
    n_contacts: int          # M

    @property
    def n_classes(self) -> int:
        return len(self.edges) - 1

    @property
    def centres(self) -> np.ndarray:
        return 0.5 * (self.edges[1:] + self.edges[:-1])

    @property
    def width(self) -> float:
        return float(self.edges[1] - self.edges[0])

    @property
    def counts(self) -> np.ndarray:
        return np.bincount(self.index, minlength=self.n_classes)

    @property
    def distribution(self) -> np.ndarray:
        """E(phi_g): fraction of contacts with orientation in class g per unit angle."""
        return self.counts / (2.0 * max(self.n_contacts, 1) * self.width)

    def averages(self, per_contact: np.ndarray) -> np.ndarray:
        """Class averages of a per-contact quantity (same for both senses), NaN if empty."""
        values = np.concatenate([per_contact, per_contact]).reshape(2 * self.n_contacts, -1)
        sums = np.stack([np.bincount(self.index, weights=values[:, k], minlength=self.n_classes)
                         for k in range(values.shape[1])], axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return sums / self.counts[:, None]


def orientation_classes(vectors: np.ndarray, n_classes: int = 36) -> OrientationClasses:
    """Group contact vectors into ``n_classes`` equal orientation classes over [0, 2 pi)."""
    v = np.asarray(vectors, dtype=float)
    both = np.concatenate([v, -v])
    phi = np.mod(np.arctan2(both[:, 1], both[:, 0]), 2 * np.pi)
    edges = np.linspace(0.0, 2 * np.pi, n_classes + 1)
    index = np.minimum((phi / (2 * np.pi) * n_classes).astype(np.int64), n_classes - 1)
    return OrientationClasses(edges=edges, index=index, n_contacts=len(v))


def _group_sum(classes: OrientationClasses, products: np.ndarray, density: float) -> Tensor2:
    avg = classes.averages(products.reshape(len(products), 4))
    dist = classes.distribution
    ok = classes.counts > 0
    total = (avg[ok] * (dist[ok] * classes.width)[:, None]).sum(axis=0)
    return Tensor2(density * total.reshape(2, 2))


def group_average_stress(snapshot: Snapshot, n_classes: int = 36,
                         area: float | None = None) -> Tensor2:
    """Stress from orientation-class averages, Kruyt & Rothenburg (1996), eq. (9).

    sigma_ij = (M_S / S) sum_g <f_i l_j>(phi_g) E(phi_g) dphi over the particle contacts;
    identical to eq. (8) for any number of classes (wall contacts are not included). S:
    ``area``, else :attr:`Snapshot.area`, as :func:`dem_strain.stress.stress_internal`.
    """
    l = snapshot.contact_vectors()
    classes = orientation_classes(l, n_classes)
    products = np.einsum("ci,cj->cij", snapshot.contacts.force, l)
    return _group_sum(classes, products, len(l) / (snapshot.area if area is None else area))


def group_average_gradient(network: ContactNetwork, relative_displacements: np.ndarray,
                           n_classes: int = 36) -> Tensor2:
    """Displacement gradient from orientation-class averages, after eq. (22).

    theta_ij = m_S sum_g <Delta l_i h_j>(phi_g) E(phi_g) dphi; its symmetric part is (22).
    Identical to eq. (19) for any number of classes.
    """
    l = network.branch_vectors
    classes = orientation_classes(l, n_classes)
    products = np.einsum("ci,cj->cij", relative_displacements, network.polygon_vectors)
    return _group_sum(classes, products, len(l) / network.area)


def fabric_tensor(vectors: np.ndarray) -> Tensor2:
    """Fabric tensor phi_ij = (1/M) sum_c n_i n_j of unit contact normals (trace 1 in 2D)."""
    v = np.asarray(vectors, dtype=float)
    n = v / np.linalg.norm(v, axis=1)[:, None]
    return Tensor2(np.einsum("ci,cj->ij", n, n) / max(len(n), 1))


@dataclass(frozen=True)
class Anisotropy:
    """Second-order Fourier anisotropy (Rothenburg & Bathurst 1989).

    E(phi) = (1 + a cos 2(phi - theta_a)) / (2 pi);
    f_n(phi) = f0 (1 + a_n cos 2(phi - theta_n));  f_t(phi) = -f0 a_t sin 2(phi - theta_t).
    f_n is compression positive here (the granular-mechanics habit): f_n = -f . n.
    """

    a: float
    theta_a: float
    f0: float
    a_n: float
    theta_n: float
    a_t: float
    theta_t: float

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def second_harmonic(c: float, s: float) -> tuple[float, float]:
    """Amplitude and direction of a second harmonic c cos 2 phi + s sin 2 phi:
    sqrt(c^2 + s^2) and theta with c cos 2 phi + s sin 2 phi = a cos 2 (phi - theta)."""
    return float(np.hypot(c, s)), float(0.5 * np.arctan2(s, c))


def normal_tangential_forces(snapshot: Snapshot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit contact normals n (along l, id1 to id2) and the normal force f_n = -f . n
    (compression positive) and tangential force f_t = f . t, t = n turned by +90 degrees."""
    l = snapshot.contact_vectors()
    n = l / np.linalg.norm(l, axis=1)[:, None]
    f = snapshot.contacts.force
    fn = -(f * n).sum(axis=1)
    ft = f[:, 1] * n[:, 0] - f[:, 0] * n[:, 1]
    return n, fn, ft


def anisotropy(snapshot: Snapshot) -> Anisotropy:
    """Fourier coefficients of contact orientation and mean normal / tangential force.

    a and theta_a from the fabric tensor; a_n, a_t from least-squares fits of the per-contact
    normal and tangential forces against (1, cos 2 phi, sin 2 phi) (contact-weighted).
    """
    l = snapshot.contact_vectors()
    n, fn, ft = normal_tangential_forces(snapshot)
    phi = np.arctan2(n[:, 1], n[:, 0])
    fab = np.asarray(fabric_tensor(l))
    a, theta_a = second_harmonic(2 * (fab[0, 0] - fab[1, 1]), 4 * fab[0, 1])
    basis = np.column_stack([np.ones_like(phi), np.cos(2 * phi), np.sin(2 * phi)])
    cn, *_ = np.linalg.lstsq(basis, fn, rcond=None)
    f0 = float(cn[0])
    amp_n, theta_n = second_harmonic(cn[1], cn[2])
    ct, *_ = np.linalg.lstsq(basis[:, 1:], ft, rcond=None)
    # -f0 a_t sin 2(phi - theta_t) = -f0 a_t (sin2phi cos2theta - cos2phi sin2theta)
    amp_t, theta_t = second_harmonic(-ct[1], ct[0])
    scale = f0 if f0 != 0 else np.nan
    return Anisotropy(a=a, theta_a=theta_a, f0=f0, a_n=amp_n / scale, theta_n=theta_n,
                      a_t=amp_t / scale, theta_t=theta_t)


__all__ = ["OrientationClasses", "orientation_classes", "group_average_stress",
           "group_average_gradient", "fabric_tensor", "Anisotropy", "normal_tangential_forces",
           "anisotropy", "second_harmonic"]
