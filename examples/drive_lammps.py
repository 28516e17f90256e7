"""(b) Drive LAMMPS from Python and analyse in situ, with a shipped deck.

    python examples/drive_lammps.py [--particles 150] [--steps 2000] [--every 500]

Prepares a frictional packing with ``prepare.in``, then runs ``biaxial.in`` (y compressed at
a constant rate, x held at the confining pressure) through :class:`LammpsRun`. Every
``--every`` steps the callback receives the state from inside LAMMPS's one ``run``: it
builds the contact network, measures the increment since the previous state with eq. (19),
and checks it against the cell (exact) and the stress (8) against LAMMPS's virial (exact).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from dem_strain import ContactNetwork, Increment, stress_internal
from dem_strain.protocols import LammpsRun, deck_path
from dem_strain.testing import assert_strain_matches_cell, assert_stress_matches_virial
from dem_strain.trajectory import compose, log_strain

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--particles", type=int, default=150)
ap.add_argument("--steps", type=int, default=2000)
ap.add_argument("--every", type=int, default=500)
ap.add_argument("--erate", type=float, default=-0.05, help="y strain rate (1/time)")
args = ap.parse_args()

work = Path(tempfile.mkdtemp(prefix="dem_strain_example_"))
with LammpsRun(deck_path("prepare"), {"N": args.particles, "seed": 4711, "out": work / "p",
                                      "compress_steps": 15000, "relax_steps": 5000}):
    pass                                       # the deck runs to the end and writes p.restart

previous = None      # network of the last state: each increment is measured on it
gradients = []


def on_frame(frame) -> None:
    """Called by LAMMPS (through fix external) every --every steps, inside the run."""
    global previous
    snap = frame.snapshot
    assert_stress_matches_virial(frame)        # (8) = LAMMPS virial, to round-off
    net = ContactNetwork().compute(snap)
    line = f"step {snap.timestep:6d}  contacts {net.n_contacts:4d}  rattlers {net.n_rattlers:3d}"
    sigma = np.asarray(stress_internal(snap))
    line += f"  s_xx {sigma[0, 0]:9.4f}  s_yy {sigma[1, 1]:9.4f}"
    if previous is not None:
        inc = Increment(previous).compute(snap)
        assert_strain_matches_cell(inc)        # (19) = F1 F0^-1 - I of the cell
        gradients.append(np.asarray(inc.displacement_gradient))
        line += f"  dtheta_yy {gradients[-1][1, 1]: .3e}"
    print(line)
    previous = net


with LammpsRun(deck_path("biaxial"), {"restart": work / "p.restart", "steps": 0,
                                      "erate": args.erate}) as run:
    run.run(args.steps, analyze_every=args.every, callback=on_frame)

F = compose(gradients)
print("total F (composed exactly):\n", F)
print("log strain:\n", np.asarray(log_strain(F)))
