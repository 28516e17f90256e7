"""Figures: every plot command writes PNG and SVG from real LAMMPS dumps; geometry is right."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from dem_strain.scenes import deformed
from conftest import with_zero_images
from lammps_scene import COLUMNS, make_scene
from matplotlib.collections import EllipseCollection
from matplotlib.colors import to_rgba

from dem_strain.cli import main
from dem_strain.scenes import random_periodic_network, random_planar_network, walled_lattice
from dem_strain.local import local_strain
from dem_strain.network import ContactNetwork
from dem_strain.plots import (face_polygons, plot_force_chains, plot_local_strain, plot_rose,
                              plot_tessellation, save_figure)
from dem_strain.plots.figures import _RATTLER, _centroid
from dem_strain.snapshot import Contacts
from dem_strain.strain import Increment

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A real LAMMPS run (triclinic, deforming, frictional), LAMMPS's own dumps."""
    return make_scene(tmp_path_factory.mktemp("plots") / "scene", n=10, steps=300, every=100)


def _src(scene):
    return ["--atoms", str(scene / "atoms.dump"), "--contacts", str(scene / "contacts.dump"),
            "--columns", COLUMNS]


def _check_files(*paths):
    for p in paths:
        data = p.read_bytes()
        if p.suffix == ".png":
            assert data.startswith(PNG)
        else:
            assert b"<svg" in data[:2000]
        assert not list(p.parent.glob(f".{p.name}.*.tmp"))


@pytest.mark.lammps
@pytest.mark.parametrize("figure,extra", [
    ("tessellation", []), ("tessellation", ["--arrows", "--frame", "-1"]),
    ("rose", ["--frame", "2", "--classes", "24"]), ("forces", ["--timestep", "200"]),
    ("strain", []), ("strain", ["--frames", "1", "3", "--field", "volumetric", "--particles",
                                "--arrows"]),
])
def test_every_plot_writes_png_and_svg_from_a_lammps_run(scene, tmp_path, figure, extra):
    png, svg = tmp_path / f"{figure}.png", tmp_path / f"{figure}.svg"
    assert main(["--quiet", "plot", figure, *_src(scene), *extra, "--out", str(png),
                 "--out", str(svg)]) == 0
    _check_files(png, svg)


@pytest.mark.lammps
@pytest.mark.parametrize("args,message", [
    (["tessellation", "--frame", "9"], "no frame 9"),
    (["strain", "--frames", "1", "1"], "same"),
    (["rose", "--timestep", "150"], "no frame with timestep 150"),
])
def test_plot_refuses_bad_frames_and_leaves_nothing(scene, tmp_path, capsys, args, message):
    out = tmp_path / "fig.png"
    assert main(["plot", args[0], *_src(scene), *args[1:], "--out", str(out)]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("figure, args", [
    ("strain", ["--frames", "0", "1", "--timesteps", "0", "3000"]),
    ("rose", ["--frame", "1", "--timestep", "150"])])
def test_plot_takes_frames_by_index_or_by_timestep_not_both(tmp_path, capsys, figure, args):
    out = tmp_path / "fig.png"
    with pytest.raises(SystemExit) as stop:
        main(["plot", figure, "--atoms", "a.dump", "--contacts", "c.dump", *args,
              "--out", str(out)])
    assert stop.value.code == 2 and "not allowed with argument" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.lammps
def test_plot_refuses_an_unknown_format_before_any_work(scene, tmp_path, capsys):
    assert main(["plot", "forces", *_src(scene), "--out", str(tmp_path / "f.jpg")]) != 0
    assert "'.jpg'" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("make", [
    lambda: with_zero_images(random_periodic_network(80, seed=2)),
    lambda: random_planar_network(60, seed=1),
    lambda: walled_lattice(5, jitter=0.1, seed=3),
])
def test_face_polygons_tile_the_area_with_the_tessellations_centroids(make):
    snap = make()
    net = ContactNetwork().compute(snap)
    loops, ids = face_polygons(net)
    t = net.tessellation
    assert len(loops) == t.n_polygons
    areas = [0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
             for p in loops]
    np.testing.assert_allclose(areas, t.face_area[ids], rtol=1e-10)
    assert sum(areas) == pytest.approx(net.area, rel=1e-12)
    for loop, f in zip(loops, ids):
        d = _centroid(loop) - t.face_centroid[f]
        if snap.cell.periodic:  # the same point up to a lattice vector
            d = d - snap.cell.shift(np.rint(snap.cell.fractional(d + snap.cell.origin)))
        assert np.abs(d).max() < 1e-9
        if snap.cell.periodic:  # drawn with its centroid inside the cell
            s = snap.cell.fractional(_centroid(loop)[None])[0]
            assert np.all((s >= -1e-12) & (s < 1 + 1e-12))


def test_rattlers_are_greyed():
    snap = random_planar_network(60, seed=4)
    c = snap.contacts
    lonely = (c.id1 != 5) & (c.id2 != 5) & (c.id1 != 9) & (c.id2 != 9)
    snap = replace(snap, contacts=Contacts(c.id1[lonely], c.id2[lonely], c.force[lonely],
                                           c.branch[lonely]),
                   radii=np.full(60, 0.2), _cache={}).validated()
    net = ContactNetwork().compute(snap)
    fig = plot_tessellation(net)
    disks = [col for col in fig.axes[0].collections if isinstance(col, EllipseCollection)
             and len(col.get_offsets()) and col.get_facecolor().shape[0] == 1]
    grey = [col for col in disks if np.allclose(col.get_facecolor()[0][:3],
                                                to_rgba(_RATTLER)[:3])]
    assert len(grey) == 1 and len(grey[0].get_offsets()) == net.n_rattlers >= 2


def test_figure_api_on_walls_and_torus(tmp_path):
    w = walled_lattice(5, jitter=0.1, seed=1)
    rng = np.random.default_rng(0)
    w1 = replace(w, positions=w.positions + 0.02 * rng.standard_normal(w.positions.shape),
                 _cache={})
    local = local_strain(Increment(ContactNetwork().compute(w)).compute(w1))
    for name, fig in (("walls-tess.svg", plot_tessellation(local.network, arrows=True)),
                      ("walls-strain.png", plot_local_strain(local, "rotation")),
                      ("walls-forces.png", plot_force_chains(w))):
        _check_files(save_figure(fig, tmp_path / name))
    s0 = with_zero_images(random_periodic_network(80, seed=2))
    s1 = deformed(s0, [[0.01, 0.02], [0.0, 0.0]], 0.05, contacts=False)
    local = local_strain(Increment(ContactNetwork().compute(s0)).compute(s1))
    fig = plot_local_strain(local, "xy", particles=True)
    _check_files(save_figure(fig, tmp_path / "torus.svg"))
    # the footer gives the mean gradient (19) and the plotted field's value of it: the xy
    # field's area-weighted mean, 0.01 here (the cell's xy shear 0.02, halved)
    footer = [t.get_text() for t in fig.axes[0].texts if "eq. (19)" in t.get_text()][0]
    theta = np.asarray(local.average())
    assert f"; its xy: {0.5 * (theta[0, 1] + theta[1, 0]):.3e}" in footer
    assert abs(0.5 * (theta[0, 1] + theta[1, 0]) - 0.01) < 1e-12


def test_rose_needs_contacts_and_fields_must_exist():
    from dem_strain.errors import DemStrainError
    s0 = with_zero_images(random_periodic_network(40, seed=2))
    empty = replace(s0, contacts=Contacts.empty(), _cache={})
    with pytest.raises(DemStrainError, match="needs contacts"):
        plot_rose(empty)
    local = local_strain(Increment(ContactNetwork().compute(s0)).compute(s0))
    with pytest.raises(DemStrainError, match="unknown strain field"):
        plot_local_strain(local, "curl")


def test_plots_never_import_pyplot():
    """Figures are drawn on the Agg canvas directly: a notebook's backend is left alone."""
    import subprocess
    import sys
    code = ("import sys; from dem_strain.plots import plot_rose; "
            "from dem_strain.scenes import random_periodic_network as r; "
            "plot_rose(r(40, seed=1)); print('matplotlib.pyplot' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "False"
