"""An independent LAMMPS scene, written with LAMMPS's own dump commands (not our runner):
periodic triclinic, frictional, rotating, bidisperse, deforming. Used by the CLI test."""

from __future__ import annotations

import os
from pathlib import Path

# The box of the two-disk bond-style tests: 2D, periodic, bpm/sphere atoms with room for one
# bond each, bonded pairs excluded from pair forces (the disks are created by each test).
BONDED_PAIR_BOX = ["units lj", "dimension 2", "boundary p p p", "atom_style bpm/sphere",
                   "special_bonds lj/coul 0 1 1", "comm_modify vel yes cutoff 3.0",
                   "region box block -5 5 -5 5 -0.5 0.5",
                   "create_box 1 box bond/types 1 extra/bond/per/atom 2 "
                   "extra/special/per/atom 2"]

DECK = """
units           lj
dimension       2
atom_style      sphere
boundary        p p p
comm_modify     vel yes
lattice         sq 1.04
region          box prism 0 {n} 0 {n} -0.5 0.5 0.0 0.0 0.0 units lattice
create_box      2 box
create_atoms    1 box
set             type 1 diameter 1.0
set             type 1 density 1.0
group           big id <> 1 1000000
set             group all type/fraction 2 0.5 {seed}
set             type 2 diameter 1.1
velocity        all create 0.5 {seed} loop geom
pair_style      granular
pair_coeff      * * hooke 1000.0 {damp} tangential linear_history 800.0 {damp} 0.5
neighbor        0.3 bin
fix             integrate all nve/sphere disc
fix             planar all enforce2d
fix             shear all deform 1 xy erate 0.02 y scale 0.995 remap v flip no
timestep        0.001
compute         pl all pair/local fx fy p1 p2 p10 p11 cutoff radius
compute         pp all property/local patom1 patom2 cutoff radius
compute         pv all pressure NULL virial
fix             pvir all ave/time {every} 1 {every} c_pv[1] c_pv[2] c_pv[4] file {out}/virial.txt format " %.17g"
dump            atoms all custom {every} {out}/atoms.dump id type x y radius ix iy
dump_modify     atoms format float %.17g
dump            contacts all local {every} {out}/contacts.dump c_pp[1] c_pp[2] c_pl[1] c_pl[2] c_pl[3] c_pl[4] c_pl[5] c_pl[6]
dump_modify     contacts format float %.17g
run             {steps}
"""

COLUMNS = "id1=c_pp[1],id2=c_pp[2],fx=c_pl[1]+c_pl[3],fy=c_pl[2]+c_pl[4],dx=c_pl[5],dy=c_pl[6]"


def make_scene(out: str | os.PathLike, n: int = 12, steps: int = 600, every: int = 100,
               seed: int = 4321, damp: float = 0.0) -> Path:
    """Run the deck into ``out``; return the folder (atoms.dump, contacts.dump, virial.txt).

    Damping defaults to zero: ``dump local`` evaluates pair/local at output time, after the
    final velocity update, so velocity-dependent damping forces in the dump are not the
    forces the step's virial summed (a fact of LAMMPS, tested in test_cli.py).
    """
    from dem_strain.lammps_env import import_lammps
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lmp = import_lammps().lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    try:
        lmp.commands_string(DECK.format(n=n, seed=seed, every=every, steps=steps, out=out, damp=damp))
    finally:
        lmp.close()
    return out


def read_virial(path: str | os.PathLike) -> dict:
    """timestep -> (pxx, pyy, pxy) from fix ave/time output."""
    rows = {}
    for line in Path(path).read_text().splitlines():
        if line.startswith("#") or not line.strip():
            continue
        t, pxx, pyy, pxy = line.split()
        rows[int(t)] = (float(pxx), float(pyy), float(pxy))
    return rows
