"""Large-N outputs of `collapse many-body`: the binary state file (state.npz above STATE_CSV_MAX_N disks, read back
by --state bit for bit) and a Fig. 6 that stays cheap at large N (density map overview, capped zoom)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from collapsecli.cli.app import main
from collapsecli.core import many_body as mb
from collapsecli.core.errors import InputFileError
from collapsecli.core.many_body import driver
from collapsecli.core.params import CollisionParams
from collapsecli.io.scenes import STATE_COLUMNS, read_state, write_state


def _run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    captured = capsys.readouterr()
    return exc.value.code, captured.out, captured.err


@pytest.mark.parametrize("name", ["state.npz", "state.csv"])
def test_state_file_round_trip_is_bit_for_bit(tmp_path, name):
    state = mb.initial_state(300, 0.22, seed=5)
    write_state(tmp_path / name, state)
    back = read_state(tmp_path / name, nu=0.22)
    assert back.box == state.box
    for c in STATE_COLUMNS:
        assert np.array_equal(getattr(back, c), getattr(state, c)), c


def test_large_runs_write_the_state_as_npz(tmp_path, capsys, monkeypatch):
    """Above the threshold the run's table is state.npz (no state.csv); --state reads it back, and a new run from it
    is the same run as one from the same state written as CSV."""
    monkeypatch.setattr(driver, "STATE_CSV_MAX_N", 63)
    out = tmp_path / "big"
    code, _, err = _run(["many-body", "--n", "64", "--r", "1", "--eta", "1", "--max-collisions", "300", "--seed",
                         "2", "--out", str(out), "-q"], capsys)
    assert code == 0, err
    assert (out / "state.npz").is_file() and not (out / "state.csv").exists()
    meta = json.loads((out / "metadata.json").read_text())
    assert "state.npz" in meta["files"]
    state = read_state(out / "state.npz")  # box side from the metadata.json beside it
    assert state.n == 64 and state.box == pytest.approx(meta["box_side"], rel=0, abs=0)
    write_state(tmp_path / "same.csv", state)
    runs = []
    for source in (out / "state.npz", tmp_path / "same.csv"):
        code, stdout, err = _run(["many-body", "--state", str(source), "--nu", f"{state.nu!r}", "--r", "0.9",
                                  "--eta", "1", "--max-collisions", "400", "-q", "--format", "json"], capsys)
        assert code == 0, err
        record = json.loads(stdout)
        line = next(k for k in record if k.endswith("line_straightness"))  # last_collisions_ without a collapse
        runs.append({k: record[k] for k in ("collisions", "time", "box_side", line)})
    assert runs[0] == runs[1]


def test_small_runs_keep_the_csv(tmp_path):
    result = mb.simulate(CollisionParams(1.0, 1.0), mb.initial_state(64, 0.22, seed=1),
                         mb.RunSettings(max_collisions=100))
    assert "state.csv" in result.tables() and driver.STATE_CSV_MAX_N >= 10_000


@pytest.mark.parametrize("content, needle", [
    (b"not a zip archive", "not a readable .npz state file"),
    (None, "holds one array"),
])
def test_bad_npz_state_is_one_line_exit_2(tmp_path, capsys, content, needle):
    path = tmp_path / "state.npz"
    if content is None:
        with open(path, "wb") as handle:
            np.save(handle, np.zeros(3))
    else:
        path.write_bytes(content)
    with pytest.raises(InputFileError, match=needle):
        read_state(path)
    code, stdout, err = _run(["many-body", "--state", str(path), "--max-collisions", "10"], capsys)
    assert code == 2 and stdout == "" and err.count("\n") == 1 and needle in err


def test_npz_state_with_arrays_of_different_lengths_is_refused(tmp_path):
    state = mb.initial_state(50, 0.22, seed=1)
    cols = state.columns()
    cols["omega"] = cols["omega"][:-1]
    np.savez(tmp_path / "state.npz", **cols)
    with pytest.raises(InputFileError, match="differ in length"):
        read_state(tmp_path / "state.npz", nu=0.22)


def _overview_and_zoom(fig):
    from matplotlib.collections import EllipseCollection

    ax, az = fig.axes[:2]
    drawn = [sum(c.get_offsets().shape[0] for c in a.collections if isinstance(c, EllipseCollection))
             for a in (ax, az)]
    return ax, az, drawn


def test_fig6_overview_is_a_density_map_above_the_limit(monkeypatch):
    """Above OVERVIEW_DISKS_MAX the overview draws a density map (an image, no disk outlines) and says so; the
    zoom of a gas that has not collapsed is capped near ZOOM_DISKS_MAX disks instead of the whole box."""
    from collapsecli.plot import many_body as plot_mb

    result = mb.simulate(CollisionParams(1.0, 1.0), mb.initial_state(4096, 0.22, seed=1),
                         mb.RunSettings(max_collisions=3000))
    fig = plot_mb.configuration_figure(result.state, result.line, result.events, title="t")
    ax, az, drawn = _overview_and_zoom(fig)
    assert not ax.images and drawn[0] >= 4096  # small N: every disk (and its periodic images) outlined
    monkeypatch.setattr(plot_mb, "OVERVIEW_DISKS_MAX", 1000)
    monkeypatch.setattr(plot_mb, "ZOOM_DISKS_MAX", 500)
    fig = plot_mb.configuration_figure(result.state, result.line, result.events, title="t")
    ax, az, drawn = _overview_and_zoom(fig)
    assert len(ax.images) == 1 and drawn[0] == 0 and "density map" in ax.get_title()
    fraction = ax.images[0].get_array()
    assert fraction.sum() * (result.state.box / plot_mb.DENSITY_BINS) ** 2 / np.pi == pytest.approx(4096)
    # capped zoom: about ZOOM_DISKS_MAX disks in the window (mean density; margins and fluctuations: 2x), and the
    # last collisions' disks
    assert drawn[1] < 2 * 500 + result.line.disks.size and "around the last collision" in az.get_title()


def test_help_states_the_thresholds():
    """The help says where the binary state and the density map start, with the numbers the code uses."""
    import typer

    from collapsecli.cli.app import app
    from collapsecli.plot import many_body as plot_mb

    text = " ".join(typer.main.get_command(app).commands["many-body"].help.split())
    assert f"Above {driver.STATE_CSV_MAX_N:,} disks the final state is state.npz" in text
    assert f"above {plot_mb.OVERVIEW_DISKS_MAX:,} disks Fig. 6 shows the box as a density map" in text
