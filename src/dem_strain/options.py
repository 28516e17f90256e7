"""Bounded numeric command-line options: every number a command takes has a documented range,
checked before any work (argparse prints ``argument --dpi: must be in [10, 1200], got 0`` and
exits with status 2). The ranges are in each option's ``--help``.

Why bounds at all: ``--dpi 100000`` ran out of memory drawing, ``--classes 100000`` took
100 s and 2 GB, a zero-step ``--strain`` wrote NaN.
"""

from __future__ import annotations

import argparse
import math

# The ranges, by what they bound (used by several commands).
PARTICLES = (3, 1_000_000)
SEED = (1, 2**31 - 1)          # LAMMPS seeds are positive 32-bit integers
EVERY = (1, 10**9)             # analysis / dump intervals, step budgets
STRAIN = (0.0, 1.0)            # engineering strain of a protocol run, (0, 1]
FRICTION = (0.0, 100.0)        # Coulomb coefficient mu
DPI = (10, 1200)               # figure resolution
CLASSES = (4, 720)             # orientation classes of a rose diagram


def integer(lo: int, hi: int):
    """An argparse type: an integer in [lo, hi]."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text[:40]!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be in [{lo}, {hi}], got {value}")
        return value
    parse.__name__ = "integer"
    return parse


def number(lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False):
    """An argparse type: a finite number in [lo, hi] (open ends where asked)."""
    left, right = "(" if lo_open else "[", ")" if hi_open else "]"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text[:40]!r}") from None
        inside = (math.isfinite(value) and (value > lo if lo_open else value >= lo)
                  and (value < hi if hi_open else value <= hi))
        if not inside:
            raise argparse.ArgumentTypeError(f"must be in {left}{lo:g}, {hi:g}{right}, "
                                             f"got {text[:40]}")
        return value
    parse.__name__ = "number"
    return parse


def span(lo, hi, *, lo_open: bool = False, hi_open: bool = False) -> str:
    """The range as help text, e.g. ``(range [1, 1e+09])``."""
    fmt = (lambda v: f"{v:g}") if isinstance(lo, float) or isinstance(hi, float) else str
    return (f"(range {'(' if lo_open else '['}{fmt(lo)}, {fmt(hi)}"
            f"{')' if hi_open else ']'})")


def add_common_timesteps(parser: argparse.ArgumentParser) -> None:
    """``--common-timesteps`` (dest ``common_timesteps``), as ``analyze`` and ``compare``
    take it: the pairing of the two dumps' frames (``timesteps="common"`` of
    :func:`dem_strain.readers.read_snapshots`)."""
    parser.add_argument("--common-timesteps", action="store_true",
                        help="analyse only the timesteps both dumps hold, skipping the "
                        "others with one warning (dumps written at different intervals, or "
                        "a run stopped between writing the two); default: every timestep "
                        "must be in both", dest="common_timesteps")


def timesteps(args: argparse.Namespace) -> str:
    """The ``timesteps=`` of the readers that ``--common-timesteps`` asks for."""
    return "common" if args.common_timesteps else "paired"


__all__ = ["integer", "number", "span", "add_common_timesteps", "timesteps", "PARTICLES",
           "SEED", "EVERY", "STRAIN", "FRICTION", "DPI", "CLASSES"]
