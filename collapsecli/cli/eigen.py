"""``collapse eigen``: the linear three-body theory at given (r, eta, I, theta) (paper Sec. III)."""

from __future__ import annotations

import math
from typing import Annotated, Optional

import typer

from collapsecli.cli.common import (DEFAULT_INERTIA, DimOption, FormatOption, OutputFormat, QuietOption, Session,
                                    VerboseOption, dim_value, grid_values, inertia_values)
from collapsecli.core import linear_recursion as lr
from collapsecli.core import linear_recursion_3d as l3
from collapsecli.core.errors import ParameterError

#: Most (r, eta, I, theta) combinations per call: each point keeps its matrix, eigen-decomposition and a table
#: row (~7 kB in all, measured 1.3 GB peak for 1.8e5 points), so 1e5 points stays below ~1 GB.
MAX_POINTS = 100_000

_TEXT = """Recursion matrix, eigenvalues and collapse verdict of the linear (flat-surface) three-body theory.

State (V^c, U^c, V^s, U^s): normal components of the collider's and spectator's relative contact velocities
and their projections onto the other pair's normal. Collapse is possible iff the eigenvalue of largest modulus
is real, unique in modulus, in (0, 1) and lambda^3 > r; then |V| ~ lambda^i, t_i ~ (r/lambda^2)^i and
d_i ~ (r/lambda)^i. At eta = 1 the decoupled tangential modes +-1 are dropped (only k+- of eq. 10 count); at
theta = 0 all four eigenvalues count (the theta -> 0+ limit). Near eta = 1 the first-order eigenvalues near +-1
and the critical angle of the corrected eq. (11) are shown.

--dim 3: three spheres with vector spins (moment q m R^2, --I is q; default sphere, 0.4). The map splits
exactly into the paper's in-plane 4x4 with I := q, which gives the verdict, and an out-of-plane 2x2 on W = u.z,
lambda^2 - a lambda - eta = 0 with a = -(1 - eta)(q - cos theta)/(2(1 + q)). Both blocks are shown, and whether the
out-of-plane pair dominates |u| (its modulus above every in-plane one). CSV/JSON add dim, out_of_plane_a,
lambda_out_of_plane (in CSV as lambda_out_of_plane_re, _im, _abs; _im > 0 for a complex pair) and
out_of_plane_dominant.

Every option takes a value, a list a,b,c or an inclusive range START:STOP:STEP (e.g. --theta 0:120:5); all
combinations are analysed and printed as a table. --format csv|json writes the data to stdout (one row per
point); the rich summary goes to stderr.
"""
# one paragraph per blank-line block (typer re-wraps them to the terminal)
HELP = "\n\n".join(" ".join(block.split()) for block in _TEXT.split("\n\n"))

RValues = Annotated[str, typer.Option("--r", help="Normal restitution r in [0, 1]: value, list or range.")]
EtaValues = Annotated[str, typer.Option("--eta", help="Tangential restitution eta in [-1, 1] (1: smooth).")]
ThetaValues = Annotated[str, typer.Option("--theta", help="Angle theta in degrees at the central disk, 0 = "
                                          "collinear; 0..120 geometric, up to 180 as a formal continuation.")]
IValues = Annotated[Optional[str], typer.Option(
    "--I", show_default=False, help="Moment of inertia about the centre / (m R^2), > 0, or a body name: paper (1.5, "
    "the paper's value), disk (0.5), sphere (0.4), ring (1.0); numbers may be a list or range. Default: 1.5 with "
    "--dim 2, sphere (0.4) with --dim 3 (q of the spheres).")]


def eigen_command(
    r: RValues = "0.1",
    eta: EtaValues = "0.05",
    theta: ThetaValues = "84.8",
    inertia: IValues = None,
    dim: DimOption = "2",
    fmt: FormatOption = OutputFormat.table,
    quiet: QuietOption = False,
    verbose: VerboseOption = False,
):
    dim = dim_value(dim)
    inertia = DEFAULT_INERTIA[dim] if inertia is None else inertia
    axes = {"r": grid_values(r, "r"), "eta": grid_values(eta, "eta"), "I": inertia_values(inertia),
            "theta": grid_values(theta, "theta")}
    total = math.prod(len(v) for v in axes.values())
    if total > MAX_POINTS:
        raise ParameterError(max(axes, key=lambda k: len(axes[k])), f"{total:,} combinations",
                             f"at most {MAX_POINTS:,} combinations of --r, --eta, --I, --theta",
                             "for a grid over (eta, theta) use `collapse region`")
    session = Session("eigen", fmt=fmt, quiet=quiet, verbose=verbose)
    if dim == 3:
        analyses = l3.analyse_points_3d(axes["r"], axes["eta"], axes["I"], axes["theta"])
        record = l3.analysis_record_3d
        if len(analyses) == 1:
            _show_one_3d(session, analyses[0])
        else:
            _show_many(session, analyses)
    else:
        analyses = lr.analyse_points(axes["r"], axes["eta"], axes["I"], axes["theta"])
        record = lr.analysis_record
        if len(analyses) == 1:
            _show_one(session, analyses[0])
        else:
            _show_many(session, analyses)
    # stdout: one JSON object for one point (a list for several); CSV always one row per point, same columns,
    # so a pipeline reads one point and a range alike
    if fmt is OutputFormat.json:
        records = [record(a) for a in analyses]
        session.emit_object(records)  # always a list (one record per point), like probability
    elif fmt is OutputFormat.csv:
        records = [record(a, flat=True) for a in analyses]
        session.emit({name: [rec[name] for rec in records] for name in records[0]})


def _z(z: complex) -> str:
    if z.imag == 0.0:
        return f"{z.real:+.12g}"
    return f"{z.real:+.12g} {'+' if z.imag >= 0 else '-'} {abs(z.imag):.12g}i"


def _g(x: float) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.12g}"


def _show_one(session: Session, a: lr.LinearAnalysis) -> None:
    session.table(f"recursion matrix  r={a.r:g} eta={a.eta:g} I={a.I:g} theta={a.theta_deg:g} deg",
                  *_matrix_rows(a.matrix, ("V^c", "U^c", "V^s", "U^s")))
    session.table("linear theory", _summary_rows(session, a) + [("note", note) for note in a.notes])


def _matrix_rows(matrix, names) -> tuple:
    n = len(names)
    return [(names[i], *(f"{matrix[i, j]:+.10g}" for j in range(n))) for i in range(n)], ("row", *names)


def _summary_rows(session: Session, a: lr.LinearAnalysis, title: str = "eigenvalues (by modulus)") -> list:
    """Prints the eigenvalue table of ``a``; returns the summary rows (verdict, ratios, eigenvector, ...)."""
    rec = lr.analysis_record(a)
    rows = [(k + 1, _z(complex(e["re"], e["im"])), f"{e['abs']:.12g}", "real" if e["real"] else "complex",
             "yes" if e["counted"] else "no (decoupled +-1 mode)") for k, e in enumerate(rec["eigenvalues"])]
    session.table(title, rows, header=("#", "lambda", "|lambda|", "kind", "counted"))
    verdict_colour = "green" if a.collapse_possible else "red"
    vec = a.eigenvector
    vec_text = ", ".join(f"{x:+.6g}" for x in vec) if vec.dtype == float else ", ".join(_z(complex(x)) for x in vec)
    summary = [
        ("verdict", f"[{verdict_colour}]{a.reason}[/{verdict_colour}]"),
        ("dominant eigenvalue", _z(a.dominant)),
        ("lambda (|V|, |U| per collision)", _g(a.velocity_ratio)),
        ("r/lambda^2 (t_i per collision)", _g(a.time_ratio)),
        ("r/lambda (d_i per collision)", _g(a.distance_ratio)),
        ("dominant eigenvector (V^c, U^c, V^s, U^s)", vec_text),
    ]
    if a.eta == 1.0:
        kp, km = a.counted
        summary.append(("k+, k- (eq. 10)", f"{_z(kp)}, {_z(km)}"))
    if 0.0 < 1.0 - a.eta <= lr.PERTURBATIVE_RANGE:
        plus, minus = rec["perturbative_lambda_plus"], rec["perturbative_lambda_minus"]
        summary.append(("first order near +-1: lambda+, lambda-", f"{plus:.10g}, {minus:.10g}"))
    if 1.0 - a.eta <= lr.PERTURBATIVE_RANGE:
        crit = lr.critical_angle(a.I)
        summary.append(("critical angle, corrected eq. (11)",
                        "none (I <= 1)" if crit is None else f"{crit:.4f} deg (eta -> 1: collapse needs theta above)"))
    return summary


def _show_one_3d(session: Session, a: l3.LinearAnalysis3D) -> None:
    """Both blocks of the 3D map, the in-plane verdict and whether the out-of-plane pair dominates |u|."""
    inner = a.in_plane
    session.table(f"in-plane block (I := q)  r={a.r:g} eta={a.eta:g} q={a.q:g} theta={a.theta_deg:g} deg",
                  *_matrix_rows(inner.matrix, ("V^c", "U^c", "V^s", "U^s")))
    summary = _summary_rows(session, inner, "in-plane eigenvalues (by modulus)")
    session.table("out-of-plane block (W = u.z)", *_matrix_rows(a.out_of_plane_matrix, ("W^c", "W^s")))
    session.table("out-of-plane eigenvalues (by modulus)",
                  [(k + 1, _z(complex(z)), f"{abs(z):.12g}", "real" if z.imag == 0.0 else "complex")
                   for k, z in enumerate(a.out_of_plane_eigenvalues)], header=("#", "lambda", "|lambda|", "kind"))
    lam = a.lambda_out_of_plane
    summary.insert(1, ("verdict from", "the in-plane block (normal velocities live there alone)"))
    summary += [("out-of-plane: lambda^2 - a lambda - eta = 0", f"a = {a.out_of_plane_a:+.12g}"),
                ("out-of-plane eigenvalue (dominant)", f"{_z(lam)}  (|lambda| = {abs(lam):.12g}, "
                 f"{'real' if lam.imag == 0.0 else 'complex'})"),
                ("out-of-plane pair dominates |u|",
                 f"yes: |W| decays as {abs(lam):.6g}^i, slower than the in-plane {a.in_plane_max_modulus:.6g}^i"
                 if a.out_of_plane_dominant else
                 f"no (|lambda| {abs(lam):.6g} <= in-plane {a.in_plane_max_modulus:.6g})")]
    session.table("linear theory, 3D spheres", summary + [("note", note) for note in a.notes])


#: Short verdicts for the multi-point table.
SHORT = {lr.POSSIBLE: "collapse", lr.COMPLEX: "complex", lr.NEGATIVE: "negative", lr.TIE: "tie",
         lr.CUBE: "l^3<=r", lr.NOT_BELOW_ONE: ">=1", lr.ZERO: "zero"}


def _s(x: float) -> str:
    return "-" if math.isnan(x) else f"{x:.5g}"


def _zs(z: complex) -> str:
    return f"{z.real:+.5g}" if z.imag == 0.0 else f"{z.real:+.3g}{z.imag:+.3g}i"


def _show_many(session: Session, analyses) -> None:
    """One row per point; in 3D (LinearAnalysis3D) the ratios r/l^2, r/l give way to |lambda_out| ('c': complex)
    and whether the out-of-plane pair dominates |u|."""
    three_d = isinstance(analyses[0], l3.LinearAnalysis3D)
    rows = []
    for point in analyses:
        a = point.in_plane if three_d else point
        second = abs(a.counted[1]) if len(a.counted) > 1 else math.nan
        row = (f"{a.r:g}", f"{a.eta:g}", f"{a.I:g}", f"{a.theta_deg:g}", _zs(a.dominant), _s(second),
               SHORT[a.code], _s(a.velocity_ratio))
        if three_d:
            lam = point.lambda_out_of_plane
            row += (_s(abs(lam)) + ("c" if lam.imag != 0.0 else ""), "yes" if point.out_of_plane_dominant else "no")
        else:
            row += (_s(a.time_ratio), _s(a.distance_ratio))
        rows.append(row)
    if not session.quiet:  # compact: fits 80 columns
        from rich import box
        from rich.table import Table

        title = "linear theory, 3D spheres (I = q)" if three_d else "linear theory"
        table = Table(title=f"{title} ({len(analyses)} points)", title_justify="left", box=box.SIMPLE_HEAD,
                      padding=(0, 0), pad_edge=False)
        last = ("|out|", "W>") if three_d else ("r/l^2", "r/l")
        for name in ("r", "eta", "I", "theta", "dominant", "|2nd|", "verdict", "lambda") + last:
            table.add_column(name, no_wrap=True)
        for row in rows:
            table.add_row(*row)
        session.console.print(table)
    notes = sorted({n for a in analyses for n in a.notes})
    for note in notes:
        session.info(f"note: {note}")


eigen_command.__doc__ = HELP

