#!/bin/sh
# Fig. 5 of Schorghofer & Zhou (1996): collapse probability against the collapse angle theta (bins of
# 10 deg) for several r at eta = 0.2, I = 1.5. The most probable theta is well away from 0 deg.
# Default: the paper's 1e7 trials per r (about a minute on two cores).
#
# usage: examples/fig5_theta.sh [OUT]           (default OUT = out/fig5; out/smoke/fig5 in smoke mode)
# env:   COLLAPSE        the command (default: collapse)
#        TRIALS          trials per r (default 1e7, as in the paper)
#        COLLAPSE_SMOKE  1: two r values with 5000 trials each (same pipeline)
# files: OUT/fig5_theta.png (real collapses and false alarms apart), theta_hist.csv, probability.csv,
#        verification.csv, metadata.json, ...;
#        stdout: the most populated theta bin per r
set -eu
COLLAPSE=${COLLAPSE:-collapse}
root=out
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then root=out/smoke; fi
out=${1:-$root/fig5}
r=0.02,0.05,0.1,0.15 trials=${TRIALS:-1e7} chunk=1e5
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then r=0.02,0.1 trials=5000 chunk=2500; fi

# --resume: a re-run (or a run after an interruption) reuses every finished chunk of OUT/checkpoint.jsonl
$COLLAPSE probability --r "$r" --eta 0.2 --I 1.5 --trials "$trials" --chunk-size "$chunk" --seed 0 --resume --out "$out"

echo "most probable theta bin per r (eta = 0.2):"
awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) c[$i] = i; next }
         $c["collapses"] + 0 > best[$c["r"]] + 0 { best[$c["r"]] = $c["collapses"]; bin[$c["r"]] = $c["theta_lo_deg"] "-" $c["theta_hi_deg"] }
         END { for (r in bin) printf "r = %s: theta %s deg (%d collapses)\n", r, bin[r], best[r] }' "$out/theta_hist.csv" | sort -k3,3n
