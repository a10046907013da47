"""`collapse eigen --dim 3` and `collapse region --dim 3` from the command line: both blocks, the new columns, the
default q, bad input in one line, and that the 3D region is the 2D one at I = q."""

import csv
import io
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from collapsecli.core import linear_recursion_3d as l3
from collapsecli.core.params import CollisionParams


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "collapsecli", *args], capture_output=True, text=True, timeout=300)


def test_eigen_3d_json_both_blocks():
    """The complex example of issue 24 (q = sphere by default): in-plane verdict, out-of-plane pair, dominance."""
    out = run_cli("eigen", "--dim", "3", "--r", "0.02", "--eta", "-0.15", "--theta", "50.39", "--format", "json")
    assert out.returncode == 0, out.stderr
    (rec,) = json.loads(out.stdout)
    assert rec["dim"] == 3 and rec["I"] == 0.4  # --I defaults to the uniform sphere in 3D
    assert rec["verdict"] == "collapse_possible"
    a = l3.analyse_3d(CollisionParams(0.02, -0.15, 0.4), 50.39)
    lam = rec["lambda_out_of_plane"]
    assert complex(lam["re"], lam["im"]) == a.lambda_out_of_plane and not lam["real"] and lam["im"] > 0
    assert lam["abs"] == pytest.approx(math.sqrt(0.15), rel=1e-14)  # a complex pair has modulus sqrt(-eta)
    assert rec["out_of_plane_dominant"] is True
    assert len(rec["out_of_plane_eigenvalues"]) == 2
    assert rec["out_of_plane_matrix"][0][1] == 1.0 and rec["out_of_plane_matrix"][1] == [-0.15, 0.0]
    assert "out-of-plane block" in out.stderr and "in-plane block" in out.stderr
    assert "out-of-plane pair dominates |u|" in out.stderr


def test_eigen_3d_csv_columns_and_the_2d_columns_kept():
    out3 = run_cli("eigen", "--dim", "3", "--r", "0.1", "--eta", "0.3,-0.15", "--theta", "39.5", "--format", "csv")
    out2 = run_cli("eigen", "--r", "0.1", "--eta", "0.3,-0.15", "--theta", "39.5", "--I", "sphere", "--format", "csv")
    assert out3.returncode == 0 and out2.returncode == 0, out3.stderr + out2.stderr
    rows3 = list(csv.DictReader(io.StringIO(out3.stdout)))
    rows2 = list(csv.DictReader(io.StringIO(out2.stdout)))
    new = ["dim", "out_of_plane_a", "lambda_out_of_plane_re", "lambda_out_of_plane_im", "lambda_out_of_plane_abs",
           "out_of_plane_dominant"]
    assert list(rows3[0]) == list(rows2[0]) + new  # today's columns first, unchanged in order
    for r3, r2 in zip(rows3, rows2):  # the in-plane block is the 2D matrix at I = q: same numbers
        assert {k: v for k, v in r3.items() if k not in new and k != "notes"} == \
            {k: v for k, v in r2.items() if k != "notes"}
    assert float(rows3[0]["lambda_out_of_plane_abs"]) == pytest.approx(0.59614, abs=5e-6)
    assert float(rows3[0]["lambda_out_of_plane_im"]) == 0.0 and rows3[0]["out_of_plane_dominant"] == "false"
    assert float(rows3[1]["lambda_out_of_plane_im"]) > 0.0
    assert "W>" in out3.stderr and "3D spheres" in out3.stderr


def test_eigen_2d_is_the_default_and_says_nothing_of_3d():
    out = run_cli("eigen", "--r", "0.1", "--eta", "0.05", "--theta", "84.8", "--format", "json", "-q")
    (rec,) = json.loads(out.stdout)
    assert rec["I"] == 1.5 and "dim" not in rec and "lambda_out_of_plane" not in rec


@pytest.mark.parametrize("command", ["eigen", "region"])
@pytest.mark.parametrize("value", ["4", "1", "3.0", "three"])
def test_bad_dim_is_one_line_exit_2(command, value, tmp_path):
    out = run_cli(command, "--dim", value, "--out", str(tmp_path / "x")) if command == "region" else \
        run_cli(command, "--dim", value)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "--dim" in out.stderr and "2 or 3" in out.stderr
    assert "Traceback" not in out.stderr
    assert not (tmp_path / "x").exists()


def test_help_states_the_per_dim_default_of_I():
    for command in ("eigen", "region"):
        out = run_cli(command, "--help")
        text = " ".join(out.stdout.split())
        assert "--dim" in text and "sphere (0.4) with --dim 3" in text.replace("│ ", "")


def _rows(path):
    with open(path) as handle:
        return list(csv.DictReader(handle))


def test_region_3d_is_the_2d_region_at_I_q_with_the_dominance_columns(tmp_path):
    grid = ("--eta", "-0.3:0.3:0.05", "--theta", "0:120:10", "--scan", "50")
    out3 = run_cli("region", "--dim", "3", *grid, "--out", str(tmp_path / "d3"))
    out2 = run_cli("region", "--I", "0.4", *grid, "--out", str(tmp_path / "d2"))
    assert out3.returncode == 0 and out2.returncode == 0, out3.stderr + out2.stderr
    rows3, rows2 = _rows(tmp_path / "d3" / "region.csv"), _rows(tmp_path / "d2" / "region.csv")
    extra = ["out_of_plane_abs", "out_of_plane_dominant", "out_of_plane_dominant_length"]
    assert list(rows3[0]) == list(rows2[0])[:-1] + extra + ["allowed"]
    assert [{k: v for k, v in r.items() if k not in extra} for r in rows3] == rows2  # the same region
    dominated = [r for r in rows3 if r["out_of_plane_dominant"] == "true"]
    assert dominated, "the grid crosses eta in [-0.23, -0.09], where the complex pair dominates at small r"
    samples = 200
    for r in dominated:  # against the per-point analysis on a midpoint grid of the interval (one sample per crossing)
        eta, theta, r_lo, r_hi = (float(r[k]) for k in ("eta", "theta_deg", "r_lo", "r_hi"))
        length = float(r["out_of_plane_dominant_length"])
        points = [l3.analyse_3d(CollisionParams(r_lo + (r_hi - r_lo) * (k + 0.5) / samples, eta, 0.4), theta)
                  for k in range(samples)]
        sampled = (r_hi - r_lo) * sum(a.out_of_plane_dominant for a in points) / samples
        assert 0.0 < length <= r_hi - r_lo
        assert abs(length - sampled) <= 2 * (r_hi - r_lo) / samples
        assert float(r["out_of_plane_abs"]) == pytest.approx(abs(points[0].lambda_out_of_plane), rel=1e-15)
    for r in rows3:
        if r["interval"] == "-1":
            assert r["out_of_plane_dominant"] == "false" and math.isnan(float(r["out_of_plane_dominant_length"]))
    meta = json.loads((tmp_path / "d3" / "metadata.json").read_text())
    assert meta["parameters"]["dim"] == 3 and "I = q = 0.4" in meta["parameters"]["model"]
    summary = meta["summary"]
    assert 0.0 < summary["out_of_plane_dominant_fraction"] < 0.05
    assert summary["out_of_plane_dominant_points"] == len({(r["eta"], r["theta_deg"]) for r in dominated})
    assert "theta <= 120" in summary["out_of_plane_dominant_fraction_measure"]
    assert "in-plane collapse region" in out3.stderr and "out-of-plane pair dominates |u|" in out3.stderr
    assert (tmp_path / "d3" / "fig3_region.png").stat().st_size > 10_000
    meta2 = json.loads((tmp_path / "d2" / "metadata.json").read_text())
    assert "dim" not in meta2["parameters"] and "out_of_plane_dominant_fraction" not in meta2["summary"]


def test_region_3d_json_on_stdout():
    out = run_cli("region", "--dim", "3", "--I", "1.5", "--eta", "0.5", "--theta", "30:60:10", "--scan", "40",
                  "--format", "json", "-q")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    rows = data if isinstance(data, list) else [dict(zip(data, v)) for v in zip(*data.values())]
    assert {"out_of_plane_abs", "out_of_plane_dominant", "out_of_plane_dominant_length"} <= set(rows[0])
    # q = 1.5, eta = 0.5, theta = 40..60: the real out-of-plane root dominates for part of the interval
    assert any(r["out_of_plane_dominant"] for r in rows)
    lengths = np.array([r["out_of_plane_dominant_length"] for r in rows if r["interval"] >= 0], dtype=float)
    assert lengths.size and np.all(lengths >= 0)
