"""Shipped protocols with in-situ analysis: micro = macro to round-off, dumps = in situ."""

from __future__ import annotations

import json
import math
import os
import shlex
import subprocess
from pathlib import Path

import numpy as np
import pytest

from dem_strain.cli import main
from dem_strain.protocols.study import composition_study
from dem_strain.protocols.verify import prepare_assembly, run_protocol

pytestmark = pytest.mark.lammps

N = 200


@pytest.fixture(scope="module")
def restart(tmp_path_factory):
    return prepare_assembly(tmp_path_factory.mktemp("prepared"), particles=N, seed=7)


@pytest.mark.parametrize("protocol", ["biaxial", "shear"])
def test_periodic_protocols_verify_at_round_off(restart, protocol):
    r = run_protocol(protocol, restart, strain=0.002, analyze_every=25)
    d = r.summary()
    assert d["n_increments"] >= 100
    assert d["max_increment_error"] <= 1e-10
    assert d["total_strain_error"] <= 1e-10
    assert d["stress_vs_lammps_virial"] <= 1e-10
    assert all(f.identity_residual < 1e-10 for f in r.frames)
    assert d["passed"] and r.as_dict()["verification"]["passed"]
    # the run did load the cell
    macro = np.array(r.as_dict()["verification"]["frames"][-1]["macro"])
    assert macro.shape == (2, 2) and np.abs(macro).max() > 1e-3


def test_composition_exact_vs_additive(restart):
    rows = composition_study(restart, intervals=(10, 100), strain=0.004)
    for row in rows:
        assert row["multiplicative_error"] <= 1e-10
        assert row["additive_error"] > 1e3 * row["multiplicative_error"]
    # first order: ten times the interval, about ten times the additive error
    ratio = rows[1]["additive_error"] / rows[0]["additive_error"]
    assert 5 < ratio < 20


def test_frictionless_runs_do_not_integrate_rotation(tmp_path):
    frictionless = prepare_assembly(tmp_path, particles=N, seed=7, mu=0.0)
    r = run_protocol("shear", frictionless, strain=0.0005, analyze_every=50, mu=0.0)
    assert r.physics["rotation_integrated"] is False
    assert r.passed()


def test_run_cli_dumps_match_in_situ_and_an_independent_strain(tmp_path, restart):
    out = tmp_path / "shear"
    assert main(["--quiet", "run", "shear", "--out", str(out), "--restart", str(restart),
                 "--strain", "0.002", "--analyze-every", "500", "--dump-every", "500"]) == 0
    record = json.loads((out / "results.json").read_text())
    for name in ("frames.csv", "increments.csv", "verification.csv"):
        assert (out / name).is_file()
    assert record["verification"]["passed"] and record["complete"]
    # analyse the dumps the run wrote: the same frames and increments as in situ, one schema
    assert main(["--quiet", "analyze", "--atoms", str(out / "atoms.dump"), "--contacts",
                 str(out / "contacts.dump"), "--json", str(tmp_path / "a.json"),
                 "--csv", str(tmp_path / "csv")]) == 0
    dumped = json.loads((tmp_path / "a.json").read_text())
    steps = [f["timestep"] for f in dumped["frames"]]
    assert len(steps) == 21 and steps[0] + 10000 == steps[-1]
    assert [f["timestep"] for f in record["frames"]] == steps
    assert len(record["increments"]) == len(dumped["increments"]) == 20
    for mine, theirs in zip(record["increments"], dumped["increments"]):
        assert (mine["from"], mine["to"]) == (theirs["from"], theirs["to"])
        a, b = np.array(mine["displacement_gradient"]), np.array(theirs["displacement_gradient"])
        assert np.abs(a - b).max() <= 1e-12 * max(np.abs(b).max(), 1e-300)
    for mine, theirs in zip(record["frames"], dumped["frames"]):
        a, b = np.array(mine["stress"]), np.array(theirs["stress"])
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
    for key in ("deformation_gradient", "boundary_deformation_gradient"):
        np.testing.assert_allclose(record["total"][key], dumped["total"][key], rtol=0,
                                   atol=1e-12)
    # one CSV naming: the run's frames.csv and increments.csv have analyze's columns
    import pandas as pd
    for name in ("frames.csv", "increments.csv"):
        assert list(pd.read_csv(out / name).columns) == \
            list(pd.read_csv(tmp_path / "csv" / name).columns)
    series = pd.read_csv(out / "verification.csv").set_index("timestep")
    micro_total = np.array(dumped["total"]["deformation_gradient"]) - np.eye(2)
    assert abs(micro_total[0, 1] - (series.loc[steps[-1]].micro_xy
                                    - _at(series, steps[0], "micro_xy"))) < 1e-12
    # an independent implementation, from the dump text alone
    theta = _independent_total_gradient(out / "atoms.dump", out / "contacts.dump")
    box = _boxes(out / "atoms.dump")
    F_box = box[-1] @ np.linalg.inv(box[0])
    np.testing.assert_allclose(theta, F_box, rtol=0, atol=1e-9)


def _at(series, step, col):
    return float(series.loc[step][col])


# --- an independent implementation of eq. (19), written from the paper, plain Python ---------

def _frames(path):
    lines = Path(path).read_text().splitlines()
    i, out = 0, []
    while i < len(lines):
        assert lines[i].startswith("ITEM: TIMESTEP")
        step = int(lines[i + 1])
        n = int(lines[i + 3])
        box_hdr = lines[i + 4].split()
        b = [list(map(float, lines[i + 5 + k].split())) for k in range(3)]
        cols = lines[i + 8].split()[2:]
        rows = [list(map(float, lines[i + 9 + k].split())) for k in range(n)]
        xy = b[0][2] if "xy" in box_hdr else 0.0
        xlo = b[0][0] - min(0.0, xy)
        xhi = b[0][1] - max(0.0, xy)
        H = np.array([[xhi - xlo, xy], [0.0, b[1][1] - b[1][0]]])
        out.append((step, H, cols, np.array(rows).reshape(n, len(cols))))
        i += 9 + n
    return out


def _boxes(path):
    return [H for _, H, _, _ in _frames(path)]


def _independent_total_gradient(atoms_path, contacts_path):
    atoms, contacts = _frames(atoms_path), _frames(contacts_path)
    F = np.eye(2)
    for (s0, H0, ca, A0), (s1, H1, _, A1), (_, _, cc, C0) in zip(atoms, atoms[1:], contacts):
        col = {c: k for k, c in enumerate(ca)}
        X0 = {int(r[col["id"]]): r[[col["x"], col["y"]]] + H0 @ r[[col["ix"], col["iy"]]]
              for r in A0}
        X1 = {int(r[col["id"]]): r[[col["x"], col["y"]]] + H1 @ r[[col["ix"], col["iy"]]]
              for r in A1}
        ccol = {c: k for k, c in enumerate(cc)}
        edges = {}
        for r in C0:
            p, q = int(r[ccol["id1"]]), int(r[ccol["id2"]])
            l = -r[[ccol["dx"], ccol["dy"]]]
            edges[(p, q)] = l
            edges[(q, p)] = -l
        # prune vertices with < 2 contacts, repeatedly
        while True:
            deg = {}
            for (p, _q) in edges:
                deg[p] = deg.get(p, 0) + 1
            leaves = {p for p, d in deg.items() if d < 2}
            if not leaves:
                break
            edges = {k: v for k, v in edges.items() if k[0] not in leaves and k[1] not in leaves}
        around = {}
        for (p, q), l in edges.items():
            around.setdefault(p, []).append((math.atan2(l[1], l[0]), q))
        for p in around:
            around[p].sort()
        face_of, faces = {}, []
        for start in edges:
            if start in face_of:
                continue
            pts, he = [np.zeros(2)], start
            members = []
            while he not in face_of:
                face_of[he] = len(faces)
                members.append(he)
                p, q = he
                pts.append(pts[-1] + edges[he])
                nb = around[q]
                k = [w for _, w in nb].index(p)
                he = (q, nb[k - 1][1])  # clockwise neighbour: face on the left
            poly = np.array(pts[:-1])
            x, y = poly[:, 0], poly[:, 1]
            xn, yn = np.roll(x, -1), np.roll(y, -1)
            cr = x * yn - xn * y
            area = cr.sum() / 2
            c = np.array([((x + xn) * cr).sum(), ((y + yn) * cr).sum()]) / (6 * area)
            faces.append({"centroid": c, "start": {m: pts[i] for i, m in enumerate(members)}})
        S = H0[0, 0] * H0[1, 1]
        theta = np.zeros((2, 2))
        for (p, q), l in edges.items():
            if p > q:
                continue
            left, right = faces[face_of[(p, q)]], faces[face_of[(q, p)]]
            v_left = left["centroid"] - left["start"][(p, q)]
            v_right = right["centroid"] - right["start"][(q, p)] + l
            g = v_right - v_left
            h = np.array([-g[1], g[0]])
            n = np.rint(np.linalg.solve(H0, l - (X0[q] - X0[p])))
            dl = (X1[q] - X1[p] + H1 @ n) - l
            theta += np.outer(dl, h) / S
        F = (np.eye(2) + theta) @ F
    return F


def test_walls_protocol_is_the_box_test_in_situ_and_from_its_dumps(restart, tmp_path, capsys):
    """The paper's box test between walls: micro = box to round-off per increment and in
    total (box kinematics); the wall slip reported apart; and `analyze` of the run's own
    walled dumps (wall columns, read back by the command it wrote) = the in-situ numbers."""
    out = tmp_path / "walls"
    assert main(["run", "biaxial-walls", "--out", str(out), "--restart", str(restart),
                 "--strain", "0.002", "--analyze-every", "100", "--dump-every", "100"]) == 0
    printed = capsys.readouterr().out
    record = json.loads((out / "results.json").read_text())
    d = record["verification"]
    assert d["n_increments"] >= 30
    assert d["max_increment_error"] <= 1e-10 and d["total_strain_error"] <= 1e-10
    assert d["internal_vs_boundary_form"] <= 1e-10
    assert d["stress_vs_lammps_virial"] <= 1e-10
    assert d["wall_slip"] > 1e-6       # the particles do slip along the walls: reported
    assert d["passed"] and d["wall_kinematics"] == "box"
    # the dumps carry the walls, and the command that reads them back is printed and written
    header = next(line for line in (out / "atoms.dump").open() if line.startswith("ITEM: ATOMS"))
    assert all(f"f_{fix}[{k}]" in header for fix in d["wall_fixes"].values()
               for k in range(1, 9))
    command = (out / "analyze.sh").read_text().splitlines()[-1].split("&& ", 1)[1]
    assert "--walls xlo=wall_xlo,xhi=wall_xhi,ylo=wall_ylo,yhi=wall_yhi" in command
    assert "--walls xlo=wall_xlo" in printed and str(out / "atoms.dump") in printed
    # the script runs as written, from any folder and with no dem-strain on PATH (the
    # interpreter is named by its absolute path); this checkout's package on PYTHONPATH
    program = shlex.split(command)[0]
    assert Path(program).is_absolute() and os.access(program, os.X_OK)
    import dem_strain
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(Path(dem_strain.__file__).parents[1])}
    ran = subprocess.run(["sh", str(out / "analyze.sh")], cwd=tmp_path, env=env,
                         capture_output=True, text=True)
    assert ran.returncode == 0, ran.stderr
    dumped = json.loads((out / "analysis.json").read_text())
    assert [f["timestep"] for f in dumped["frames"]] == [f["timestep"] for f in record["frames"]]
    for mine, theirs in zip(record["frames"], dumped["frames"]):
        assert mine["n_rattlers"] == theirs["n_rattlers"]
        for key in ("stress", "stress_boundary"):
            a, b = np.array(mine[key]), np.array(theirs[key])
            assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()
    assert len(record["increments"]) == len(dumped["increments"]) == d["n_increments"]
    for mine, theirs in zip(record["increments"], dumped["increments"]):
        for key in ("displacement_gradient", "box_displacement_gradient", "wall_slip"):
            a, b = np.array(mine[key]), np.array(theirs[key])
            assert np.abs(a - b).max() <= 1e-12 * max(np.abs(b).max(), 1e-300)
        # from the dumps alone: micro = the wall box, per increment
        theta, box = np.array(theirs["displacement_gradient"]), \
            np.array(theirs["box_displacement_gradient"])
        assert np.abs(theta - box).max() <= 1e-10 * np.abs(box).max()
    for key in ("deformation_gradient", "box_deformation_gradient"):
        np.testing.assert_allclose(record["total"][key], dumped["total"][key], rtol=0,
                                   atol=1e-12)
    F, F_box = (np.array(dumped["total"][k]) for k in ("deformation_gradient",
                                                          "box_deformation_gradient"))
    assert np.abs(F - F_box).max() <= 1e-10 * np.abs(F_box - np.eye(2)).max()


def test_interrupted_run_keeps_every_finished_frame(tmp_path, restart, monkeypatch):
    from dem_strain.protocols import verify
    original = verify.InSituAnalysis.__call__

    def interrupt_after_three(self, frame):
        if len(self.result.frames) == 3:
            raise KeyboardInterrupt
        original(self, frame)

    monkeypatch.setattr(verify.InSituAnalysis, "__call__", interrupt_after_three)
    out = tmp_path / "run"
    rc = main(["run", "shear", "--out", str(out), "--restart", str(restart),
               "--strain", "0.002", "--analyze-every", "100"])
    assert rc == 130
    record = json.loads((out / "results.json").read_text())
    assert record["complete"] is False and len(record["frames"]) == 3
    assert len(record["increments"]) == len(record["verification"]["increments"]) == 2
    for name in ("frames.csv", "verification.csv"):
        assert len((out / name).read_text().splitlines()) == 4  # header + 3 frames


def test_run_cli_worker_mode_gives_the_callback_mode_numbers(tmp_path, restart):
    # `dem-strain run --worker`: the analysis in a separate process, the same results.json
    # (every frame's numbers bit for bit; only the wall time differs)
    records = []
    for extra in ([], ["--worker"]):
        out = tmp_path / ("worker" if extra else "callback")
        assert main(["--quiet", "run", "shear", "--out", str(out), "--restart", str(restart),
                     "--strain", "0.001", "--analyze-every", "50"] + extra) == 0
        record = json.loads((out / "results.json").read_text())
        record["verification"].pop("wall_time_s")
        records.append(record)
    assert records[0]["increments"] and records[0] == records[1]
