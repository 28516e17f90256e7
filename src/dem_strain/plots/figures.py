"""Figures of one snapshot or one increment, drawn with matplotlib's Agg canvas.

Every function returns a :class:`matplotlib.figure.Figure` built without pyplot (so importing
this module never changes a notebook's backend) and :func:`save_figure` writes it as PNG,
SVG or PDF, atomically. Periodic cells are drawn with the 3 x 3 images of everything,
clipped to the cell, so contacts and polygons that cross the boundary show on both sides.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, LineCollection, PolyCollection
from matplotlib.colors import Normalize, TwoSlopeNorm
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from ..errors import InputError
from ..fabric import anisotropy, normal_tangential_forces, orientation_classes
from ..local import LocalStrain, shear_strain, volumetric_strain
from ..network import CONTACT, SIDE, WALL, ContactNetwork
from ..snapshot import Snapshot

__all__ = ["plot_tessellation", "plot_rose", "plot_force_chains", "plot_local_strain",
           "save_figure", "face_polygons", "FIELDS", "FORMATS"]

FORMATS = ("png", "svg", "pdf")

# Colours: load-bearing disks warm, rattlers grey (the paper's Fig. 1 leaves them out).
_DISK, _RATTLER, _EDGE, _POLY = "#e8c07d", "#c8c8c8", "#1f1f1f", "#7aa6c2"

# Scalar fields of a displacement gradient for plot_local_strain: name -> (function, signed).
FIELDS = {
    "shear": (shear_strain, False),
    "volumetric": (volumetric_strain, True),
    "rotation": (lambda g: 0.5 * (g[..., 1, 0] - g[..., 0, 1]), True),
    "xx": (lambda g: g[..., 0, 0], True),
    "yy": (lambda g: g[..., 1, 1], True),
    "xy": (lambda g: 0.5 * (g[..., 0, 1] + g[..., 1, 0]), True),
}


# ---------------------------------------------------------------------------------------
# geometry helpers
# ---------------------------------------------------------------------------------------

def face_polygons(network: ContactNetwork) -> tuple[list[np.ndarray], np.ndarray]:
    """Vertex loops of the bounded polygons (absolute coordinates, one image each) and
    their tessellation face ids. On the torus each loop is placed so its centroid lies in
    the cell."""
    g = network.graph
    t = network.tessellation
    frames = network.half_edge_frames()
    pos, nxt = frames.absolute, frames.next
    roots = np.unique(frames.root)
    loops, ids = [], []
    snap = network.snapshot
    for root in roots:
        tf = int(frames.face[root])
        if tf == t.outer_face:
            continue
        he = int(root)
        order = [he]
        he = int(nxt[he])
        while he != root:  # walk the face: a plotting loop, O(half-edges) overall
            order.append(he)
            he = int(nxt[he])
        loop = pos[order]
        if g.periodic:
            frac = snap.cell.fractional(loop.mean(axis=0)[None])[0]
            loop = loop - snap.cell.shift(np.floor(frac)[None])[0]
        loops.append(loop)
        ids.append(tf)
    return loops, np.array(ids, np.int64)


def _centroid(loop: np.ndarray) -> np.ndarray:
    """Centre of gravity of a simple polygon (the V^f of eq. (17))."""
    a, b = loop, np.roll(loop, -1, axis=0)
    a = a - loop[0]
    b = b - loop[0]
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return loop[0] + ((a + b) * cross[:, None]).sum(axis=0) / (3.0 * cross.sum())


def _images(snap: Snapshot) -> np.ndarray:
    """Cartesian offsets of the images drawn: 3 x 3 on the torus, one otherwise."""
    if not snap.cell.periodic:
        return np.zeros((1, 2))
    n = np.array([(i, j) for j in (-1, 0, 1) for i in (-1, 0, 1)])
    return snap.cell.shift(n)


def _near(snap: Snapshot, points: np.ndarray, margin: float) -> np.ndarray:
    """Which items (rows of (k, 2) points or (k, m, 2) point sets) come within ``margin`` of
    the cell's bounding box: images far outside are left out, which keeps SVGs small.
    Off the torus everything is drawn (a free assembly may extend past its dump box)."""
    if not snap.cell.periodic:
        return np.ones(len(points), bool)
    h, o = snap.cell.matrix, snap.cell.origin
    corners = np.array([o, o + h[:, 0], o + h[:, 0] + h[:, 1], o + h[:, 1]])
    lo, hi = corners.min(axis=0) - margin, corners.max(axis=0) + margin
    p = points if points.ndim == 3 else points[:, None, :]
    inside = np.all((p >= lo) & (p <= hi), axis=2)
    # a long item can span the box with both ends outside: keep those too
    spans = np.any(p < lo, axis=1) & np.any(p > hi, axis=1)
    return inside.any(axis=1) | spans.any(axis=1)


def _wrapped(snap: Snapshot, x: np.ndarray) -> np.ndarray:
    """Points moved into the cell (periodic) or left as they are."""
    if not snap.cell.periodic:
        return x
    s = snap.cell.fractional(x)
    return snap.cell.cartesian(s - np.floor(s))


def _new_axes(snap: Snapshot, size: float = 7.0, title: str | None = None):
    fig = Figure(figsize=(size, size), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.set_aspect("equal")
    if snap.walls is not None:
        corners = snap.walls.corners
    else:
        h = snap.cell.matrix
        o = snap.cell.origin
        corners = np.array([o, o + h[:, 0], o + h[:, 0] + h[:, 1], o + h[:, 1]])
    clip = Polygon(corners, closed=True, fill=False, edgecolor="black", linewidth=1.2,
                   zorder=10)
    ax.add_patch(clip)
    if snap.is_free:  # free assembly: fit the particles
        lo, hi = snap.positions.min(axis=0), snap.positions.max(axis=0)
        r = float(np.nanmax(snap.radii)) if snap.radii is not None and len(snap.radii) else 0
        corners = np.array([lo - r, hi + r])
        clip.set_visible(False)
    pad = 0.02 * np.ptp(corners, axis=0).max()
    ax.set_xlim(corners[:, 0].min() - pad, corners[:, 0].max() + pad)
    ax.set_ylim(corners[:, 1].min() - pad, corners[:, 1].max() + pad)
    ax.set_xticks([])
    ax.set_yticks([])
    for side in ax.spines.values():
        side.set_visible(False)
    if title:
        ax.set_title(title, fontsize=10)
    return fig, ax, (clip if snap.cell.periodic else None)


def _clipped(collection, clip):
    if clip is not None:
        collection.set_clip_path(clip)
    return collection


def _disks(ax, snap: Snapshot, rows: np.ndarray, colour: str, clip, alpha: float = 1.0,
           edge: str = "#6b5a3a", z: int = 1) -> None:
    if snap.radii is None or len(rows) == 0:
        return
    x = _wrapped(snap, snap.positions[rows])
    offs = _images(snap)
    xy = (x[None, :, :] + offs[:, None, :]).reshape(-1, 2)
    d = np.tile(2.0 * snap.radii[rows], len(offs))
    keep = _near(snap, xy, float(d.max()) if len(d) else 0.0)
    xy, d = xy[keep], d[keep]
    coll = EllipseCollection(d, d, np.zeros_like(d), units="xy", offsets=xy,
                             offset_transform=ax.transData, facecolors=colour,
                             edgecolors=edge, linewidths=0.4, alpha=alpha, zorder=z)
    ax.add_collection(_clipped(coll, clip))


def _segments(snap: Snapshot, start: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """(k, 2, 2) segments start -> start + vec, start wrapped, with all drawn images."""
    a = _wrapped(snap, start)
    segs = np.stack([a, a + vec], axis=1)
    offs = _images(snap)
    return (segs[None] + offs[:, None, None, :]).reshape(-1, 2, 2)


def _visible(snap: Snapshot, segs: np.ndarray, *per_item: np.ndarray):
    """Segments (and per-segment arrays tiled over the images) that reach the cell."""
    keep = _near(snap, segs, 0.0)
    return (segs[keep],) + tuple(np.asarray(a)[keep] for a in per_item)


def _visible_polys(snap: Snapshot, loops: list, values: np.ndarray | None = None):
    """The images of the polygon loops that reach the cell (and their tiled values)."""
    polys, vals = [], []
    for o in _images(snap):
        for k, loop in enumerate(loops):
            moved = loop + o
            if _near(snap, moved[None], 0.0)[0]:
                polys.append(moved)
                if values is not None:
                    vals.append(values[k])
    return polys, np.array(vals)


def _network_segments(network: ContactNetwork, kinds=(CONTACT, WALL, SIDE)):
    g = network.graph
    keep = np.isin(g.edge_kind, kinds)
    return _segments(network.snapshot, g.positions[g.tail[keep]], g.edge_vector[keep]), keep


# ---------------------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------------------

def plot_tessellation(network: ContactNetwork, *, arrows: bool = False,
                      centroids: bool = True, title: str | None = None) -> Figure:
    """The tessellation as in Kruyt & Rothenburg (1996), Fig. 1.

    Disks of the load-bearing network, the contact network (centre to centre), the
    polygons it encloses (shaded, centroids dotted), rattlers and dangling particles greyed
    and their contacts dashed; ``arrows`` adds the polygon vectors h (20) at the contacts'
    midpoints, drawn at half length.
    """
    snap = network.snapshot
    fig, ax, clip = _new_axes(snap, title=title)
    rows_net = network.particle_rows
    others = np.setdiff1d(np.arange(snap.n_particles), rows_net)
    _disks(ax, snap, rows_net, _DISK, clip, alpha=0.55)
    _disks(ax, snap, others, _RATTLER, clip, alpha=0.8, edge="#9a9a9a")

    loops, _ = face_polygons(network)
    offs = _images(snap)
    polys, _ = _visible_polys(snap, loops)
    ax.add_collection(_clipped(PolyCollection(polys, facecolors=_POLY, alpha=0.22,
                                              edgecolors="none", zorder=2), clip))
    segs = _visible(snap, _network_segments(network)[0])[0]
    ax.add_collection(_clipped(LineCollection(segs, colors=_EDGE, linewidths=1.0,
                                              zorder=3), clip))
    # contacts the pruning dropped (rattler chains, floating clusters)
    g = network.graph
    in_net = np.zeros(snap.n_contacts, bool)
    in_net[g.contact[g.edge_kind == CONTACT]] = True
    if (~in_net).any():
        i1, _ = snap.contact_indices()
        dropped = _visible(snap, _segments(snap, snap.positions[i1[~in_net]],
                                           snap.branch_vectors()[~in_net]))[0]
        ax.add_collection(_clipped(LineCollection(dropped, colors="#8a8a8a", linewidths=0.8,
                                                  linestyles="--", zorder=3), clip))
    if centroids and loops:
        c = np.array([_centroid(loop) for loop in loops])
        cc = (c[None] + offs[:, None]).reshape(-1, 2)
        cc = cc[_near(snap, cc, 0.0)]
        ax.add_collection(_clipped(EllipseCollection(
            np.full(len(cc), 4.0), np.full(len(cc), 4.0), np.zeros(len(cc)), units="points",
            offsets=cc, offset_transform=ax.transData, facecolors=_POLY, zorder=4), clip))
    if arrows:
        l, h = network.branch_vectors, network.polygon_vectors
        mid = _wrapped(snap, g.positions[g.tail] + 0.5 * l)
        pts = (mid[None] + offs[:, None]).reshape(-1, 2)
        hh = np.tile(0.5 * h, (len(offs), 1))
        keep = _near(snap, pts, 0.0)
        pts, hh = pts[keep], hh[keep]
        q = ax.quiver(pts[:, 0], pts[:, 1], hh[:, 0], hh[:, 1], angles="xy",
                      scale_units="xy", scale=1.0, color="#b3342c", width=0.0025, zorder=5,
                      pivot="middle")
        _clipped(q, clip)
    _legend(ax, [(_DISK, "load-bearing disk"), (_RATTLER, "rattler / dangling"),
                 (_POLY, "polygon")] + ([("#b3342c", "polygon vector h/2")] if arrows else []))
    ax.text(0.0, -0.01, f"{network.n_particles} particles, {network.n_contacts} contacts, "
            f"{network.n_polygons} polygons, {network.n_rattlers} dropped",
            transform=ax.transAxes, fontsize=8, va="top")
    return fig


def _legend(ax, items) -> None:
    from matplotlib.patches import Patch
    ax.legend(handles=[Patch(facecolor=c, edgecolor="none", label=t) for c, t in items],
              loc="upper right", fontsize=7, framealpha=0.9).set_zorder(20)


def plot_force_chains(snapshot: Snapshot, *, title: str | None = None,
                      max_width: float = 6.0) -> Figure:
    """Force chains: every contact centre to centre, line width proportional to the size of
    its normal force (compression black, tension blue), over faint disks; wall contacts
    brown."""
    fig, ax, clip = _new_axes(snapshot, title=title)
    _disks(ax, snapshot, np.arange(snapshot.n_particles), "#f2f2f2", clip, edge="#bdbdbd")
    if snapshot.n_contacts:
        i1, _ = snapshot.contact_indices()
        l = snapshot.branch_vectors()
        n = l / np.linalg.norm(l, axis=1)[:, None]
        fn = -(snapshot.contacts.force * n).sum(axis=1)   # compression positive
        top = float(np.abs(fn).max()) or 1.0
        reps = len(_images(snapshot))
        segs = _segments(snapshot, snapshot.positions[i1], l)
        width = np.tile(np.maximum(np.abs(fn) / top * max_width, 0.15), reps)
        colour = np.where(np.tile(fn, reps) >= 0, "#222222", "#3b6fb6")
        segs, width, colour = _visible(snapshot, segs, width, colour)
        ax.add_collection(_clipped(LineCollection(segs, linewidths=width, colors=colour,
                                                  capstyle="round", zorder=3), clip))
        ax.text(0.0, -0.01, f"line width: normal force, max {top:.3g} (compression "
                "black, tension blue)", transform=ax.transAxes, fontsize=8, va="top")
    if snapshot.wall_contacts is not None and len(snapshot.wall_contacts):
        w = snapshot.wall_contacts
        x = snapshot.positions[snapshot.wall_indices()]
        segs = np.stack([x, w.point], axis=1)
        f = np.linalg.norm(w.force, axis=1)
        top = float(f.max()) or 1.0
        ax.add_collection(LineCollection(segs, linewidths=np.maximum(f / top * max_width,
                                                                     0.15),
                                         colors="#7a4b00", zorder=3))
    return fig


def plot_rose(snapshot: Snapshot, n_classes: int = 36, *, title: str | None = None) -> Figure:
    """Rose diagrams of contact orientation E(phi), mean normal force and mean tangential
    force per orientation class, with the second-order Fourier fits of
    :func:`dem_strain.fabric.anisotropy` (compression positive normal force)."""
    if snapshot.n_contacts < 2:
        raise snapshot.error("a rose diagram needs contacts; this frame has "
                             f"{snapshot.n_contacts}")
    l = snapshot.contact_vectors()
    _, fn, ft = normal_tangential_forces(snapshot)
    classes = orientation_classes(l, n_classes)
    fit = anisotropy(snapshot)
    phi = np.linspace(0, 2 * np.pi, 361)
    centres, width = classes.centres, classes.width

    fig = Figure(figsize=(12, 4.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax1 = fig.add_subplot(1, 3, 1, projection="polar")
    ax1.bar(centres, classes.distribution, width=width, color=_POLY, alpha=0.6,
            edgecolor="white", label="contacts")
    ax1.plot(phi, (1 + fit.a * np.cos(2 * (phi - fit.theta_a))) / (2 * np.pi), color="k",
             label=f"fit a = {fit.a:.3f}")
    ax1.set_title("contact orientation E(phi)", fontsize=10, y=1.08)

    ax2 = fig.add_subplot(1, 3, 2, projection="polar")
    mean_n = classes.averages(fn)[:, 0]
    ax2.bar(centres, np.nan_to_num(mean_n), width=width, color=_DISK, alpha=0.8,
            edgecolor="white", label="class mean")
    ax2.plot(phi, fit.f0 * (1 + fit.a_n * np.cos(2 * (phi - fit.theta_n))), color="k",
             label=f"fit a_n = {fit.a_n:.3f}")
    ax2.set_title("mean normal force f_n(phi)", fontsize=10, y=1.08)

    ax3 = fig.add_subplot(1, 3, 3)
    mean_t = classes.averages(ft)[:, 0]
    ax3.bar(np.degrees(centres), np.nan_to_num(mean_t), width=np.degrees(width) * 0.9,
            color="#b9a3d0", label="class mean")
    ax3.plot(np.degrees(phi), -fit.f0 * fit.a_t * np.sin(2 * (phi - fit.theta_t)), color="k",
             label=f"fit a_t = {fit.a_t:.3f}")
    ax3.axhline(0, color="0.6", linewidth=0.6)
    ax3.set_xlim(0, 360)
    ax3.set_xticks(range(0, 361, 90))
    ax3.set_xlabel("phi (degrees)")
    ax3.set_ylabel("mean tangential force")
    ax3.set_title("mean tangential force f_t(phi)", fontsize=10)
    for ax in (ax1, ax2):
        ax.set_rlabel_position(67.5)                  # radial labels off the bars' axis
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(-0.18, 1.1))
    ax3.legend(fontsize=7, loc="lower left")
    # below the panels: a suptitle collides with the polar axes' titles
    fig.supxlabel(title or f"{snapshot.n_contacts} contacts, {n_classes} classes",
                  fontsize=11)
    return fig


def plot_local_strain(local: LocalStrain, field: str = "shear", *,
                      title: str | None = None, particles: bool = False,
                      arrows: bool = False) -> Figure:
    """The local strain field of an increment: each polygon coloured by ``field`` of its
    own displacement gradient (see :data:`FIELDS`), on the reference frame. ``particles``
    adds the per-particle averages as coloured dots; ``arrows`` the non-affine relative
    displacements Delta l - theta l at the contacts' midpoints (scaled to be seen)."""
    if field not in FIELDS:
        raise InputError(f"unknown strain field {field!r}; one of {', '.join(FIELDS)}")
    fn, signed = FIELDS[field]
    net = local.network
    snap = net.snapshot
    fig, ax, clip = _new_axes(snap, title=title)
    loops, ids = face_polygons(net)
    values = fn(local.face_gradient[ids])
    finite = values[np.isfinite(values)]
    if signed:
        top = float(np.abs(finite).max()) if len(finite) else 1.0
        norm = TwoSlopeNorm(0.0, -top or -1.0, top or 1.0)
        cmap = "RdBu_r"
    else:
        norm = Normalize(0.0, float(finite.max()) if len(finite) and finite.max() > 0 else 1.0)
        cmap = "viridis"
    offs = _images(snap)
    polys, tiled = _visible_polys(snap, loops, values)
    coll = PolyCollection(polys, array=tiled, cmap=cmap, norm=norm,
                          edgecolors="white", linewidths=0.3, zorder=2)
    ax.add_collection(_clipped(coll, clip))
    segs = _visible(snap, _network_segments(net)[0])[0]
    ax.add_collection(_clipped(LineCollection(segs, colors="#333333", linewidths=0.4,
                                              alpha=0.5, zorder=3), clip))
    if particles:
        rows = net.particle_rows
        pv = fn(local.particle_gradient[rows])
        x = _wrapped(snap, snap.positions[rows])
        xy = (x[None] + offs[:, None]).reshape(-1, 2)
        keep = _near(snap, xy, 0.0)
        sc = ax.scatter(xy[keep, 0], xy[keep, 1], c=np.tile(pv, len(offs))[keep], cmap=cmap,
                        norm=norm,
                        s=12, edgecolors="k", linewidths=0.3, zorder=4)
        _clipped(sc, clip)
    if arrows:
        g = net.graph
        na = local.non_affine
        mid = _wrapped(snap, g.positions[g.tail] + 0.5 * net.branch_vectors)
        size = float(np.median(np.linalg.norm(net.branch_vectors, axis=1)))
        big = float(np.abs(na).max()) or 1.0
        scale = 0.5 * size / big  # the largest arrow is half a contact long
        pts = (mid[None] + offs[:, None]).reshape(-1, 2)
        vv = np.tile(na * scale, (len(offs), 1))
        keep = _near(snap, pts, 0.0)
        pts, vv = pts[keep], vv[keep]
        q = ax.quiver(pts[:, 0], pts[:, 1], vv[:, 0], vv[:, 1], angles="xy",
                      scale_units="xy", scale=1.0, color="k", width=0.002, zorder=5)
        _clipped(q, clip)
    cb = fig.colorbar(coll, ax=ax, shrink=0.75, pad=0.01)
    cb.set_label(f"{field} strain of each polygon" if field != "rotation"
                 else "rotation of each polygon (rad)")
    theta = np.asarray(local.average())
    # the mean gradient's own value of the field too: the footer's matrix is the gradient,
    # not the field plotted (for the linear fields this is the field's area-weighted mean)
    own = float(fn(theta[None])[0])
    ax.text(0.0, -0.01, "area-weighted mean = eq. (19): "
            f"[[{theta[0, 0]:.3e}, {theta[0, 1]:.3e}], [{theta[1, 0]:.3e}, {theta[1, 1]:.3e}]]"
            f"; its {field}: {own:.3e}",
            transform=ax.transAxes, fontsize=8, va="top")
    return fig


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 150) -> Path:
    """Write ``fig`` to ``path`` (format from the suffix: png, svg, pdf), atomically."""
    from ..reports import atomic_open
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in FORMATS:
        raise InputError(f"cannot write a figure as {path.suffix or 'no suffix'!r}; use "
                         f"{', '.join('.' + f for f in FORMATS)}", file=str(path))
    with atomic_open(path, "wb") as fh:
        # SVG without a date, so regenerated figures only differ when the picture does
        meta = {"Date": None} if fmt == "svg" else None
        fig.savefig(fh, format=fmt, dpi=dpi, metadata=meta)
    return path

