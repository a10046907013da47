"""3D ensembles (``collapse many-body --dim 3 --seeds K``, collapsecli.core.many_body3d.ensemble): the files and
columns of the 2D ensemble, common random numbers across r, each member equal to its own single run (its replay
command, the reference), ``collapse critical-r`` on a 3D folder (the size series borrowing its base series' points,
the figure in spheres), and the one-line errors. Small boxes and short runs: N = 64, a few tens of collisions per
sphere."""

from __future__ import annotations

import csv
import json
import shlex

import numpy as np
import pytest

from collapsecli import io
from collapsecli.cli.app import main
from collapsecli.core.many_body import critical
from collapsecli.core.many_body.ensemble import EnsembleResult

pytestmark = pytest.mark.jit  # runs the compiled 3D engine in the test process (serial back-end, --workers 1)

SMALL = ["many-body", "--dim", "3", "--n", "64", "--eta", "1", "--max-cpp", "30", "--workers", "1"]


def _run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    captured = capsys.readouterr()
    return exc.value.code, captured.out, captured.err


def _ensemble_columns() -> list:
    """The 2D ensemble.csv header, from the 2D result type itself."""
    empty = np.zeros(0, dtype=np.int64)
    return list(EnsembleResult("completed", "", np.zeros(0), empty, empty, np.zeros(0), np.zeros(0), np.zeros(0),
                               np.zeros(0), []).columns())


def test_ensemble_files_columns_and_members_equal_their_single_runs(tmp_path, capsys):
    out = tmp_path / "ens"
    code, stdout, err = _run(SMALL + ["--r", "0.3,0.9", "--seeds", "2", "--out", str(out), "--format", "csv"],
                             capsys)
    assert code == 0, err
    for name in ("ensemble.csv", "ensemble_runs.csv", "ensemble.png", "metadata.json"):
        assert (out / name).is_file(), name
    for name in ("state.csv", "energy.csv", "fig6.png"):  # a single run's files are not an ensemble's
        assert not (out / name).exists(), name
    with open(out / "ensemble.csv", newline="") as handle:
        table = list(csv.DictReader(handle))
    assert list(table[0]) == _ensemble_columns()
    assert [float(row["r"]) for row in table] == [0.3, 0.9] and {row["outcome"] for row in table} == {"verified"}
    with open(out / "ensemble_runs.csv", newline="") as handle:
        members = list(csv.DictReader(handle))
    assert len(members) == 4 and {m["dim"] for m in members} == {"3"}
    for row in table:  # the tally: decided = collapsed + capped, fraction = collapsed / decided
        mine = [m for m in members if float(m["r"]) == float(row["r"])]
        decided = [m for m in mine if m["verdict"] != "undecided"]
        assert int(row["runs"]) == len(decided)
        assert int(row["collapsed"]) == sum(m["verdict"] == "verified collapse" for m in decided)
        assert int(row["capped"]) == sum(m["status"] == "max_collisions" for m in decided)
    by_r = {r: sorted(m["seed"] for m in members if float(m["r"]) == r) for r in (0.3, 0.9)}
    assert by_r[0.3] == by_r[0.9] and len(set(by_r[0.3])) == 2  # common random numbers, distinct members
    metadata = json.loads((out / "metadata.json").read_text())
    assert metadata.get("dim") == 3 or metadata.get("parameters", {}).get("dim") == 3
    # the reference: each member is the single run of its replay command (same verdict, same collisions)
    for member in members[:2]:
        argv = shlex.split(member["replay"])[1:] + ["--format", "json"]
        code, stdout, err = _run(argv, capsys)
        assert code == 0, err
        single = json.loads(stdout)
        assert single["verdict"] == member["verdict"] and single["collisions"] == int(member["collisions"])
        assert single["status"] == member["status"]


def test_critical_r_reads_a_3d_folder(tmp_path, capsys):
    """Two smooth points and a size_smooth point at N = 128 that borrows the smooth series' N = 64 point at its r."""
    root = tmp_path / "cr3d"
    for series, n, r in (("smooth", 64, "0.300"), ("smooth", 64, "0.900"), ("size_smooth", 128, "0.300")):
        code, _, err = _run(["many-body", "--dim", "3", "--n", str(n), "--eta", "1", "--max-cpp", "20",
                             "--workers", "1", "--r", r, "--seeds", "2", "--quiet",
                             "--out", str(root / series / f"n{n}_r{r}")], capsys)
        assert code == 0, err
    code, stdout, err = _run(["critical-r", str(root), "--format", "json"], capsys)
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["dim"] == 3 and summary["points"] == 4  # smooth 0.3, 0.9; size_smooth at 64 (borrowed), 128
    table = io.read_csv(root / "critical_r.csv")
    size = sorted(int(n) for s, n in zip(table["series"], table["n"]) if s == "size_smooth")
    assert size == [64, 128]
    assert (root / "critical_r.png").is_file()


def test_critical_r_labels_spheres():
    rows = [{"series": "smooth", "n": 1000, "r": r, "status": "max_collisions", "verdict": "no collapse",
             "passed_over_triggers": 0, "wall_time": 1.0, "verify_wall_time": 0.0} for r in (0.3, 0.4)]
    result = critical.critical_r(rows, dim=3)
    assert result.dim == 3 and result.summary()["dim"] == 3
    from collapsecli.plot.critical_r import critical_r_figure

    fig = critical_r_figure(result)
    assert "spheres" in fig.axes[0].get_legend_handles_labels()[1][0]


def test_critical_r_refuses_a_folder_of_2d_and_3d_ensembles(tmp_path, capsys):
    for series, dim in (("a", None), ("b", 3)):
        folder = tmp_path / series / "n64_r0.500"
        folder.mkdir(parents=True)
        row = {"r": 0.5, "status": "max_collisions", "verdict": "no collapse", "passed_over_triggers": 0,
               "wall_time": 1.0, "verify_wall_time": 0.0, **({} if dim is None else {"dim": dim})}
        with open(folder / "ensemble_runs.csv", "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(row))
            writer.writeheader()
            writer.writerow(row)
    code, _, err = _run(["critical-r", str(tmp_path)], capsys)
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("collapse: error:") and "dimension" in lines[0]


@pytest.mark.parametrize("extra, needle", [
    (["--seeds", "0"], "--seeds"), (["--seeds", "2", "--r", "1.5"], "--r"),
    (["--seeds", "2", "--eta", "2"], "--eta"), (["--seeds", "2", "--nu", "0.35"], "--nu"),
    (["--seeds", "2", "--workers", "0"], "--workers"), (["--seeds", "2", "--resume"], "--resume"),
    (["--seeds", "2", "--snapshots", "1"], "--snapshots"), (["--workers", "2"], "--workers"),
])
def test_ensemble_refusals_are_one_line_errors(tmp_path, capsys, extra, needle):
    out = tmp_path / "bad"
    code, _, err = _run(["many-body", "--dim", "3", "--n", "64", "--max-cpp", "5"] + extra + ["--out", str(out)],
                        capsys)
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("collapse: error:") and needle in lines[0], err
    assert not out.exists()  # a refused command changes nothing in --out
