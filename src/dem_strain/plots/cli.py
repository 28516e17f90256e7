"""CLI commands of this layer (registered by dem_strain.cli): ``dem-strain plot ...``.

::

    dem-strain plot tessellation --atoms A --contacts C [--frame K] [--arrows] --out fig.png
    dem-strain plot rose         --atoms A --contacts C [--frame K] --out rose.svg
    dem-strain plot forces       --atoms A --contacts C [--frame K] --out forces.png
    dem-strain plot strain       --atoms A --contacts C [--frames K0 K1] [--field shear] --out s.png

Frames are indices in the dumps (negative counts from the end) or ``--timestep T``.
Figures are written atomically; a bad input leaves no file behind.
"""

from __future__ import annotations

import argparse
from collections import deque

from .. import options as O
from ..errors import InputError


def register(sub, studies) -> None:
    """Add ``plot`` and its subcommands to the top-level subparsers.

    Each parser sets ``func=callable(args) -> int``; bad input raises DemStrainError.
    """
    plot = sub.add_parser("plot", help="figures: tessellation, rose diagrams, force chains, "
                          "local strain (PNG, SVG, PDF)")
    kinds = plot.add_subparsers(dest="figure", required=True)

    def common(p: argparse.ArgumentParser, frames: bool = False) -> None:
        p.add_argument("--atoms", required=True, help="dump custom (particles): a file, a "
                       "quoted glob ('atoms.*.dump') or a folder, read in time order")
        p.add_argument("--contacts", required=True, help="dump local (contacts), as --atoms")
        p.add_argument("--columns", default=None, help="contact column map (as in "
                       "analyze; default: columns named id1 id2 fx fy [dx dy])")
        p.add_argument("--walls", default=None, metavar="xlo=ID,xhi=ID,ylo=ID,yhi=ID",
                       help="wall fixes whose contacts arrays f_ID[1..8] the atoms dump "
                       "holds (as for analyze), or 'box' (default: none)")
        # by index or by timestep, not both (both were taken, the timesteps silently winning)
        which = p.add_mutually_exclusive_group()
        if frames:
            which.add_argument("--frames", type=int, nargs=2, default=(0, -1),
                               metavar=("K0", "K1"), help="reference and current frame "
                               "index (default: first and last)")
            which.add_argument("--timesteps", type=int, nargs=2, default=None,
                               metavar=("T0", "T1"), help="select the frames by timestep "
                               "instead (default: by --frames)")
        else:
            which.add_argument("--frame", type=int, default=0,
                               help="frame index (default 0; negative counts from the end)")
            which.add_argument("--timestep", type=int, default=None,
                               help="select the frame by timestep instead (default: by "
                               "--frame)")
        p.add_argument("--out", action="append", required=True,
                       help="output file, .png .svg or .pdf (repeat for several)")
        p.add_argument("--title", default=None, help="figure title (default: the figure's "
                       "own, saying what it shows)")
        p.add_argument("--dpi", type=O.integer(*O.DPI), default=150,
                       help=f"resolution of a PNG {O.span(*O.DPI)}")

    p = kinds.add_parser("tessellation", help="disks, contacts and polygons, as in the "
                         "paper's Fig. 1; rattlers greyed")
    common(p)
    p.add_argument("--arrows", action="store_true", help="draw the polygon vectors h")
    p.add_argument("--method", default="fast", choices=["fast", "reference"],
                   help="tessellation: vectorised 'fast' or the networkx/shapely 'reference'")
    p.set_defaults(func=_cmd_tessellation)

    p = kinds.add_parser("rose", help="rose diagrams of contact orientation and mean "
                         "normal / tangential force, with the Fourier fits")
    common(p)
    p.add_argument("--classes", type=O.integer(*O.CLASSES), default=36,
                   help=f"orientation classes {O.span(*O.CLASSES)}")
    p.set_defaults(func=_cmd_rose)

    p = kinds.add_parser("forces", help="force chains (line width ~ normal force)")
    common(p)
    p.set_defaults(func=_cmd_forces)

    p = kinds.add_parser("strain", help="local strain field: each polygon's own "
                         "displacement gradient between two frames")
    common(p, frames=True)
    p.add_argument("--field", default="shear",
                   choices=["shear", "volumetric", "rotation", "xx", "yy", "xy"],
                   help="per polygon, of its displacement gradient g with symmetric part e: "
                   "shear = the maximum shear strain sqrt(((e_xx - e_yy)/2)^2 + e_xy^2); "
                   "volumetric = e_xx + e_yy; rotation = (g_yx - g_xy)/2 (rad); xx, yy, xy "
                   "= components of e")
    p.add_argument("--particles", action="store_true", help="add per-particle averages")
    p.add_argument("--arrows", action="store_true",
                   help="add the non-affine relative displacements at the contacts")
    p.set_defaults(func=_cmd_strain)


# ---------------------------------------------------------------------------------------

def _check_outputs(paths: list[str]) -> None:
    # refuse a bad suffix before any work, so nothing is computed for nothing
    from .figures import FORMATS  # matplotlib: only when a figure is asked for
    for path in paths:
        suffix = path.rsplit(".", 1)[-1].lower() if "." in path else ""
        if suffix not in FORMATS:
            what = f"'.{suffix}'" if suffix else "a file without suffix"
            raise InputError(f"cannot write a figure as {what}; use "
                             f"{', '.join('.' + f for f in FORMATS)}", file=path)


def select_snapshots(args, indices: list[int] | None = None,
                     timesteps: list[int] | None = None) -> list:
    """The snapshots at frame ``indices`` (negative from the end) or at ``timesteps``,
    read in one streaming pass; InputError if a frame is not there."""
    from ..readers import read_snapshot, read_snapshots
    if timesteps is not None:
        return [read_snapshot(args.atoms, args.contacts, columns=args.columns,
                              walls=args.walls, timestep=t) for t in timesteps]
    want = sorted({k for k in indices if k >= 0})
    back = max([-k for k in indices if k < 0], default=0)
    found: dict[int, object] = {}
    tail: deque = deque(maxlen=back or None)
    n = 0
    stop = max(want) if want and not back else None
    for k, snap in enumerate(read_snapshots(args.atoms, args.contacts, columns=args.columns,
                                            walls=args.walls)):
        n = k + 1
        if k in want:
            found[k] = snap
        if back:
            tail.append(snap)
        if stop is not None and k >= stop:
            break
    out = []
    for k in indices:
        snap = found.get(k) if k >= 0 else (tail[k] if -k <= len(tail) else None)
        if snap is None:
            raise InputError(f"no frame {k}: the dumps have {n} frame(s)",
                             file=f"{args.atoms} + {args.contacts}")
        out.append(snap)
    return out


def _one(args):
    if args.timestep is not None:
        return select_snapshots(args, timesteps=[args.timestep])[0]
    return select_snapshots(args, [args.frame])[0]


def _save(fig, args) -> int:
    from .figures import save_figure
    for path in args.out:
        save_figure(fig, path, dpi=args.dpi)
        if not args.quiet:
            print(f"wrote {path}")
    return 0


def _cmd_tessellation(args) -> int:
    from ..network import ContactNetwork
    from .figures import plot_tessellation
    _check_outputs(args.out)
    net = ContactNetwork(args.method).compute(_one(args))
    return _save(plot_tessellation(net, arrows=args.arrows, title=args.title), args)


def _cmd_rose(args) -> int:
    from .figures import plot_rose
    _check_outputs(args.out)
    if args.classes < 4:
        raise InputError(f"--classes must be at least 4, got {args.classes}")
    return _save(plot_rose(_one(args), args.classes, title=args.title), args)


def _cmd_forces(args) -> int:
    from .figures import plot_force_chains
    _check_outputs(args.out)
    return _save(plot_force_chains(_one(args), title=args.title), args)


def _cmd_strain(args) -> int:
    from ..local import local_strain
    from ..network import ContactNetwork
    from ..strain import Increment
    from .figures import plot_local_strain
    _check_outputs(args.out)
    if args.timesteps is not None:
        s0, s1 = select_snapshots(args, timesteps=list(args.timesteps))
    else:
        s0, s1 = select_snapshots(args, list(args.frames))
    if s0.timestep == s1.timestep:
        raise InputError(f"the two frames are the same (timestep {s0.timestep}): a strain "
                         "needs two different frames")
    local = local_strain(Increment(ContactNetwork().compute(s0)).compute(s1))
    title = args.title or (f"local {args.field} strain, timesteps {s0.timestep} -> "
                           f"{s1.timestep}")
    return _save(plot_local_strain(local, args.field, title=title, particles=args.particles,
                                   arrows=args.arrows), args)


__all__ = ["register", "select_snapshots"]
