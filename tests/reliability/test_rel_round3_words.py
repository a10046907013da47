"""Round three, class 6 (issue 26): words that claim physics the run did not show.

- At r = 1 a trigger of the separation criterion is no inelastic collapse (no normal energy is lost; the linear
  theory needs lambda^3 > r): the message says so.
- An eigenmode start that flies apart where the linear theory says collapse is explained (the normals turned:
  the run left the flat-surface regime) and points to ``--spectator-gap``, which does fix it.
"""

from __future__ import annotations

import pytest

from collapsecli.core import linear_recursion as lr
from collapsecli.core import three_body as tb
from collapsecli.core.params import CollisionParams

#: Eigenmode starts that fly apart at the default spectator gap 1e-3 where the theory says collapse (found by a
#: random search over (r, eta, theta) at I = 1.5).
FLAT_SURFACE_LEAVERS = [(0.744142796601049, 0.7710405334198935, 78.92193490142175),
                        (0.18108288065219802, 0.9764378024404246, 90.48009171645057)]


@pytest.mark.parametrize("r, eta, theta", FLAT_SURFACE_LEAVERS)
def test_an_eigenmode_start_that_flies_apart_says_why(r, eta, theta):
    params = CollisionParams(r, eta, 1.5)
    assert lr.analyse(params, theta).collapse_possible
    result = tb.run_three_body(params, tb.eigenmode_scene(params, theta), tb.RunSettings())
    assert result.status == "flew_apart"
    assert "flat-surface regime" in result.message and "--spectator-gap" in result.message
    closer = tb.run_three_body(params, tb.eigenmode_scene(params, theta, gap=1e-5), tb.RunSettings())
    assert closer.status == "collapsed"  # the advice works
    assert "flat-surface" not in closer.message


def test_an_elastic_trigger_is_not_called_inelastic_collapse(cli, tmp_path):
    """Three disks in a row, the last two 5e-13 apart: the first elastic collision triggers the criterion."""
    scene = tmp_path / "row.csv"
    scene.write_text("x,y,vx,vy\n-3,0,1,0\n0,0,0,0\n2.0000000000005,0,0,0\n")
    import json

    code, out, err = cli(["three-body", "--r", "1", "--eta", "1", "--scene", str(scene), "--format", "json"])
    assert code == 0, err
    message = json.loads(out)["message"]
    assert "not an inelastic collapse" in message and "r = 1" in message
    assert "inelastic collapse by the separation criterion" not in message
    # the same scene inelastic keeps the plain words
    code, out, err = cli(["three-body", "--r", "0.5", "--eta", "1", "--scene", str(scene), "--format", "json"])
    assert json.loads(out)["status"] == "collapsed" and "not an inelastic" not in json.loads(out)["message"]
