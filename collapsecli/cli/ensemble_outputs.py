"""What an ensemble of ``collapse many-body`` writes besides its tables, shared by 2D and 3D (``--dim 3``): the report
(the fraction per r, the criterion beside it, the message) and ``ensemble.png``; the ranges of --seeds and
--workers."""

from __future__ import annotations

#: Allowed --seeds (runs per r) and --workers.
SEEDS_RANGE = (1, 10**6)
WORKERS_RANGE = (1, 1024)


def ensemble_outputs(heading: str, title: str):
    """The report and figures of an ensemble (2D and 3D): the table per r, the criterion beside it, the message;
    ensemble.png."""
    def report(session, result):
        cols = result.columns()
        verified = result.outcome == "verified"
        rows = [(f"{r:g}", int(k), int(c), int(cap), int(u), f"{f:.3f} +- {e:.3f}", f"[{lo:.3f}, {hi:.3f}]")
                for r, k, c, cap, u, f, e, lo, hi in zip(result.r, result.runs, result.collapsed, result.capped,
                                                         result.undecided, result.fraction, result.stderr,
                                                         result.ci_low, result.ci_high)]
        what = "verified collapses (extended precision)" if verified else "confirmed collapses (float64 criterion)"
        session.table(f"{heading} (fraction of {what} within the collision cap, over decided runs)",
                      rows, header=("r", "decided", "collapsed", "capped", "undecided", "fraction", "95% interval"))
        if verified:
            crows = [(f"{r:g}", int(c), f"{f:.3f}", f"[{lo:.3f}, {hi:.3f}]", int(fa), int(u))
                     for r, c, f, lo, hi, fa, u in zip(result.r, cols["criterion_collapsed"],
                                                       cols["criterion_fraction"], cols["criterion_ci95_low"],
                                                       cols["criterion_ci95_high"], cols["passed_false_alarms"],
                                                       cols["passed_undecided"])]
            session.table("the criterion beside it (float64 separation test, not verified), and the triggers the "
                          "runs went on past", crows, header=("r", "criterion confirmed", "criterion fraction",
                                                              "95% interval", "verified false alarms",
                                                              "undecided triggers"))
        session.info(result.message)

    def figures(result):
        from collapsecli.plot import many_body as plot_mb

        yield "ensemble.png", plot_mb.ensemble_figure(result, title=title)

    return report, figures
