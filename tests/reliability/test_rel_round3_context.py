"""Round three, classes 4 and 5 (issue 26): one quantity, one name; files read out of their context.

Class 4: a scene's spin column is ``omega`` as in state files (``w`` its alias); an unknown column or key is
refused instead of dropped (a spin misnamed would silently become 0). Class 5: a state file records its box side
itself, so a copy taken out of its folder runs in its own box; one that records none runs in the box of ``--nu``
with a warning.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from collapsecli import io
from collapsecli.io.scenes import load_scene, read_state
from conftest import assert_one_line_error
from round2_helpers import reference_run

SPINS = [0.1, 0.0, -0.2]


def _scene_csv(spin_name: str) -> str:
    rows = ["0,0,0,0,0.1", "3,0,-1,0,0", "-3,0,1,0,-0.2"]
    return "\n".join([f"x,y,vx,vy,{spin_name}", *rows]) + "\n"


@pytest.mark.parametrize("spin", ["omega", "w", "OMEGA"])
def test_a_scene_reads_its_spin_under_either_name(spin, tmp_path):
    path = tmp_path / "scene.csv"
    path.write_text(_scene_csv(spin))
    assert load_scene(path).w.tolist() == SPINS
    as_json = tmp_path / "scene.json"
    as_json.write_text(json.dumps({"x": [[0, 0], [3, 0], [-3, 0]], "v": [[0, 0], [-1, 0], [1, 0]],
                                   spin.lower(): SPINS}))
    assert load_scene(as_json).w.tolist() == SPINS


@pytest.mark.parametrize("text, needle", [
    (_scene_csv("spin"), "'spin'"),
    (_scene_csv("omega").replace("omega", "omega,mass").replace("0.1\n", "0.1,2\n").replace(",0\n", ",0,1\n")
     .replace("-0.2\n", "-0.2,1\n"), "'mass'"),
    (json.dumps([{"x": 0, "y": 0, "vx": 0, "vy": 0, "spin": 1}, {"x": 3, "y": 0, "vx": -1, "vy": 0},
                 {"x": -3, "y": 0, "vx": 1, "vy": 0}]), "'spin'"),
    (json.dumps({"x": [[0, 0], [3, 0], [-3, 0]], "v": [[0, 0], [-1, 0], [1, 0]], "spins": SPINS}), "'spins'"),
    (_scene_csv("omega").replace("omega", "omega,w").replace("0.1\n", "0.1,0.1\n").replace(",0\n", ",0,0\n")
     .replace("-0.2\n", "-0.2,-0.2\n"), "both"),
], ids=["csv spin", "csv mass", "json disk spin", "json spins", "both names"])
def test_a_scene_with_an_unknown_column_is_refused(text, needle, cli, tmp_path):
    path = tmp_path / "scene.txt"
    path.write_text(text)
    code, _, err = cli(["three-body", "--scene", str(path)])
    assert_one_line_error(code, err, 2, str(path), needle)


def test_the_scene_a_run_writes_reads_back(tmp_path):
    """Scene.as_columns (the documented CSV scene format) names the spin as the reader does."""
    from collapsecli.core import three_body as tb

    scene = tb.Scene(np.array([[0.0, 0], [3, 0], [-3, 0]]), np.array([[0.0, 0], [-1, 0], [1, 0]]), np.array(SPINS))
    io.write_csv(tmp_path / "scene.csv", scene.as_columns())
    assert load_scene(tmp_path / "scene.csv").w.tolist() == SPINS


MANY_BODY = ["many-body", "--n", "16", "--nu", "0.3", "--max-collisions", "50", "--no-verify"]


def test_a_state_file_copied_away_keeps_its_box(tmp_path, tmp_path_factory, cli):
    code, folder = reference_run(tmp_path_factory, MANY_BODY)
    assert code == 0
    box = io.read_json(folder / "metadata.json")["parameters"]["box_side"]
    alone = tmp_path / "elsewhere"
    alone.mkdir()
    (alone / "state.csv").write_bytes((folder / "state.csv").read_bytes())  # no metadata.json beside it
    assert read_state(alone / "state.csv").box == box
    code, _, err = cli(["many-body", "--state", str(alone / "state.csv"), "--max-collisions", "20", "--no-verify",
                        "--out", str(tmp_path / "out")])
    assert code == 0 and "warning" not in err, err
    assert io.read_json(tmp_path / "out" / "metadata.json")["parameters"]["box_side"] == box


def test_a_state_file_without_a_box_warns(tmp_path, tmp_path_factory, cli):
    code, folder = reference_run(tmp_path_factory, MANY_BODY)
    state = io.read_csv(folder / "state.csv")
    state.pop("box")
    io.write_csv(tmp_path / "state.csv", state)
    code, _, err = cli(["many-body", "--state", str(tmp_path / "state.csv"), "--max-collisions", "20",
                        "--no-verify", "-q"])
    assert code == 0
    warnings = [line for line in err.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "box" in warnings[0] and "--nu" in warnings[0], err
    # typed --nu is the user's statement of the box: no warning
    code, _, err = cli(["many-body", "--state", str(tmp_path / "state.csv"), "--nu", "0.3", "--max-collisions",
                        "20", "--no-verify", "-q"])
    assert code == 0 and "warning" not in err, err


def test_a_state_file_whose_box_disagrees_with_its_metadata_is_refused(tmp_path, tmp_path_factory, cli):
    code, folder = reference_run(tmp_path_factory, MANY_BODY)
    (tmp_path / "metadata.json").write_text((folder / "metadata.json").read_text())
    state = io.read_csv(folder / "state.csv")
    state["box"] = state["box"] * 1.5
    io.write_csv(tmp_path / "state.csv", state)
    code, _, err = cli(["many-body", "--state", str(tmp_path / "state.csv"), "--max-collisions", "20", "--no-verify"])
    assert_one_line_error(code, err, 2, "state.csv", "box")


def _commands_with(option: str) -> list[str]:
    import typer

    from collapsecli.cli import app as cli_app
    from conftest import COMMANDS

    group = typer.main.get_command(cli_app.app)
    return [name for name in COMMANDS if any(option in p.opts for p in group.commands[name].params)]


def _keys(record, prefix=""):
    if isinstance(record, dict):
        for key, value in record.items():
            yield prefix + key, value
            yield from _keys(value, prefix + key + ".")
    elif isinstance(record, list):
        for value in record:
            yield from _keys(value, prefix)


@pytest.mark.parametrize("command", _commands_with("--gap"))
def test_the_separation_threshold_has_one_name_in_every_file(command, cli, tmp_path):
    """``--gap`` is recorded as ``gap_threshold`` (DESIGN.md section 5), never as ``gap`` or ``threshold``."""
    from conftest import COMMANDS

    out = tmp_path / "out"
    code, _, err = cli([command, *COMMANDS[command]["cheap"], "--gap", "3e-12", "--no-verify", "-q", "--out", str(out)]
                       if command != "three-body" else
                       [command, *COMMANDS[command]["cheap"], "--gap", "3e-12", "-q", "--out", str(out)])
    assert code == 0, err
    meta = io.read_json(out / "metadata.json")
    assert meta["parameters"]["gap_threshold"] == 3e-12
    for name in meta["files"]:
        if name.endswith(".json"):
            record = io.read_json(out / name)
            assert [k for k, _ in _keys(record) if k.split(".")[-1] in ("gap", "threshold")] == [], name
        elif name.endswith(".csv"):
            header = (out / name).read_text().splitlines()[0].split(",")
            assert not {"gap", "threshold"} & set(header), (name, header)
    assert [k for k, _ in _keys(meta) if k.split(".")[-1] in ("gap", "threshold")] == []


def test_a_checkpoint_of_the_earlier_key_names_resumes(cli, tmp_path):
    """Files read back keep reading their earlier keys: a probability checkpoint whose signature says ``gap``."""
    argv = ["probability", "--trials", "200", "--chunk-size", "100", "--workers", "1", "--no-verify", "-q",
            "--format", "json", "--out", str(tmp_path / "out")]
    code, first, err = cli(argv)
    assert code == 0, err
    path = tmp_path / "out" / "checkpoint.jsonl"
    lines = path.read_text().splitlines()
    header = json.loads(lines[0])
    header["signature"]["gap"] = header["signature"].pop("gap_threshold")
    path.write_text("\n".join([json.dumps(header), *lines[1:]]) + "\n")
    code, again, err = cli([*argv, "--resume"])
    assert code == 0, err
    assert json.loads(again) == json.loads(first) or \
        [{k: v for k, v in r.items() if "second" not in k and "wall" not in k} for r in json.loads(again)] == \
        [{k: v for k, v in r.items() if "second" not in k and "wall" not in k} for r in json.loads(first)]


def test_a_many_body_summary_names_passed_over_triggers_apart_from_verified_false_alarms(cli, tmp_path):
    """``false_alarms`` means separated verified candidates (probability); the many-body triggers that the
    confirmation window passed over are ``passed_over_triggers``."""
    out = tmp_path / "out"
    code, _, err = cli(["many-body", "--n", "16", "--max-collisions", "100", "--no-verify", "-q", "--out", str(out)])
    assert code == 0, err
    summary = io.read_json(out / "summary.json")
    assert "passed_over_triggers" in summary and "false_alarms" not in summary
