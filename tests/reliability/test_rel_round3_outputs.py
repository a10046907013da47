"""Round three, classes 15 and 7 (issue 26): byte-identical outputs; the library validates like the CLI.

Class 15: verification.csv is sorted by (point, trial), whatever order the chunks finished in; a ``--scene FILE``
run records the initial condition itself; ensemble_runs.csv gives each member's seed and a command that replays
it alone. Class 7: the library refuses what the CLI refuses, with the named errors of ``core/errors.py``.
Class 16: one atomic write in the project (``collapsecli._files``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from collapsecli import io
from collapsecli.core import linear_recursion as lr
from collapsecli.core import many_body as mb
from collapsecli.core import monte_carlo as mc
from collapsecli.core.errors import ParameterError
from collapsecli.core.params import CollisionParams


def test_verification_rows_do_not_depend_on_the_order_chunks_finished():
    run = mc.ProbabilityRun.grid([0.1], [0.05], 1.5, trials=4000, chunk_size=1000, seed=3)
    result = mc.estimate_probabilities(run)
    point = result.points[0]
    assert len(point.verifications) >= 2
    shuffled = dataclasses.replace(point, verifications=tuple(reversed(point.verifications)))
    from collapsecli.core.monte_carlo.results import verification_columns

    assert verification_columns([shuffled]) == verification_columns([point])
    trials = list(verification_columns([shuffled])["trial"])
    assert trials == sorted(trials)


def test_a_scene_file_run_records_its_initial_condition(cli, tmp_path):
    scene = tmp_path / "scene.csv"
    scene.write_text("x,y,vx,vy,omega\n0,0,0,0,0.1\n3,0,-1,0,0\n-3,0,1,0,-0.2\n")
    code, _, err = cli(["three-body", "--scene", str(scene), "-q", "--out", str(tmp_path / "out")])
    assert code == 0, err
    scene.unlink()  # the file is gone: the metadata alone must say what ran
    recorded = io.read_json(tmp_path / "out" / "metadata.json")["parameters"]["scene"]["initial_condition"]
    assert recorded == {"x": [[0.0, 0.0], [3.0, 0.0], [-3.0, 0.0]], "v": [[0.0, 0.0], [-1.0, 0.0], [1.0, 0.0]],
                        "omega": [0.1, 0.0, -0.2]}
    again = tmp_path / "again.json"
    again.write_text(json.dumps(recorded))  # and it is a scene file itself
    code, _, err = cli(["three-body", "--scene", str(again), "-q", "--out", str(tmp_path / "out2")])
    assert code == 0, err
    assert (tmp_path / "out" / "sequence.csv").read_bytes() == (tmp_path / "out2" / "sequence.csv").read_bytes()


def test_an_ensemble_member_replays_alone(cli, tmp_path, capsys):
    out = tmp_path / "ens"
    code, _, err = cli(["many-body", "--n", "64", "--r", "0.5,0.7", "--seeds", "2", "--max-cpp", "20", "--no-verify",
                        "--workers", "1", "-q", "--out", str(out)])
    assert code == 0, err
    runs = io.read_csv(out / "ensemble_runs.csv")
    assert {"seed", "replay"} <= set(runs)
    import csv

    with open(out / "ensemble_runs.csv", newline="") as handle:
        seeds = [row["seed"] for row in csv.DictReader(handle)]  # as text: a 63-bit seed does not fit a float
    k = 3
    argv = shlex.split(runs["replay"][k])[1:]
    assert argv[0] == "many-body" and argv[argv.index("--seed") + 1] == seeds[k]
    code, stdout, err = cli([*argv, "-q", "--format", "json"])
    assert code == 0, err
    alone = json.loads(stdout)
    assert alone["status"] == runs["status"][k]
    assert alone["collisions_per_particle"] == runs["collisions_per_particle"][k]


# -- class 7: the library validates like the CLI -------------------------------------------------------------
BAD_CALLS = {
    "fractional disk count": (lambda: mb.initial_state(64.5, 0.22), "n"),
    "disk count as a flag": (lambda: mb.initial_state(True, 0.22), "n"),
    "negative seed": (lambda: mb.initial_state(64, 0.22, seed=-1), "seed"),
    "fractional seed": (lambda: mb.initial_state(64, 0.22, seed=1.5), "seed"),
    "nan inertia of a gas": (lambda: mb.initial_state(64, 0.22, inertia=math.nan), "I"),
    "eta as a flag": (lambda: CollisionParams(0.1, eta=True), "eta"),
    "r as a flag": (lambda: CollisionParams(False, 0.5), "r"),
    "nan critical angle": (lambda: lr.critical_angle(math.nan), "I"),
    "negative critical cosine": (lambda: lr.critical_cosine(-1.0), "I"),
    "text inertia": (lambda: lr.critical_angle("x"), "I"),
    "nan candidate": (lambda: mc.classify_candidate(CollisionParams(0.1, 0.05), np.array([[0, 0], [3, 0], [np.nan, 0.0]]),
                                                    np.zeros((3, 2)), np.zeros(3)), "scene"),
    "overlapping candidate": (lambda: mc.classify_candidate(CollisionParams(0.1, 0.05),
                                                            np.array([[0, 0], [1, 0], [-3, 0.0]]), np.zeros((3, 2)),
                                                            np.zeros(3)), "scene"),
    "candidate of two disks": (lambda: mc.classify_candidate(CollisionParams(0.1, 0.05), np.zeros((2, 2)),
                                                             np.zeros((2, 2)), np.zeros(2)), "scene"),
}


@pytest.mark.parametrize("case", list(BAD_CALLS))
def test_the_library_refuses_what_the_cli_refuses(case):
    call, name = BAD_CALLS[case]
    with pytest.raises(ParameterError) as caught:
        call()
    assert caught.value.name == name


def test_one_atomic_write_in_the_project():
    """Every file is put in place by collapsecli._files (atomic, synced, umask): no module has its own
    os.replace / os.rename (kernels/jit.py had one for its cache stamp)."""
    package = Path(__file__).resolve().parents[2] / "collapsecli"
    own = [str(p.relative_to(package)) for p in package.rglob("*.py") if p.name != "_files.py"
           and re.search(r"\bos\.(replace|rename)\(", p.read_text())]
    assert own == []
