"""Three-body engine speed: collisions per second of the numba kernel, the float twin and the mpmath twin.

Run: ``.venv/bin/python benchmarks/bench_three_body.py [--repeats 5] [--scenes 2000]``

Workload: the same random scenes for every engine (three disks in a 7 x 7 box, standard normal velocities and
spins, centre-of-mass frame, r = 0.5, eta = 0.2, I = 1.5, threshold 1e-12), each run from its initial state
until it flies apart or collapses; the mpmath engines run the first ``scenes // 10`` of them. Reported: the
median over repeats of collisions/s and the ratio to the kernel called from numba (the Monte Carlo's way).
A second table runs the Fig. 2 collapse without a threshold until each arithmetic gives out (precision_lost)
and shows how deep (last gap) and how fast each one gets there.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import mpmath
import numpy as np

from collapsecli.core import three_body as tb
from collapsecli.core.params import CollisionParams
from collapsecli.core.precision import arithmetic_name
from collapsecli.kernels import three_body as kb
from collapsecli.kernels.jit import kernel

PARAMS = CollisionParams(0.5, 0.2, 1.5)
THRESHOLD = 1e-12
CAP = 10_000


def random_scenes(n: int, seed: int = 2026) -> np.ndarray:
    """(n, 3, 5) array of x, y, vx, vy, w per disk (non-overlapping, centre-of-mass frame)."""
    rng = np.random.default_rng(seed)
    out = np.empty((n, 3, 5))
    k = 0
    while k < n:
        x = rng.uniform(0, 7, size=(3, 2))
        d = np.sqrt(((x[:, None] - x[None]) ** 2).sum(-1)) + 10 * np.eye(3)
        if d.min() < 2:
            continue
        v = rng.normal(size=(3, 2))
        out[k, :, 0:2] = x - x.mean(0)
        out[k, :, 2:4] = v - v.mean(0)
        out[k, :, 4] = rng.normal(size=3) / math.sqrt(PARAMS.I)
        k += 1
    return out


@kernel
def _kernel_loop(scenes, a_n, a_t, b_w, rotating, threshold, cap):
    """All scenes through advance from numba (no Python per trial), as the Monte Carlo calls it."""
    x = np.empty((3, 2))
    v = np.empty((3, 2))
    w = np.empty(3)
    record = np.empty((0, kb.NCOL))
    total = 0
    for s in range(scenes.shape[0]):
        for k in range(3):
            x[k, 0] = scenes[s, k, 0]
            x[k, 1] = scenes[s, k, 1]
            v[k, 0] = scenes[s, k, 2]
            v[k, 1] = scenes[s, k, 3]
            w[k] = scenes[s, k, 4]
        status, n, t, last, nxt = kb.advance(x, v, w, 0.0, -1, a_n, a_t, b_w, rotating, threshold, cap, record)
        total += n
    return total


@kernel
def _kernel_collapse_repeat(x0, v0, w0, a_n, a_t, b_w, repeats):
    """The Fig. 2 collapse from the same start ``repeats`` times, without threshold (ends precision_lost)."""
    x = np.empty((3, 2))
    v = np.empty((3, 2))
    w = np.empty(3)
    record = np.empty((0, kb.NCOL))
    total = 0
    for _ in range(repeats):
        x[:, :] = x0
        v[:, :] = v0
        w[:] = w0
        total += kb.advance(x, v, w, 0.0, -1, a_n, a_t, b_w, True, 0.0, 10_000, record)[1]
    return total


def kernel_from_numba(scenes) -> int:
    return int(_kernel_loop(scenes, *PARAMS.coefficients(), PARAMS.rotating, THRESHOLD, CAP))


def kernel_from_python(scenes) -> int:
    a_n, a_t, b_w = PARAMS.coefficients()
    record = np.empty((0, kb.NCOL))
    total = 0
    for s in scenes:
        x, v, w = s[:, 0:2].copy(), s[:, 2:4].copy(), s[:, 4].copy()
        total += kb.advance(x, v, w, 0.0, -1, a_n, a_t, b_w, True, THRESHOLD, CAP, record)[1]
    return total


def twin(scenes, digits: int | None) -> int:
    number = float if digits is None else mpmath.mpf
    total = 0
    with mpmath.workdps(digits or 15):
        coefficients = PARAMS.coefficients(number)
        threshold = number(THRESHOLD)
        for s in scenes:
            x = [[number(float(a)) for a in row[0:2]] for row in s]
            v = [[number(float(a)) for a in row[2:4]] for row in s]
            w = [number(float(row[4])) for row in s]
            total += tb.advance_twin(x, v, w, number(0), -1, coefficients, True, threshold, CAP, None, number)[1]
    return total


def measure(function, scenes, repeats: int) -> tuple[float, int]:
    rates, count = [], 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        count = function(scenes)
        rates.append(count / (time.perf_counter() - t0))
    return statistics.median(rates), count


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--scenes", type=int, default=2000)
    args = parser.parse_args()
    scenes = random_scenes(args.scenes)
    few = scenes[: max(1, args.scenes // 10)]
    kernel_from_numba(scenes[:2])  # compile / load the cache outside the timing
    kernel_from_python(scenes[:2])

    rows = [("kernel, called from numba (Monte Carlo)", lambda s: kernel_from_numba(s), scenes),
            ("kernel, called from Python per scene", kernel_from_python, scenes),
            ("twin, Python float", lambda s: twin(s, None), scenes)]
    rows += [(f"twin, mpmath {d} digits", (lambda d: lambda s: twin(s, d))(d), few) for d in (30, 50, 100)]
    print(f"random scenes (r = {PARAMS.r}, eta = {PARAMS.eta}, I = {PARAMS.I}); median of {args.repeats} repeats")
    print(f"{'engine':44s} {'scenes':>7s} {'collisions':>11s} {'scenes/s':>11s} {'collisions/s':>13s} "
          f"{'vs kernel':>10s}")
    reference = None
    for name, function, data in rows:
        rate, count = measure(function, data, args.repeats)
        reference = reference or rate
        print(f"{name:44s} {len(data):7d} {count:11d} {rate * len(data) / count:11.4g} {rate:13.4g} "
              f"{rate / reference:10.3g}")

    fig2 = CollisionParams(0.1, 0.05, 1.5)
    scene = tb.eigenmode_scene(fig2, 84.8)
    print("\nFig. 2 collapse without a threshold, until the arithmetic gives out (precision_lost)")
    print(f"{'arithmetic':32s} {'collisions':>10s} {'last gap':>10s} {'seconds':>10s} {'collisions/s':>13s}")
    start = scene.centre_of_mass()
    args_collapse = (start.x.copy(), start.v.copy(), start.w.copy(), *fig2.coefficients())
    _kernel_collapse_repeat(*args_collapse, 1)
    reps, times = 20_000, []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        count = _kernel_collapse_repeat(*args_collapse, reps)
        times.append(time.perf_counter() - t0)
    seconds = statistics.median(times)
    print(f"{'float64, kernel from numba':32s} {count // reps:10d} {'':>10s} {seconds / reps:10.3g} "
          f"{count / seconds:13.4g}")
    for digits in (None, 30, 50, 100):
        times, result = [], None
        for _ in range(args.repeats):
            result = tb.run_three_body(fig2, scene, tb.RunSettings(gap_threshold=0.0, digits=digits))
            times.append(result.elapsed_s)
        seconds = statistics.median(times)
        print(f"{arithmetic_name(digits) + ', driver':32s} {result.n_collisions:10d} "
              f"{result.column('spectator_gap')[-1]:10.2e} {seconds:10.3g} {result.n_collisions / seconds:13.4g}")


if __name__ == "__main__":
    main()
