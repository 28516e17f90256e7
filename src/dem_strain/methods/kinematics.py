"""What every strain definition starts from: the particles' motion across an increment.

The conventions are those of the paper's own computation (Kruyt & Rothenburg 1996, eq. (19);
``dem_strain.strain``): positions are unwrapped with image flags (or, without them, by the
image nearest the affinely mapped position), a LAMMPS box flip is undone first, and a
periodic image keeps its integer shift n across the increment, so that its position at
time t is X(t) + H(t) n. Nothing here chooses a strain definition.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DemStrainError
from ..snapshot import Snapshot, continue_cell


class MethodError(DemStrainError):
    """A strain definition cannot give a number for this increment (and says why)."""


@dataclass(frozen=True)
class Motion:
    """Unwrapped particle positions at both ends of an increment (reference rows).

    ``X0``, ``X1`` (N, 2): unwrapped positions, ``X0 = x0 + H0 image0``; ``image0`` (N, 2);
    ``H0``, ``H1``: cell matrices (``H1`` continued across box flips); ``current``: the
    current snapshot with its cell so continued.
    """

    reference: Snapshot
    current: Snapshot
    X0: np.ndarray
    X1: np.ndarray
    image0: np.ndarray

    @property
    def periodic(self) -> bool:
        return self.reference.cell.periodic

    @property
    def H0(self) -> np.ndarray:
        return self.reference.cell.matrix

    @property
    def H1(self) -> np.ndarray:
        return self.current.cell.matrix

    @property
    def displacement(self) -> np.ndarray:
        """Unwrapped centre displacements X1 - X0, (N, 2)."""
        return self.X1 - self.X0


def particle_motion(reference: Snapshot, current: Snapshot) -> Motion:
    """The :class:`Motion` of every particle of ``reference`` (all must be in ``current``)."""
    if reference.cell.periodic != current.cell.periodic or \
            (reference.walls is None) != (current.walls is None):
        raise current.error("reference and current snapshots have different boundaries")
    current = continue_cell(reference, current)
    rows = current.index_of(reference.ids,
                            missing="of the reference frame is missing from this frame")
    x0 = reference.positions
    x1 = np.take(current.positions, rows, axis=0)
    if reference.image is not None and current.image is not None:
        img0 = reference.image
        X0 = x0 + reference.cell.shift(img0)
        X1 = x1 + current.cell.shift(current.image[rows])
    elif not reference.cell.periodic:
        X0, X1, img0 = x0, x1, np.zeros((len(x0), 2), np.int64)
    else:
        # no image flags: the image nearest the affinely mapped reference position, as the
        # paper's computation does (no particle moves half a cell relative to the cell)
        s0 = reference.cell.fractional(x0)
        ds = current.cell.fractional(x1) - s0
        ds -= np.rint(ds)
        X0, X1, img0 = x0, current.cell.cartesian(s0 + ds), np.zeros((len(x0), 2), np.int64)
    return Motion(reference, current, X0, X1, img0)


@dataclass(frozen=True)
class Cover:
    """Periodic images of the particles around the reference cell, with their motion.

    Point k is particle ``owner[k]`` shifted by whole cells ``shift[k]`` from its unwrapped
    position: ``P = X0 + H0 shift`` at the reference, ``Q = X1 + H1 shift`` at the current
    time (the image shift carried, as in (19)). ``frac`` are the points' fractional
    coordinates in the reference cell; the particles' own images in [0, 1)^2 have
    ``central`` True; ``offset`` (in {-1, 0, 1}^2) is the cell the point lies in relative to
    its particle's image in the reference cell.
    """

    owner: np.ndarray
    shift: np.ndarray
    P: np.ndarray
    Q: np.ndarray
    frac: np.ndarray
    central: np.ndarray
    offset: np.ndarray


def periodic_cover(motion: Motion, margin: float | tuple[float, float]) -> Cover:
    """Images of the particles whose fractional coordinates lie in [-m, 1 + m)^2 of the
    reference cell (m = ``margin``, per axis when a pair; at most 1)."""
    ref = motion.reference
    mx, my = (margin, margin) if np.isscalar(margin) else margin
    mx, my = min(float(mx), 1.0), min(float(my), 1.0)
    s = ref.cell.fractional(motion.X0)
    wrap = -np.floor(s).astype(np.int64)          # X0 + H0 wrap lies in the cell
    s = s + wrap
    owners, offsets = [], []
    n = len(s)
    for j in (-1, 0, 1):
        for i in (-1, 0, 1):
            f = s + (i, j)
            keep = ((f[:, 0] >= -mx) & (f[:, 0] < 1 + mx) & (f[:, 1] >= -my) & (f[:, 1] < 1 + my))
            k = np.flatnonzero(keep)
            owners.append(k)
            offsets.append(np.tile(np.array([i, j], np.int64), (len(k), 1)))
    owner = np.concatenate(owners)
    offset = np.concatenate(offsets)
    shift = wrap[owner] + offset
    P = motion.X0[owner] + shift @ motion.H0.T
    Q = motion.X1[owner] + shift @ motion.H1.T
    frac = ref.cell.fractional(P)
    central = ~offset.any(axis=1)
    assert central.sum() == n
    return Cover(owner, shift, P, Q, frac, central, offset)


def cell_widths(matrix: np.ndarray) -> tuple[float, float]:
    """Distances between opposite sides of a cell (columns = cell vectors): the widths
    across which a fractional coordinate runs from 0 to 1."""
    a, b = matrix[:, 0], matrix[:, 1]
    area = abs(a[0] * b[1] - a[1] * b[0])
    return area / np.hypot(*b), area / np.hypot(*a)


def least_squares_gradient(x: np.ndarray, u: np.ndarray, what: str) -> np.ndarray:
    """G minimising sum |u - G x|^2 over rows: (sum u x^T)(sum x x^T)^-1. Refuses (names
    ``what``) when sum x x^T is singular: the rows do not span the plane."""
    A = x.T @ x
    B = u.T @ x
    scale = np.trace(A)
    if not (len(x) >= 2 and scale > 0 and np.isfinite(scale)) or \
            abs(np.linalg.det(A)) <= 1e-12 * scale * scale:
        raise MethodError(f"{what} do not span the plane (sum x x^T is singular): "
                          "no best-fit gradient")
    return B @ np.linalg.inv(A)


__all__ = ["MethodError", "Motion", "particle_motion", "Cover", "periodic_cover",
           "cell_widths", "least_squares_gradient"]
