"""The CLI: `dem-strain analyze` end to end, on synthetic dumps and on an unseen LAMMPS scene."""

from __future__ import annotations

import json

import numpy as np
import pytest
from dem_strain.scenes import deformed
from conftest import with_zero_images
from lammps_scene import COLUMNS, make_scene, read_virial

from dem_strain.cli import main
from dem_strain.scenes import periodic_delaunay, random_periodic_network
from dem_strain.writers import write_dump_custom, write_dump_local
from dataclasses import replace


def _synthetic_dumps(tmp_path, frames=4):
    s0 = with_zero_images(random_periodic_network(80, seed=1))
    snaps = [s0]
    for k in range(frames - 1):
        nxt = deformed(snaps[-1], [[0.01, 0.02], [0.0, -0.01]], 0.05, seed=k,
                              timestep=100 * (k + 1), contacts=False)
        snaps.append(replace(nxt, contacts=periodic_delaunay(nxt.positions, nxt.cell),
                             _cache={}).validated())
    write_dump_custom(tmp_path / "atoms.dump", snaps)
    write_dump_local(tmp_path / "contacts.dump.gz", snaps)
    return snaps


def test_analyze_writes_the_documented_json(tmp_path, capsys):
    snaps = _synthetic_dumps(tmp_path)
    out = tmp_path / "r.json"
    rc = main(["analyze", "--atoms", str(tmp_path / "atoms.dump"),
               "--contacts", str(tmp_path / "contacts.dump.gz"), "--json", str(out)])
    assert rc == 0
    data = json.loads(out.read_text())
    assert [f["timestep"] for f in data["frames"]] == [0, 100, 200, 300]
    for key in ("area", "n_particles", "n_contacts", "n_rattlers", "coordination", "stress",
                "stress_boundary"):
        assert key in data["frames"][0]
    inc = data["increments"][0]
    assert (inc["from"], inc["to"]) == (0, 100)
    F_cell = snaps[-1].cell.matrix @ np.linalg.inv(snaps[0].cell.matrix)
    np.testing.assert_allclose(data["total"]["deformation_gradient"], F_cell, atol=1e-12)
    assert all(i["identity_residual"] < 1e-12 for i in data["increments"])
    assert "stress" in capsys.readouterr().out


def test_bad_input_exits_nonzero_with_one_line_and_no_output(tmp_path, capsys):
    _synthetic_dumps(tmp_path, frames=2)
    out = tmp_path / "r.json"
    rc = main(["analyze", "--atoms", str(tmp_path / "atoms.dump"),
               "--contacts", str(tmp_path / "missing.dump"), "--json", str(out)])
    assert rc != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.dump" in err[0]
    assert not out.exists()


@pytest.mark.parametrize("command, table", [("analyze", "frames.csv"),
                                            ("compare", "methods.csv")])
@pytest.mark.parametrize("json_name, says", [("same.json", "--json is the --csv folder:"),
                                             ("same.json/{table}",
                                              "--json is the --csv folder's {table}:")])
def test_json_and_csv_on_the_same_path_are_refused_before_any_output(tmp_path, capsys,
                                                                     command, table,
                                                                     json_name, says):
    json_name, says = json_name.format(table=table), says.format(table=table)
    _synthetic_dumps(tmp_path, frames=2)
    out = tmp_path / "out"
    out.mkdir()
    rc = main([command, "--atoms", str(tmp_path / "atoms.dump"),
               "--contacts", str(tmp_path / "contacts.dump.gz"),
               "--json", str(out / json_name), "--csv", str(out / "same.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith(f"dem-strain: error: {out / json_name}: {says}"), err
    assert "name the same path" in err[0]
    assert list(out.iterdir()) == []


@pytest.mark.parametrize("command, csv_name", [("analyze", "frames.csv"),
                                               ("compare", "methods.csv")])
def test_a_csv_that_cannot_be_written_is_refused_before_the_json_is(tmp_path, capsys,
                                                                     command, csv_name):
    _synthetic_dumps(tmp_path, frames=2)
    out = tmp_path / "out"
    (out / "tables" / csv_name).mkdir(parents=True)  # a folder where the command's CSV goes
    rc = main([command, "--atoms", str(tmp_path / "atoms.dump"),
               "--contacts", str(tmp_path / "contacts.dump.gz"),
               "--json", str(out / "o.json"), "--csv", str(out / "tables")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and csv_name in err[0], err
    assert not (out / "o.json").exists()  # no JSON of a run whose tables failed
    assert [p.name for p in (out / "tables").iterdir()] == [csv_name]


def _untimed(record):
    """``record`` without its timings (they differ from run to run)."""
    if isinstance(record, dict):
        return {k: _untimed(v) for k, v in record.items()
                if "seconds" not in k and k != "wall_time_s"}
    if isinstance(record, list):
        return [_untimed(v) for v in record]
    return record


@pytest.mark.parametrize("command", ["analyze", "compare"])
def test_json_dash_is_standard_output_holding_the_json_alone(tmp_path, capsys, command,
                                                             monkeypatch):
    monkeypatch.chdir(tmp_path)
    _synthetic_dumps(tmp_path, frames=3)
    inputs = ["--atoms", "atoms.dump", "--contacts", "contacts.dump.gz"]
    assert main([command, *inputs, "--json", "file.json"]) == 0
    capsys.readouterr()
    assert main([command, *inputs, "--json", "-"]) == 0
    captured = capsys.readouterr()
    record, on_file = json.loads(captured.out), json.loads((tmp_path / "file.json").read_text())
    assert _untimed(record) == _untimed(on_file) and len(_untimed(record)) > 2
    assert "increment(s)" in captured.err          # the summary, out of the JSON's way
    assert "wrote -" not in captured.err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["atoms.dump", "contacts.dump.gz",
                                                          "file.json"]   # no file named '-'
    # a refused run writes nothing to standard output
    assert main([command, "--atoms", "atoms.dump", "--contacts", "missing.dump",
                 "--json", "-"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "missing.dump" in captured.err


def test_json_dash_is_refused_where_the_json_goes_to_a_file_only(tmp_path, capsys):
    data = tmp_path / "packing.data"
    data.write_text("")
    assert main(["moduli", "--data", str(data), "--kn", "1", "--kt", "1", "--json", "-"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "--json -: moduli writes its JSON to a file only" in captured.err
    assert not (tmp_path / "-").exists()


def test_unknown_column_in_map_is_refused(tmp_path, capsys):
    _synthetic_dumps(tmp_path, frames=2)
    rc = main(["analyze", "--atoms", str(tmp_path / "atoms.dump"),
               "--contacts", str(tmp_path / "contacts.dump.gz"),
               "--columns", "id1=id1,id2=id2,fx=fnx+ftx,fy=fy", "--json", str(tmp_path / "o.json")])
    assert rc != 0
    assert "fnx" in capsys.readouterr().err


@pytest.mark.lammps
def test_unseen_lammps_scene_stress_is_virial_and_strain_is_the_cell(tmp_path):
    """Periodic triclinic, frictional, rotating, bidisperse, deforming; LAMMPS's own dumps
    with split force columns, analysed through the CLI and compared with LAMMPS."""
    scene = make_scene(tmp_path / "scene")
    out = tmp_path / "analysis.json"
    assert main(["analyze", "--atoms", str(scene / "atoms.dump"),
                 "--contacts", str(scene / "contacts.dump"), "--columns", COLUMNS,
                 "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    virial = read_virial(scene / "virial.txt")
    assert len(data["frames"]) == 7
    compared = 0
    for f in data["frames"]:
        pxx, pyy, pxy = virial[f["timestep"]]
        s = np.array(f["stress"])
        scale = max(abs(pxx), abs(pyy))
        # LAMMPS pressure is compression positive; its pxy is the one-sided sum dx * f_y
        assert abs(s[0, 0] + pxx) <= 1e-10 * scale
        assert abs(s[1, 1] + pyy) <= 1e-10 * scale
        assert abs(s[1, 0] + pxy) <= 1e-10 * scale
        compared += 1
        assert f["identity_residual"] < 1e-10
        assert np.trace(f["fabric"]) == pytest.approx(1.0, abs=1e-14)
        assert f["anisotropy"]["f0"] > 0 and 0 <= f["anisotropy"]["a"] < 1
        np.testing.assert_allclose(f["stress_internal_minus_boundary"],
                                   s - np.array(f["stress_boundary"]), atol=1e-12 * scale)
    assert compared == 7
    cells = _cells_from_dump(scene / "atoms.dump")
    for inc, (a, b) in zip(data["increments"], zip(cells[:-1], cells[1:])):
        expected = b @ np.linalg.inv(a) - np.eye(2)
        theta = np.array(inc["displacement_gradient"])
        assert np.abs(theta - expected).max() <= 1e-10 * max(np.abs(expected).max(), 1e-3)
    F = np.array(data["total"]["deformation_gradient"])
    np.testing.assert_allclose(F, cells[-1] @ np.linalg.inv(cells[0]), rtol=0, atol=1e-12)
    assert F[0, 1] > 0.005 and F[1, 1] < 0.9995  # it did deform


def _cells_from_dump(path):
    from dem_strain.readers import read_dump_custom
    return [frame.cell.matrix for frame in read_dump_custom(path)]


@pytest.mark.lammps
def test_lammps_fact_dump_local_forces_miss_the_virial_with_damping(tmp_path):
    """LAMMPS fact: dump local re-evaluates pair/local after the final velocity update, so
    with velocity-dependent damping its forces are not the ones the virial summed. (Our
    runner extracts in post_force, where they are.)"""
    scene = make_scene(tmp_path / "damped", steps=200, damp=0.5)
    out = tmp_path / "a.json"
    assert main(["--quiet", "analyze", "--atoms", str(scene / "atoms.dump"), "--contacts",
                 str(scene / "contacts.dump"), "--columns", COLUMNS, "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    virial = read_virial(scene / "virial.txt")
    f = data["frames"][-1]
    pxx = virial[f["timestep"]][0]
    assert abs(f["stress"][0][0] + pxx) > 1e-8 * abs(pxx)


def test_csv_text_writes_negative_zero_as_zero_and_keeps_every_digit():
    import pandas as pd
    from dem_strain.reports import csv_text
    table = pd.DataFrame({"from": [0, 1], "t_xy": [-0.0, 0.1 + 0.2], "kind": ["a", "b"],
                          "t_yx": [-1e-300, -0.0]})
    text = csv_text(table)
    assert text.splitlines() == ["from,t_xy,kind,t_yx", "0,0,a,-1e-300",
                                 "1,0.30000000000000004,b,0"]
    assert np.signbit(table["t_xy"][0])  # the caller's table is left as it was

