"""Regenerate the README figures from a real LAMMPS run (about a minute).

    .venv/bin/python docs/figures/make_figures.py [--out docs/figures]

A 400-disk frictional assembly is prepared with the shipped ``prepare.in`` deck, compressed
biaxially with ``biaxial.in`` through :class:`dem_strain.protocols.LammpsRun` (dumps written
in-situ), and every figure is drawn by the ``dem-strain plot`` command from those dumps.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from dem_strain.cli import main as cli
from dem_strain.protocols import LammpsRun, deck_path

N, SEED = 400, 2024
ERATE, STEPS, EVERY = -0.02, 5000, 1000   # 2% axial strain (dt 2e-4), six frames


def run(work: Path) -> Path:
    """Prepare and load the assembly; return the folder with atoms.dump + contacts.dump."""
    prepared = work / "prepared"
    with LammpsRun(deck_path("prepare"), {"N": N, "seed": SEED, "compress_steps": 20000,
                                          "relax_steps": 10000, "out": prepared}):
        pass
    dumps = work / "biaxial"
    with LammpsRun(deck_path("biaxial"), {"restart": f"{prepared}.restart", "steps": 0,
                                          "erate": ERATE, "xfix": 0}) as lmp:
        lmp.run(STEPS, dump_every=EVERY, dump_dir=dumps)
    return dumps


def draw(dumps: Path, out: Path) -> None:
    a, c = str(dumps / "atoms.dump"), str(dumps / "contacts.dump")
    src = ["--atoms", a, "--contacts", c]
    figures = [
        ["tessellation", *src, "--frame", "0", "--title",
         f"Tessellation of a {N}-disk LAMMPS packing (cf. Kruyt & Rothenburg 1996, Fig. 1)"],
        ["tessellation", *src, "--frame", "0", "--arrows", "--title",
         "Polygon vectors h (eq. 20), drawn at half length"],
        ["rose", *src, "--frame", "-1", "--title",
         f"Biaxial compression, axial strain {-ERATE * STEPS * 2e-4:.0%}: fabric and forces"],
        ["forces", *src, "--frame", "-1", "--title", "Force chains (width ~ normal force)"],
        ["strain", *src, "--frames", "0", "-1", "--field", "shear", "--title",
         "Local shear strain of each polygon, whole test"],
        ["strain", *src, "--frames", "0", "-1", "--field", "volumetric", "--title",
         "Local volumetric strain of each polygon, whole test"],
    ]
    names = ["tessellation", "polygon-vectors", "rose", "force-chains", "local-shear",
             "local-volumetric"]
    for name, args in zip(names, figures):
        outs = ["--out", str(out / f"{name}.png"), "--out", str(out / f"{name}.svg")]
        assert cli(["--quiet", "plot", *args, *outs, "--dpi", "100"]) == 0, name


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        draw(run(Path(tmp)), Path(args.out))
