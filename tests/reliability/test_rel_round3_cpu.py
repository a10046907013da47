"""Round three, class 14 (issue 26): results that do not depend on the CPU, and digits the method resolves.

- The eigenmode start is computed in mpmath: its float64 values are the correctly rounded ones (the same on every
  CPU and BLAS build, unlike a LAPACK eigenvector's last ulps), and an mpmath run starts from the mode computed at
  its own digits.
- The three-body tail table prints a fitted ratio only to the digits its arithmetic resolves: the resolution bound
  of :func:`collapsecli.core.three_body_tail.ratio_resolution` holds against a 50-digit run of the same start.
"""

from __future__ import annotations

import mpmath
import numpy as np
import pytest

from collapsecli.core import three_body as tb
from collapsecli.core.eigenmode import eigenmode_state
from collapsecli.core.params import CollisionParams
from collapsecli.core.three_body_tail import _ratio, fig2_series

FIG2 = CollisionParams(0.1, 0.05, 1.5)
POINTS = [(FIG2, 84.8, 0.0), (CollisionParams(0.3, 0.2, 1.5), 100.0, 0.0), (CollisionParams(0.05, 1.0, 0.5), 20.0, 0.0),
          (FIG2, 84.8, 0.3)]


@pytest.mark.parametrize("params, theta, off_mode", POINTS)
def test_the_eigenmode_start_is_the_correctly_rounded_mode(params, theta, off_mode):
    """The float64 scene equals the mode computed at 60 digits, rounded once: no CPU-dependent digit in it."""
    scene = tb.eigenmode_scene(params, theta, off_mode=off_mode)
    x, v, _, _ = eigenmode_state(params, theta, tb.EIGENMODE_GAP, off_mode, 60, scene.info["lambda"])
    assert scene.x.tolist() == [[float(a) for a in row] for row in x]
    assert scene.v.tolist() == [[float(a) for a in row] for row in v]


@pytest.mark.parametrize("params, theta, off_mode", POINTS[:2])
def test_an_mpmath_run_starts_from_the_mode_in_its_own_digits(params, theta, off_mode):
    scene = tb.eigenmode_scene(params, theta, off_mode=off_mode)
    with mpmath.workdps(50):
        x, v, w = scene.in_arithmetic(mpmath.mpf)
        ref_x, ref_v, _, _ = eigenmode_state(params, theta, tb.EIGENMODE_GAP, off_mode, 80, scene.info["lambda"])
        for got, ref in ((x, ref_x), (v, ref_v)):
            assert max(abs(a - b) for row, rrow in zip(got, ref) for a, b in zip(row, rrow)) < mpmath.mpf(10) ** -48
        # and it is not the float64 start converted: those differ by the float64 rounding
        assert any(a != mpmath.mpf(float(a)) for row in v for a in row)
    assert scene.in_arithmetic(float)[1] == scene.v.tolist()


def test_a_mode_computed_at_other_digits_agrees_to_those_digits():
    x40, v40, e40, _ = eigenmode_state(FIG2, 84.8, 1e-3, 0.0, 40, 0.5)
    x80, v80, e80, _ = eigenmode_state(FIG2, 84.8, 1e-3, 0.0, 80, 0.5)
    assert max(abs(a - b) for a, b in zip(e40, e80)) < 1e-38
    # the eigenvector's defining property at 80 digits
    from collapsecli.core.linear_recursion import recursion_matrix_generic

    with mpmath.workdps(80):
        c = mpmath.cos(mpmath.radians(mpmath.mpf(84.8)))
        m = mpmath.matrix(recursion_matrix_generic(mpmath.mpf(0.1), mpmath.mpf(0.05), mpmath.mpf(1.5), c))
        vec = mpmath.matrix(e80)
        image = m * vec
        lam = image[0] / vec[0]
        assert max(abs(image[i] - lam * vec[i]) for i in range(4)) < mpmath.mpf(10) ** -75


def test_the_tail_fit_resolution_bounds_the_float64_error():
    """Fit the float64 run's tail and the same collisions of a 50-digit run (the truth to ~1e-30 on these
    gaps): every float64 ratio lies within its stated resolution of the truth."""
    scene = tb.eigenmode_scene(FIG2, 84.8)
    f64 = tb.run_three_body(FIG2, scene, tb.RunSettings())
    deep = tb.run_three_body(FIG2, scene, tb.RunSettings(digits=50, engine="twin", gap_threshold=1e-40))
    fit = f64.fit
    window = slice(fit.first, fit.last + 1)
    truth = {name: _ratio(series) for name, series in fig2_series(deep.sequence[window]).items()}
    for name, measured, _ in fit.rows():
        resolved = fit.resolved(name)
        assert 0 < resolved < 1e-3, (name, resolved)
        assert abs(measured - truth[name]) <= resolved, (name, measured, truth[name], resolved)
    # the bound is not vacuous: the gap ratios at 1e-12 are resolved to a few parts in 1e5, not to 1e-7 (the
    # digits the table printed before), and it is within 100x of the error itself for the gap ratios
    assert fit.resolved("t_i") > 1e-6
    assert fit.resolved("t_i") < 100 * abs(dict((q, m) for q, m, _ in fit.rows())["t_i"] - truth["t_i"])


def test_the_tail_table_prints_only_resolved_digits(cli):
    code, _, err = cli(["three-body", "--r", "0.1", "--eta", "0.05", "--theta", "84.8", "--I", "1.5"])
    assert code == 0, err
    rows = {line.split("│")[1].strip(): [c.strip() for c in line.split("│")[2:-1]]
            for line in err.splitlines() if line.startswith("│ t_i") or line.startswith("│ d_i")}
    for name, (measured, theory, deviation, resolution) in rows.items():
        places = len(measured.partition(".")[2])
        bound = float(resolution.lstrip("±"))
        assert 10.0 ** -places >= bound, (name, measured, resolution)  # the last digit shown is resolved
