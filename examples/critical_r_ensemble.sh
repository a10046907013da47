#!/bin/sh
# Sec. V of Schorghofer & Zhou (1996): the critical restitution of many-body collapse. K runs of 1024 disks
# (area fraction 0.22) at each r, rotating (eta = 0.3, I = 1.5) and nonrotating (eta = 1); the fraction of
# runs with a verified collapse within MAX_CPP collisions per disk (counted from ensemble_runs.csv; runs go on past
# verified false alarms, so this is the answer, not a bracket). The paper: about 0.62 without
# rotation (McNamara & Young), collapse up to r = 0.75 with rotation. Every r sees the same K initial
# states (common random numbers). The answer depends on the cap: a longer run can still collapse.
# Printed per series: the runs with a verified collapse per r and, beside them, the runs in which the float64
# criterion confirmed a trigger (column criterion_verdict), the largest r with a collapse, where the collapse
# fraction falls below 1/2, and the median straightness of the collapse lines at r <= 0.6 (end-to-end / contour
# length; 1 = straight). Runs left undecided (a work cap, a cut-short run) are counted apart.
#
# usage: examples/critical_r_ensemble.sh [OUT]  (default OUT = out/critical_r; out/smoke/critical_r in smoke mode)
# env:   COLLAPSE        the command (default: collapse)
#        SEEDS           runs per r (default 8); MAX_CPP cap on collisions per disk (default 2000)
#        COLLAPSE_SMOKE  1: N = 64, r = 0.5,0.8, 2 runs per r, at most 200 collisions per disk (same pipeline)
# files: OUT/rotating/ and OUT/nonrotating/: ensemble_runs.csv (one row per run: r, member, status, verdict,
#        collisions_per_particle, straightness, ...), ensemble.csv and ensemble.png (the fraction over the
#        runs decided before the cap), metadata.json
set -eu
COLLAPSE=${COLLAPSE:-collapse}
root=out
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then root=out/smoke; fi
out=${1:-$root/critical_r}
n=1024 r=0.5:0.85:0.025 seeds=${SEEDS:-8} cpp=${MAX_CPP:-2000}
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then n=64 r=0.5,0.8 seeds=2 cpp=200; fi

$COLLAPSE many-body --n "$n" --nu 0.22 --r "$r" --eta 0.3 --I 1.5 --seeds "$seeds" --max-cpp "$cpp" --out "$out/rotating"
$COLLAPSE many-body --n "$n" --nu 0.22 --r "$r" --eta 1 --seeds "$seeds" --max-cpp "$cpp" --out "$out/nonrotating"

# Counted from ensemble_runs.csv (one row per run): a run that reached the cap counts as "no collapse within the
# cap", as in ensemble.csv (its fraction column; runs stopped otherwise are left out there as undecided).
for run in rotating nonrotating; do
    awk -F, -v run="$run" 'NR == 1 { for (i = 1; i <= NF; i++) c[$i] = i; next }
        { r = $c["r"]; if (!(r in n)) order[++k] = r
          if ($c["verdict"] == "undecided") { open_[r]++; next }
          n[r]++; if ($c["verdict"] == "verified collapse" || $c["verdict"] == "confirmed collapse") hit[r]++
          if ("criterion_verdict" in c && $c["criterion_verdict"] == "confirmed collapse") crit[r]++ }
        END {
            printf "%s: runs collapsing within the cap, per r:", run
            for (i = 1; i <= k; i++) {
                r = order[i]; f = (n[r] ? hit[r] / n[r] : 0); printf " %s:%d/%d", r, hit[r], n[r]
                if (hit[r] > 0) top = r
                if (f >= 0.5) half = r; else if (below == "" && half != "") below = r
            }
            printf "\n%s: criterion (float64, not verified) confirmed a trigger:", run
            for (i = 1; i <= k; i++) printf " %s:%d", order[i], crit[order[i]]
            printf "\n%s: undecided (counted apart):", run
            for (i = 1; i <= k; i++) printf " %s:%d", order[i], open_[order[i]]
            printf "\n%s: largest r with a collapse: %s; fraction >= 1/2 up to r = %s, below 1/2 from r = %s\n",
                   run, (top == "" ? "none" : top), (half == "" ? "none" : half), (below == "" ? "none" : below)
        }' "$out/$run/ensemble_runs.csv"
    # like with like: the collapses at r <= 0.6, where both series collapse in (nearly) every run at the default size
    awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) c[$i] = i; next }
        ($c["verdict"] == "verified collapse" || $c["verdict"] == "confirmed collapse") && $c["r"] <= 0.6 { print $c["straightness"] }' "$out/$run/ensemble_runs.csv" |
        sort -n | awk -v run="$run" '{ a[NR] = $1 } END { if (NR) printf "%s: median line straightness of the %d collapses at r <= 0.6: %.3f\n", run, NR, (NR % 2 ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2) }'
done
