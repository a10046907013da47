"""Round three, class 13 (issue 26): counts and words after a resume, a short run or a sampled verification.

- ``collisions_per_second`` of a resumed run counts the collisions of the resumed segment over its wall time;
- snapshots asked for past the point where the run ended are reported (a warning and the message);
- ``--verify-max`` does not print "Every candidate verified".
"""

from __future__ import annotations

import math

from collapsecli import io

MANY_BODY = ["many-body", "--n", "64", "--no-verify", "-q"]


def test_a_resumed_run_counts_its_own_collisions_per_second(cli, tmp_path):
    out = tmp_path / "out"
    code, _, err = cli([*MANY_BODY, "--max-collisions", "3000", "--max-cpp", "1000", "--out", str(out)])
    assert code == 0, err
    code, _, err = cli(["many-body", "--no-verify", "-q", "--resume", "--max-collisions", "9000", "--max-cpp", "1000",
                        "--out", str(out)])
    assert code == 0, err
    summary = io.read_json(out / "summary.json")
    assert summary["collisions"] == 9000
    segment = summary["collisions_per_second"] * summary["wall_time_s"]
    assert math.isclose(segment, 6000, rel_tol=1e-9), segment  # the resumed 6000, not all 9000


def test_snapshots_the_run_did_not_reach_are_reported(cli, tmp_path):
    code, _, err = cli(["many-body", "--n", "64", "--no-verify", "--max-cpp", "1000", "--max-wall", "0.05",
                        "--snapshots", "1000", "--out", str(tmp_path / "out")])
    assert code == 0, err
    warnings = [line for line in err.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "--snapshots 1000" in warnings[0] and "not taken" in warnings[0], err
    assert "snapshot(s) asked for were not reached" in io.read_json(tmp_path / "out" / "metadata.json")["message"]


def test_a_sampled_verification_says_so(cli):
    code, _, err = cli(["probability", "--trials", "4000", "--chunk-size", "2000", "--verify-max", "1",
                        "--workers", "1"])
    assert code == 0, err
    text = " ".join(err.split())
    assert "Every candidate verified" not in text
    assert "The first 1 candidates of each chunk" in text
