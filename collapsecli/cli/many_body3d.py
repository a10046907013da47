"""``collapse many-body --dim 3``: event-driven simulation of N rough inelastic spheres in a periodic cube.

Reached through ``collapse many-body --dim 3`` (the 2D command hands its options over unchanged,
:func:`many_body3d_command`). Options -> :class:`~collapsecli.core.many_body3d.driver.RunSettings3D` and a scene
-> one core call (:func:`~collapsecli.core.many_body3d.driver.simulate3d`) -> :func:`run_command`.

Verification (--verify, the default; --verify-gap): every criterion trigger is verified by continuing the whole cube
in double-double (:mod:`collapsecli.core.many_body3d.whole_box`, the 2D floor rule); a false alarm is spliced and the
run goes on. Ensembles (several --r values and/or --seeds K, --workers, --scheduler) run on the 2D ensemble's
back-end (:mod:`collapsecli.core.many_body3d.ensemble`) and write its files (ensemble.csv, ensemble_runs.csv,
ensemble.png). What 3D does not do yet is refused with one line (exit 2): --verify-gap below the double-double
floor (no mpmath climb in 3D), --stop-on-false-alarm and --cluster-gap (no cluster statistics in 3D).
"""

from __future__ import annotations

import time
from pathlib import Path

from collapsecli import io
from collapsecli.cli.common import (OptionConflict, Session, count_value, parse_values, refuse_typed, run_command,
                                    seed_value, typed_options)
from collapsecli.core.errors import ParameterError
from collapsecli.core.many_body3d import driver as drv
from collapsecli.core.many_body3d import whole_box as wb
from collapsecli.core.many_body3d.engine import load_checkpoint3d
from collapsecli.core.many_body3d.kinetic import asymptotic_ratio3d
from collapsecli.core.many_body3d.scene import (DEFAULT_NU, check_sphere_count, check_volume_fraction,
                                                initial_state3d)
from collapsecli.core.params import CollisionParams, inertia_coefficient
from collapsecli.core.precision import DD_GAP_LIMIT
from collapsecli.io.scenes import BOX_FROM_NU
from collapsecli.io.state3d import read_state3d

#: Files a 3D run writes into --out (beside metadata.json).
OUTPUT_FILES_3D = ("state.csv", "state.npz", "events.csv", "energy.csv", "summary.json", "fig6.png", "cooling.png",
                   "checkpoint.npz", "snapshot_states.csv")
#: Above this many spheres the final state is written as state.npz (binary float64), as in 2D.
STATE_CSV_MAX_N = 100_000
#: The 2D command's options that 3D does not support yet, with the reason (refused when typed).
UNSUPPORTED = {
    "stop_on_false_alarm": ("stop-on-false-alarm", "not with --dim 3", "3D stops at the first criterion trigger "
                                                                      "(no confirmation or verification yet)"),
    "cluster_gap": ("cluster-gap", "not with --dim 3", "3D snapshots record the states, no cluster statistics "
                                                      "yet"),
}


def many_body3d_command(n, r, eta, inertia, nu, seed, threshold, max_collisions, max_cpp, max_wall, events, state,
                        resume, placement, rescale, stop_on_false_alarm, seeds, workers, scheduler, tc, tc_tangential,
                        snapshots, cluster_gap, verify, verify_gap, out, fmt, quiet, verbose, other_files=()):
    """The 3D run behind ``collapse many-body --dim 3`` (the 2D command's options, validated for 3D).

    ``other_files``: the files the 2D command writes, so that a 2D run's outputs left in ``--out`` are removed.
    """
    session = Session("many-body", fmt, out, quiet, verbose, writes=tuple(dict.fromkeys(tuple(other_files) +
                                                                                       OUTPUT_FILES_3D)))
    typed = typed_options(["inertia", "nu"])
    inertia = inertia if "inertia" in typed else "sphere"
    nu = nu if "nu" in typed else DEFAULT_NU
    given = {"seeds": seeds, "workers": workers, "scheduler": scheduler, "stop_on_false_alarm": stop_on_false_alarm,
             "cluster_gap": cluster_gap}
    for name in typed_options(list(UNSUPPORTED)):
        option, allowed, detail = UNSUPPORTED[name]
        raise ParameterError(option, given[name], allowed, detail)
    from collapsecli.cli.ensemble_outputs import SEEDS_RANGE, WORKERS_RANGE

    n, seed = count_value(n, "n", 2), seed_value(seed)
    seeds, workers = count_value(seeds, "seeds", *SEEDS_RANGE), count_value(workers, "workers", *WORKERS_RANGE)
    max_collisions = count_value(max_collisions, "max-collisions", 1, 10 ** 15)
    events = count_value(events, "events", 200, 10 ** 7)
    r_values = parse_values(r, "r")
    is_ensemble = len(r_values) > 1 or seeds > 1
    if not verify:  # typed with --no-verify it would be ignored
        refuse_typed({"verify_gap": ("verify_gap", verify_gap)},
                     "not with --no-verify (it sets the verification, which --no-verify turns off)")
    verify_gap = verify_gap if "verify_gap" in typed_options(["verify_gap"]) else wb.DEFAULT_VERIFY_GAP
    if verify and not DD_GAP_LIMIT <= verify_gap < threshold:
        raise ParameterError("verify-gap", verify_gap, f"{DD_GAP_LIMIT:g} <= verify-gap < --gap with --dim 3",
                             "3D verifies in double-double only (no mpmath climb below its floor)")
    if max_cpp is not None and max_cpp == max_cpp and max_cpp < 0:
        raise ParameterError("max_cpp", max_cpp, "max_cpp > 0, or 0 for no cap")
    settings = drv.RunSettings3D(gap_threshold=threshold, max_collisions=max_collisions,
                                 max_collisions_per_particle=None if max_cpp == 0 else max_cpp,
                                 max_wall_time=max_wall, keep_events=events, rescale=rescale, tc=tc,
                                 tc_tangential=tc_tangential, verify=bool(verify), verify_gap=verify_gap,
                                 snapshots=() if snapshots is None else tuple(float(c) for c in
                                                                             parse_values(snapshots, "snapshots")))
    placement = placement.strip().lower()
    parameters = {"dim": 3, "n": n, "r": float(r_values[0]), "eta": eta, "I": None, "nu": nu, "seed": seed,
                  "gap_threshold": threshold, "max_collisions": max_collisions, "max_cpp": max_cpp,
                  "max_wall": max_wall, "events": events, "placement": placement, "rescale": rescale, "tc": tc,
                  "tc_tangential": tc_tangential, "snapshots": list(settings.snapshots),
                  "state": None if state is None else str(state), "resume": resume,
                  "verify": bool(verify), "verify_gap": verify_gap if verify else None}
    if resume and out is None:
        raise OptionConflict("--resume", "needs --out DIR (the checkpoint lives there)")
    if resume and state is not None:
        raise ParameterError("state", str(state), "either --state (a new run) or --resume (the same run), not both")
    if is_ensemble:
        if resume or state is not None or settings.snapshots:
            what = "--resume" if resume else "--state" if state is not None else "--snapshots"
            raise OptionConflict(what, "works on a single run (one --r value, --seeds 1), not an ensemble")
        return _ensemble3d(session, r_values, eta, inertia, nu, n, seed, seeds, workers, scheduler, placement,
                           settings, {**parameters, "r": [float(x) for x in r_values], "seeds": seeds,
                                      "workers": workers, "scheduler": scheduler})
    if workers is not None or scheduler is not None:
        raise OptionConflict("--workers" if workers is not None else "--scheduler",
                             "runs an ensemble's members (several --r values or --seeds > 1)")
    params, scene, resume_from = None, None, None
    if resume:
        refuse_typed({"n": ("n", n), "r": ("r", r), "eta": ("eta", eta), "inertia": ("I", inertia),
                      "nu": ("nu", nu), "seed": ("seed", seed), "placement": ("placement", placement),
                      "tc": ("tc", tc), "tc_tangential": ("tc-tangential", tc_tangential)},
                     "not with --resume: the run continues with the value in its checkpoint")
        # read before --out is claimed: a refused resume changes nothing in the folder
        resume_from = load_checkpoint3d(Path(out) / "checkpoint.npz")
    else:
        params = CollisionParams(float(r_values[0]), eta, inertia_coefficient(inertia))
        parameters["I"] = params.I
        if state is not None:
            scene, box_from = read_state3d(state, nu)
            parameters["box_from"] = box_from
            if box_from == BOX_FROM_NU and "nu" not in typed:
                session.warn(f"{state} records no cube side: it runs in the cube of --nu {nu:g}, side "
                             f"{scene.box:.6g}")
        else:
            check_sphere_count(n, check_volume_fraction(nu, placement))
            scene = initial_state3d(n, nu, seed=seed, q=params.I, rotating=params.rotating, placement=placement)
        parameters.update({"n": scene.n, "box_side": scene.box})
    checkpoint = session.path("checkpoint.npz")

    def run():
        with session.observer("many-body 3D", None, unit="coll", fields=_progress_text) as observe:
            result = drv.simulate3d(params, scene, settings, observer=observe, checkpoint=checkpoint,
                                    resume_from=resume_from)
        if checkpoint is not None:
            session.files.append("checkpoint.npz")
        return _Outputs(result)

    def extra(result):
        return {"dim": 3, "box_side": result.box, "verdict": result.verdict, "r": result.params.r,
                "eta": result.params.eta, "I": result.params.I,
                "timings_s": {"run": result.wall_time, "total": time.perf_counter() - session.started}}

    run_command(session, run, parameters=parameters, report=_report, figures=_figures, stdout="summary", seed=seed,
                extra_metadata=extra, timings=("wall_time_s", "collisions_per_second"))


def _ensemble3d(session, r_values, eta, inertia, nu, n, seed, seeds, workers, scheduler, placement, settings,
                parameters) -> None:
    """``--seeds K`` and/or several ``--r``: the 3D ensemble (:func:`~collapsecli.core.many_body3d.ensemble.
    ensemble3d`), written as the 2D one (ensemble.csv, ensemble_runs.csv, ensemble.png, metadata.json)."""
    from collapsecli.cli.ensemble_outputs import ensemble_outputs
    from collapsecli.core.many_body3d.ensemble import check_ensemble3d, ensemble3d
    from collapsecli.core.run import Progress

    q = inertia_coefficient(inertia)
    check_ensemble3d(r_values, eta, q, n, nu, placement, seeds=seeds, workers=workers, scheduler=scheduler)
    parameters["I"] = q
    total = len(r_values) * seeds
    heading = f"many-body 3D ensemble: N={n} spheres, eta={eta:g}, q={q:g}, nu={nu:g}, {seeds} runs per r"
    report, figures = ensemble_outputs(heading, heading.replace("many-body 3D ensemble: ", "3D: "))

    def run():
        with session.observer(f"many-body 3D ensemble N={n}", total, unit="runs") as observe:
            started = time.perf_counter()
            return ensemble3d(r_values, eta, q, n, nu, seeds=seeds, seed=seed, settings=settings,
                              placement=placement, workers=workers, scheduler=scheduler,
                              observer=lambda done, tot, member: observe(
                                  Progress("runs", done, tot, "runs", time.perf_counter() - started)))

    run_command(session, run, parameters=parameters, report=report, figures=figures, stdout="ensemble.csv",
                seed=seed, extra_metadata=lambda result: {"dim": 3, "seeds": seeds, "workers": workers,
                                                          "scheduler": scheduler})


class _Outputs:
    """The result as the command writes it: the final state as state.npz above STATE_CSV_MAX_N spheres."""

    def __init__(self, result):
        self._result = result

    def __getattr__(self, name):
        return getattr(self._result, name)

    def tables(self) -> dict:
        tables = self._result.tables()
        if self._result.n > STATE_CSV_MAX_N:
            tables["state.npz"] = tables.pop("state.csv")
        return tables


def _progress_text(p) -> str:
    return f"{p.collisions_per_particle:,.1f} coll/sphere  T_tr {p.t_tr:.3g}  T_rot {p.t_rot:.3g}"


def _report(session: Session, result) -> None:
    p = result.params
    s = result.summary()
    line = result.line
    v = result.verification
    if not result.settings.verify or result.settings.tc > 0:
        verification = s["verification"]
    elif v is None:
        verification = "no trigger to verify"
    else:
        verification = f"{s['verification']} (whole cube in double-double): {v['reason']}"
    rows = [("verdict", result.verdict), ("status", result.status), ("verification", verification),
            ("collisions", f"{result.collisions:,}"), ("collisions per sphere", f"{result.collisions_per_particle:.6g}"),
            ("time", f"{result.time:.6g}"), ("T_tr, T_rot", f"{s['t_tr']:.6g}, {s['t_rot']:.6g}"),
            ("R = T_rot / T_tr (HCS theory R*)", f"{s['ratio']:.4f} ({asymptotic_ratio3d(p):.4f})"),
            ("spheres of the last collisions / chain", f"{line.spheres.size} / {line.chain.size}"),
            ("chain straightness, bend (deg)", f"{line.straightness:.3f}, {line.mean_bend_deg:.1f}"),
            ("chain rms off line / off plane (diameters)", f"{line.line_rms:.3f} / {line.plane_rms:.3f}"),
            ("centre-of-mass drift removals", f"{result.counts['com_drift_removals']}"),
            ("velocity scale (power of 2)", f"{result.counts['velocity_scale']:g}"),
            ("collisions / s", f"{result.collisions_per_second:,.0f}")]
    if result.trigger is not None:
        t = result.trigger
        rows.insert(3, ("criterion trigger (float64)", f"collision {t['collision']:,}, spheres {t['i']} and {t['j']}, "
                                                       f"gap {t['gap']:.3g}"))
    if result.settings.verify and result.verdict_counts:
        c = result.verdict_counts
        rows.insert(3, ("triggers passed: false alarms (spliced) / undecided", f"{c['false_alarm']} / "
                                                                                f"{c['undecided']}"))
    if result.settings.tc > 0:
        rows.append(("TC model: elastic collisions, triggers passed", f"{result.counts['tc_elastic']:,}, "
                                                                      f"{len(result.passed_triggers)}"))
    session.table(f"many-body 3D: N={result.n}, r={p.r:g}, eta={p.eta:g}, q={p.I:g}, nu={result.nu:.4g}", rows)
    session.info(result.message)
    missed = [c for c in result.settings.snapshots if c not in [cpp for cpp, _ in result.snapshots]]
    if missed:
        session.warn(f"--snapshots {', '.join(f'{c:g}' for c in missed)} (collisions per sphere) not taken in this "
                     f"run (the run ended at {result.collisions_per_particle:.6g}, or they were taken before a "
                     "--resume)")
    if session.out is not None:
        io.write_json(session.path("summary.json"), {**s, "passed_triggers_list": result.passed_triggers,
                                                     "verified_triggers": list(result.verified_triggers)})
        session.files.append("summary.json")


def _figures(result):
    from collapsecli.plot import many_body3d as plot3d

    p = result.params
    title = (f"3D: N = {result.n}, r = {p.r:g}, eta = {p.eta:g}, q = {p.I:g}, nu = {result.nu:.3g}: "
             f"{result.verdict}")
    yield "fig6.png", plot3d.configuration_figure3d(result.state, result.line, title=title)
    yield "cooling.png", plot3d.energy_figure3d(result.energy, result.cooling_reference, asymptotic_ratio3d(p),
                                                title=title)
