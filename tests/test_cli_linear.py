"""`collapse eigen` and `collapse region` from the command line: data on stdout, errors in one line, files."""

import csv
import io
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from collapsecli.core import linear_recursion as lr
from collapsecli.core.params import CollisionParams


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "collapsecli", *args], capture_output=True, text=True, timeout=300)


def test_eigen_json_single_point():
    out = run_cli("eigen", "--r", "0.1", "--eta", "0.05", "--theta", "84.8", "--I", "1.5", "--format", "json")
    assert out.returncode == 0, out.stderr
    (rec,) = json.loads(out.stdout)  # a list of one record per point, one point here
    assert rec["verdict"] == "collapse_possible" and rec["reason"] == "collapse possible"
    np.testing.assert_array_equal(np.array(rec["matrix"]), lr.recursion_matrix(CollisionParams(0.1, 0.05), 84.8))
    assert len(rec["eigenvalues"]) == 4 and all(e["counted"] for e in rec["eigenvalues"])
    lam = rec["lambda"]
    assert rec["t_ratio"] == pytest.approx(0.1 / lam**2) and rec["d_ratio"] == pytest.approx(0.1 / lam)
    assert len(rec["eigenvector"]) == 4
    assert "recursion matrix" in out.stderr  # the people's table goes to stderr


def test_eigen_range_prints_a_table_and_csv():
    out = run_cli("eigen", "--r", "0.1", "--eta", "0.05", "--theta", "0:120:5", "--format", "csv")
    assert out.returncode == 0, out.stderr
    rows = list(csv.DictReader(io.StringIO(out.stdout)))
    assert len(rows) == 25 and [float(r["theta_deg"]) for r in rows] == [5.0 * k for k in range(25)]
    assert {"lambda1_re", "lambda1_im", "lambda1_abs", "m11", "v1_re", "verdict"} <= set(rows[0])
    assert "linear theory (25 points)" in out.stderr


def test_eigen_nonrotating_drops_the_tangential_modes():
    out = run_cli("eigen", "--r", "0.05", "--eta", "1", "--theta", "0", "--format", "json", "-q")
    assert out.returncode == 0, out.stderr
    (rec,) = json.loads(out.stdout)  # a list of one record per point, one point here
    assert sum(not e["counted"] for e in rec["eigenvalues"]) == 2
    assert len(rec["k_plus_minus"]) == 2 and rec["collapse_possible"]
    assert "eta = 1" in rec["notes"]


def test_eigen_near_one_shows_perturbative_values_and_critical_angle():
    out = run_cli("eigen", "--r", "0.5", "--eta", "0.999", "--theta", "60", "--format", "json", "-q")
    (rec,) = json.loads(out.stdout)  # a list of one record per point, one point here
    plus, minus = lr.perturbative_eigenvalues(CollisionParams(0.5, 0.999), 60)
    assert rec["perturbative_lambda_plus"] == pytest.approx(plus)
    assert rec["perturbative_lambda_minus"] == pytest.approx(minus)
    assert rec["critical_angle_deg"] == pytest.approx(40.5, abs=0.05)
    out = run_cli("eigen", "--r", "0.5", "--eta", "0.999", "--theta", "60", "--I", "disk")
    assert "none (I <= 1)" in out.stderr


@pytest.mark.parametrize("args,option", [(("--theta", "200"), "--theta"), (("--r", "1.5"), "--r"),
                                         (("--I", "brick"), "--I"), (("--eta", "0:1:0"), "--eta")])
def test_eigen_bad_values_are_one_line_exit_2(args, option):
    out = run_cli("eigen", *args)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and option in out.stderr and "Traceback" not in out.stderr


def test_region_writes_csv_figure_and_metadata(tmp_path):
    out = run_cli("region", "--I", "1.5", "--eta", "-0.2:1:0.2", "--theta", "0:180:20", "--scan", "50",
                  "--out", str(tmp_path))
    assert out.returncode == 0, out.stderr
    with open(tmp_path / "region.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert set(rows[0]) == {"eta", "theta_deg", "interval", "r_lo", "r_hi", "lo_condition", "hi_condition",
                            "allowed"}
    points = {(float(r["eta"]), float(r["theta_deg"])) for r in rows}
    assert len(points) == 7 * 10  # every grid point appears (empty ones with interval -1)
    for r in rows:
        if r["interval"] != "-1":
            assert 0 <= float(r["r_lo"]) < float(r["r_hi"]) <= 1
        else:
            assert math.isnan(float(r["r_lo"])) and r["lo_condition"] == "none"
        assert (r["allowed"] == "true") == (float(r["theta_deg"]) <= 120)
    meta = json.loads((tmp_path / "metadata.json").read_text())
    assert meta["status"] == "completed" and meta["parameters"]["I"] == 1.5
    assert "fig3_region.png" in meta["files"] and (tmp_path / "fig3_region.png").stat().st_size > 10_000
    assert "collapse region" in out.stderr


def test_region_csv_on_stdout_and_named_body():
    out = run_cli("region", "--I", "disk", "--eta", "0.05", "--theta", "84.8", "--format", "csv", "-q")
    assert out.returncode == 0, out.stderr
    rows = list(csv.DictReader(io.StringIO(out.stdout)))
    assert len(rows) >= 1 and rows[0]["eta"] == "0.05"


@pytest.mark.parametrize("args,option", [(("--tol", "0"), "--tol"), (("--eta", "2"), "--eta"),
                                         (("--theta", "0:200:10"), "--theta"), (("--I", "-1"), "--I")])
def test_region_bad_values_are_one_line_exit_2(args, option):
    out = run_cli("region", *args)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and option in out.stderr and "Traceback" not in out.stderr
