#!/bin/sh
# Fig. 2 of Schorghofer & Zhou (1996): three disks collapsing on the dominant eigenmode of the linear
# recursion (r = 0.1, eta = 0.05, theta = 84.8 deg, I = 1.5). The measured per-collision ratios of
# |V^c|, |u x n|, t_i and d_i are printed next to the theory's lambda, lambda, r/lambda^2, r/lambda.
#
# usage: examples/fig2_three_body.sh [OUT]      (default OUT = out/fig2; out/smoke/fig2 in smoke mode)
# env:   COLLAPSE        the command (default: collapse)
#        COLLAPSE_SMOKE  1: a shallower collapse (threshold 1e-20 instead of 1e-40), same pipeline
# files: OUT/fig2.png, sequence.csv, ratios.csv, summary.json, metadata.json;
#        OUT/float64/ the same run in float64 (stops at the default threshold 1e-12)
set -eu
COLLAPSE=${COLLAPSE:-collapse}
root=out
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then root=out/smoke; fi
out=${1:-$root/fig2}
gap=1e-40
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then gap=1e-20; fi

# mpmath with just enough digits for the threshold (--digits auto): follows the collapse to gaps of 1e-40
$COLLAPSE three-body --r 0.1 --eta 0.05 --I 1.5 --theta 84.8 --gap "$gap" --digits auto --out "$out"
# the same scene in float64 (numba kernel): about 14 collisions before the 1e-12 criterion fires
$COLLAPSE three-body --r 0.1 --eta 0.05 --I 1.5 --theta 84.8 --out "$out/float64" --quiet

echo "Fig. 2 ratios per collision (measured, theory):"
cat "$out/ratios.csv"
