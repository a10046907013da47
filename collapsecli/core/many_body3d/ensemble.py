"""3D many-body ensembles (``collapse many-body --dim 3 --seeds K``): the fraction of runs with a verified collapse
within the run length against r, for rough spheres in a periodic cube.

The 2D ensemble's machinery is used as it is (:mod:`collapsecli.core.many_body.ensemble`): the same back-end runner
(:func:`~collapsecli.core.many_body.ensemble.run_members`), the same member seeds (``SeedSequence(seed)`` keyed by the
member, common to every r: common random numbers), the same tally, Wilson intervals and ``ensemble.csv`` columns
(:func:`~collapsecli.core.many_body.ensemble.summarize_ensemble`). Only the member differs: one
:func:`~collapsecli.core.many_body3d.driver.simulate3d` run, every trigger verified in double-double over the whole
cube, going on past verified false alarms (spliced) to a verified collapse or the cap.

The member rows (``ensemble_runs.csv``) carry the 2D names where they apply (``r, member, seed, replay, status,
verdict, criterion_verdict, verification, collisions_per_particle, time, passed_over_triggers, passed_false_alarms,
passed_undecided, wall_time, verify_wall_time``) and ``dim`` = 3, so ``collapse critical-r`` reads 3D folders too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional

from collapsecli.core.many_body.ensemble import (MAX_SEEDS, EnsembleResult, member_seed, run_members,
                                                 summarize_ensemble)
from collapsecli.core.many_body3d.driver import RunSettings3D, simulate3d
from collapsecli.core.many_body3d.scene import DEFAULT_NU, check_sphere_count, check_volume_fraction, initial_state3d
from collapsecli.core.params import CollisionParams, check_range
from collapsecli.core.run import Status


@dataclass(frozen=True)
class EnsembleSpec3D:
    """One 3D member: r, eta, q (moment of inertia in m R^2), n spheres, volume fraction nu, the ensemble seed and
    the member index (its initial state is :func:`member_seed` of both), the run settings (picklable)."""

    r: float
    eta: float
    q: float
    n: int
    nu: float
    seed: int
    member: int
    settings: RunSettings3D
    placement: str = "random"


def replay_command3d(spec: EnsembleSpec3D) -> str:
    """The ``collapse many-body --dim 3`` command line that repeats member ``spec`` alone."""
    import shlex

    s = spec.settings
    argv = ["collapse", "many-body", "--dim", "3", "--n", str(spec.n), "--r", repr(spec.r), "--eta", repr(spec.eta),
            "--I", repr(spec.q), "--nu", repr(spec.nu), "--seed", str(member_seed(spec.seed, spec.member)),
            "--placement", spec.placement, "--gap", repr(s.gap_threshold)]
    if s.max_collisions is not None:
        argv += ["--max-collisions", str(s.max_collisions)]
    if s.max_collisions_per_particle is not None:
        argv += ["--max-cpp", repr(s.max_collisions_per_particle)]
    argv += ["--verify-gap", repr(s.verify_gap)] if s.verify else ["--no-verify"]
    return shlex.join(argv)


def run_member3d(spec: EnsembleSpec3D) -> dict:
    """Run one 3D member (module-level, for the back-end's workers); returns its row of ``ensemble_runs.csv``.
    A member interrupted by Ctrl-C re-raises KeyboardInterrupt, so the ensemble stops as a whole."""
    params = CollisionParams(spec.r, spec.eta, spec.q)
    seed = member_seed(spec.seed, spec.member)
    scene = initial_state3d(spec.n, spec.nu, seed=seed, q=spec.q, rotating=params.rotating, placement=spec.placement)
    res = simulate3d(params, scene, spec.settings)
    status = Status.parse(res.status)
    if status is Status.INTERRUPTED:
        raise KeyboardInterrupt
    s = res.summary()
    v = res.verification or {}
    # the verification time of every trigger of the run (the driver keeps the first 20 in full; reported only)
    verify_seconds = sum(float(t.get("seconds", 0.0)) for t in res.verified_triggers)
    return {"dim": 3, "r": spec.r, "member": spec.member, "seed": seed, "replay": replay_command3d(spec),
            "status": status.value, "verdict": res.verdict,
            "criterion_verdict": "confirmed collapse" if s["criterion_verdict"] != "no collapse" else
            "no confirmed trigger",
            "verification": "off" if not spec.settings.verify else str(v.get("verdict", "")),
            "collisions": res.collisions, "collisions_per_particle": res.collisions_per_particle, "time": res.time,
            "t_tr": s["t_tr"], "chain_spheres": int(res.line.chain.size), "straightness": res.line.straightness,
            "passed_over_triggers": int(s["false_alarms"]) + int(s["undecided_triggers"]),
            "passed_false_alarms": int(s["false_alarms"]), "passed_undecided": int(s["undecided_triggers"]),
            "wall_time": res.wall_time, "verify_wall_time": verify_seconds,
            "verify_min_gap": float(v.get("min_gap", math.nan)),
            "verify_collisions": int(v.get("box_collisions", 0)), "verify_reason": str(v.get("reason", ""))}


def check_ensemble3d(r_values, eta: float, q: float, n: int, nu: float, placement: str, *, seeds: int,
                     workers=None, scheduler=None) -> list:
    """Validate everything a 3D ensemble needs before any work or output; returns the r values as floats
    (:class:`ParameterError` on r outside [0, 1], eta, q, seeds, n, nu and the back-end options)."""
    from collapsecli.core.backend import check_backend_options

    r_list = [check_range("r", float(r), 0.0, 1.0) for r in r_values]
    CollisionParams(r_list[0], eta, q)  # validates eta and q
    check_range("seeds", seeds, 1, MAX_SEEDS)
    check_sphere_count(n, check_volume_fraction(nu, placement))
    check_backend_options(workers, scheduler)
    return r_list


def ensemble3d(r_values, eta: float, q: float, n: int, nu: float = DEFAULT_NU, *, seeds: int = 8, seed: int = 0,
               settings: RunSettings3D = RunSettings3D(), placement: str = "random", workers: Optional[int] = None,
               scheduler: Optional[str] = None, observer: Optional[Callable[[int, int, dict], None]] = None
               ) -> EnsembleResult:
    """``seeds`` 3D runs at each r (the same ``seeds`` initial states at every r) on the shared back-end; the
    fraction of verified collapses within the cap per r with its Wilson interval (:class:`EnsembleResult`)."""
    r_values = check_ensemble3d(r_values, eta, q, n, nu, placement, seeds=seeds, workers=workers,
                                scheduler=scheduler)
    specs = [EnsembleSpec3D(r, float(eta), float(q), int(n), float(nu), int(seed), k, settings, placement)
             for r in r_values for k in range(int(seeds))]
    status, message, results = run_members(run_member3d, specs, workers=workers, scheduler=scheduler,
                                           preload=["collapsecli.core.many_body3d.driver"], observer=observer)
    return summarize_ensemble(status, message, r_values, results, int(seeds), verify=settings.verify)
