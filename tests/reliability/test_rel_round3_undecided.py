"""Round three, class 3 (issue 26): trials the tool could not decide are not non-collapses.

A trial that ends ``precision_lost`` (``--gap`` at the float64 floor) or at ``--max-collisions`` says nothing about
collapse. p's 95 % interval spans them counted as non-collapses (low end) and as collapses (high end);
``probability.csv`` counts them (``undecided_trials``); stderr warns, and warns before the run when ``--gap`` is
below what float64 resolves (the validity table: 1e-13).
"""

from __future__ import annotations

import pytest

from collapsecli import io
from collapsecli.core.monte_carlo.results import spanning_interval
from collapsecli.core.stats import wilson_interval

BASE = ["probability", "--r", "0.1", "--eta", "0.05", "--workers", "1", "--seed", "4"]


@pytest.mark.parametrize("case, options", [("capped", ["--trials", "2000", "--max-collisions", "6", "--no-verify"]),
                                           ("float64 floor", ["--trials", "20000", "--gap", "1e-14"])])
def test_undecided_trials_widen_the_interval(case, options, cli, tmp_path):
    out = tmp_path / "out"
    code, _, err = cli([*BASE, *options, "-q", "--out", str(out)])
    assert code == 0, err
    row = {k: v[0] for k, v in io.read_csv(out / "probability.csv").items()}
    undecided = int(row["precision_lost"] + row["max_collisions"])
    assert undecided > 0 and int(row["undecided_trials"]) == undecided, row
    n, k = int(row["trials"]), int(row["collapses"])
    assert row["p_low"] == wilson_interval(k, n)[0]
    assert row["p_high"] == wilson_interval(k + undecided, n)[1] > wilson_interval(k, n)[1]
    if "--no-verify" not in options:
        assert row["p_verified_high"] >= wilson_interval(int(row["real"]) + undecided, n)[1] * (1 - 1e-12)
    warnings = [line for line in err.splitlines() if line.startswith("warning:")]
    assert any("undecided" in w and f"{undecided:,}" in w for w in warnings), err
    if "--gap" in options:
        assert any("1e-13" in w and "--gap" in w for w in warnings), err


def test_a_run_without_undecided_trials_keeps_its_interval(cli, tmp_path):
    out = tmp_path / "out"
    code, _, err = cli([*BASE, "--trials", "2000", "--no-verify", "-q", "--out", str(out)])
    assert code == 0 and "warning" not in err, err
    row = {k: v[0] for k, v in io.read_csv(out / "probability.csv").items()}
    assert row["undecided_trials"] == 0
    assert (row["p_low"], row["p_high"]) == wilson_interval(int(row["collapses"]), int(row["trials"]))


@pytest.mark.parametrize("k, u, n", [(0, 0, 100), (0, 5, 100), (3, 2, 10), (7, 3, 10), (10, 0, 10)])
def test_the_spanning_interval_holds_both_readings(k, u, n):
    low, high = spanning_interval(k, u, n)
    assert low == wilson_interval(k, n)[0] and high == wilson_interval(k + u, n)[1]
    assert low <= k / n <= (k + u) / n <= high
