"""Benchmark scenes: periodic polydisperse disk networks of any size, made fast, cached.

``disordered_lattice(n)``: a jittered triangular lattice with a fraction of its bonds
removed (coordination ~4.2, like a dense frictional packing; removing bonds also makes
rattlers and dangling chains for the pruning to find). Vectorised, ~1 s for 10^6 disks.
``delaunay(n)``: the periodic Delaunay network of random points (slower to make; smaller N).
Both carry polydisperse radii, contact forces and LAMMPS-style branch vectors ``dx dy``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..snapshot import Cell, Contacts, Snapshot

SQRT3_2 = np.sqrt(3.0) / 2.0


def _lattice_size(n: int) -> tuple[int, int]:
    """nx, ny (ny even) with nx * ny ~ n and a near-square cell."""
    ny = max(2, int(round(np.sqrt(n / SQRT3_2) / 2)) * 2)
    nx = max(3, int(round(n / ny)))
    return nx, ny


def disordered_lattice(n: int, seed: int = 0, removed: float = 0.3, jitter: float = 0.1,
                       rspread: float = 0.2) -> Snapshot:
    """A periodic, disordered, polydisperse contact network of about ``n`` disks.

    Triangular lattice (unit spacing) in a periodic orthogonal cell, each disk moved by up
    to ``jitter`` per coordinate (keeps the network planar), a fraction ``removed`` of the
    bonds dropped at random, radii uniform in ``0.5 * [1 - rspread, 1 + rspread]``, contact
    forces compressive along the branch with random magnitude plus a random tangential part.
    """
    rng = np.random.default_rng(seed)
    nx, ny = _lattice_size(n)
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy")
    i, j = i.ravel(), j.ravel()
    site = j * nx + i
    base = np.column_stack([i + 0.5 * (j % 2), j * SQRT3_2])
    pos = base + rng.uniform(-jitter, jitter, base.shape)
    lx, ly = float(nx), float(ny * SQRT3_2)
    # Neighbours: right; up-left and up-right (which depends on the row parity).
    odd = j % 2
    jr = (j + 1) % ny
    nbr = [(i + 1) % nx + j * nx, (i - 1 + odd) % nx + jr * nx, (i + odd) % nx + jr * nx]
    # Ideal (unjittered) lattice offsets give the image shift of each bond.
    off = [np.tile([1.0, 0.0], (len(i), 1)),
           np.column_stack([np.full(len(i), -0.5), np.full(len(i), SQRT3_2)]),
           np.column_stack([np.full(len(i), 0.5), np.full(len(i), SQRT3_2)])]
    p = np.concatenate([site, site, site])
    q = np.concatenate(nbr)
    ideal = np.concatenate(off)
    keep = rng.random(len(p)) >= removed
    p, q, ideal = p[keep], q[keep], ideal[keep]
    # l = x_q - x_p of the interacting image = ideal offset + jitter difference
    l = ideal + (pos[q] - base[q]) - (pos[p] - base[p])
    # wrap positions into the cell
    cell = Cell(origin=(0.0, 0.0), matrix=((lx, 0.0), (0.0, ly)), periodic=True)
    pos = np.mod(pos, [lx, ly])
    radii = 0.5 * (1.0 + rspread * rng.uniform(-1.0, 1.0, len(pos)))
    dist = np.hypot(l[:, 0], l[:, 1])
    unit = l / dist[:, None]
    fn = rng.exponential(1.0, len(p))
    ft = rng.uniform(-0.3, 0.3, len(p)) * fn
    # force on id1 (p) from id2 (q): pushes p away from q (compressive), plus tangential
    force = -fn[:, None] * unit + ft[:, None] * np.column_stack([-unit[:, 1], unit[:, 0]])
    # shuffle ids so rows are not in lattice order (as a real dump)
    perm = rng.permutation(len(pos))
    ids = np.empty(len(pos), np.int64)
    ids[perm] = np.arange(1, len(pos) + 1)
    contacts = Contacts(ids[p], ids[q], force, -l)
    return Snapshot(cell=cell, ids=ids, positions=pos, contacts=contacts, radii=radii)


def delaunay(n: int, seed: int = 0, rspread: float = 0.2) -> Snapshot:
    """Periodic Delaunay network of ``n`` random points with radii and random forces."""
    from ..lattices import random_periodic_network
    s = random_periodic_network(n, seed=seed)
    rng = np.random.default_rng(seed + 1)
    c = s.contacts
    l = -c.branch
    unit = l / np.hypot(l[:, 0], l[:, 1])[:, None]
    force = -rng.exponential(1.0, len(c))[:, None] * unit
    radii = 0.3 * (1.0 + rspread * rng.uniform(-1.0, 1.0, s.n_particles))
    return Snapshot(cell=s.cell, ids=s.ids, positions=s.positions,
                    contacts=Contacts(c.id1, c.id2, force, c.branch), radii=radii)


def deformed(snap: Snapshot, gradient, noise: float = 0.01, seed: int = 1) -> Snapshot:
    """The same particles after a small affine deformation ``I + gradient`` of cell and
    positions plus random non-affine displacements (fraction ``noise`` of the spacing).
    Contacts are kept (same network), their branch vectors updated."""
    rng = np.random.default_rng(seed)
    F = np.eye(2) + np.asarray(gradient, dtype=float)
    cell = Cell(origin=snap.cell.origin, matrix=F @ snap.cell.matrix, periodic=True)
    s = snap.cell.fractional(snap.positions)
    u = rng.uniform(-noise, noise, snap.positions.shape)
    pos1 = cell.cartesian(s) + u
    frac1 = cell.fractional(pos1)
    image = np.floor(frac1).astype(np.int64)
    pos1 = cell.cartesian(frac1 - image)
    # branch vectors: same image shift n as the reference (minimum image at t0)
    i1, i2 = snap.contact_indices()
    n = snap.contact_shifts()
    l1 = pos1[i2] - pos1[i1] + (n + image[i2] - image[i1]) @ cell.matrix.T
    c = snap.contacts
    return Snapshot(cell=cell, ids=snap.ids, positions=pos1,
                    contacts=Contacts(c.id1, c.id2, c.force, -l1), radii=snap.radii,
                    timestep=snap.timestep + 1000)


# ---------------------------------------------------------------------------------------
# Cache: scenes as .npz under a temp dir (regenerated when missing)
# ---------------------------------------------------------------------------------------

def cache_dir() -> Path:
    d = Path(os.environ.get("DEM_STRAIN_BENCH_CACHE",
                            Path(os.environ.get("TMPDIR", "/tmp")) / "dem_strain_bench"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def save(snap: Snapshot, path: Path) -> None:
    c = snap.contacts
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, matrix=snap.cell.matrix, origin=snap.cell.origin, ids=snap.ids,
             positions=snap.positions, radii=snap.radii, id1=c.id1, id2=c.id2,
             force=c.force, branch=c.branch, timestep=snap.timestep)
    os.replace(tmp, path)


def load(path: Path) -> Snapshot:
    with np.load(path) as z:
        cell = Cell(origin=z["origin"], matrix=z["matrix"], periodic=True)
        return Snapshot(cell=cell, ids=z["ids"], positions=z["positions"],
                        contacts=Contacts(z["id1"], z["id2"], z["force"], z["branch"]),
                        radii=z["radii"], timestep=int(z["timestep"]))


SCENES = {"lattice": disordered_lattice, "delaunay": delaunay}


def scene(kind: str, n: int, seed: int = 0) -> Snapshot:
    """Scene ``kind`` of about ``n`` disks, from the cache if made before."""
    path = cache_dir() / f"{kind}-{n}-{seed}.npz"
    if path.exists():
        return load(path)
    snap = SCENES[kind](n, seed=seed)
    save(snap, path)
    return snap
