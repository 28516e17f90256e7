"""Benchmark scenes, cached as .npz: the loaded networks of :mod:`dem_strain.scenes`.

``lattice``: :func:`~dem_strain.scenes.disordered_lattice`, a jittered triangular lattice
with a fraction of its bonds removed (coordination ~4.2, like a dense frictional packing;
removing bonds also makes rattlers and dangling chains for the pruning to find), ~1 s for
10^6 disks. ``delaunay``: :func:`~dem_strain.scenes.random_loaded_network`, the periodic
Delaunay network of random points (slower to make; smaller N).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..scenes import disordered_lattice, random_loaded_network
from ..snapshot import Cell, Contacts, Snapshot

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


SCENES = {"lattice": disordered_lattice, "delaunay": random_loaded_network}


def scene(kind: str, n: int, seed: int = 0) -> Snapshot:
    """Scene ``kind`` of about ``n`` disks, from the cache if made before."""
    path = cache_dir() / f"{kind}-{n}-{seed}.npz"
    if path.exists():
        return load(path)
    snap = SCENES[kind](n, seed=seed)
    save(snap, path)
    return snap


# The deformation from a scene to its next frame: shear, compression and (on the lattice)
# non-affine noise. Random points' Delaunay triangles can be thin enough for any noise to
# flip one, so the Delaunay scene moves affinely.
NEXT_GRADIENT = [[1e-3, 2e-4], [0.0, -1e-3]]


def next_frame(kind: str, n: int, seed: int = 0) -> Snapshot:
    """The frame after :func:`scene` (same particles and contacts, deformed by
    ``NEXT_GRADIENT``, no image flags), from the cache if made before. Loaded from the file
    it is what a reader hands over: nothing validated or cached yet."""
    path = cache_dir() / f"{kind}-{n}-{seed}-next.npz"
    if not path.exists():
        from ..scenes import deformed
        ref = scene(kind, n, seed).validated()
        snap = deformed(ref, NEXT_GRADIENT, 0.01 if kind == "lattice" else 0.0, seed=1,
                        timestep=ref.timestep + 1000, image_flags=False)
        save(snap, path)
    return load(path)


__all__ = ["cache_dir", "save", "load", "SCENES", "scene", "NEXT_GRADIENT", "next_frame"]
