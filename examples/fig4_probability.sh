#!/bin/sh
# Fig. 4 of Schorghofer & Zhou (1996): collapse probability of three random disks over (r, eta), I = 1.5,
# one grey level per decade of p (separation criterion, gap 1e-12).
# Default: the paper's 1e7 trials per point (about 10 minutes on two cores); TRIALS=1e6 takes about a minute.
#
# usage: examples/fig4_probability.sh [OUT]     (default OUT = out/fig4; out/smoke/fig4 in smoke mode)
# env:   COLLAPSE        the command (default: collapse)
#        TRIALS          trials per (r, eta) point (default 1e7, as in the paper)
#        COLLAPSE_SMOKE  1: 2 x 3 points with 2000 trials each (same pipeline)
# files: OUT/fig4_probability.png, fig4_probability_verified.png (criterion and verified side by side),
#        probability.csv, verification.csv (every candidate verified), theta_hist.csv, collisions_hist.csv, fig5_theta.png,
#        checkpoint.jsonl, metadata.json. Re-running continues an interrupted run (same counts).
set -eu
COLLAPSE=${COLLAPSE:-collapse}
root=out
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then root=out/smoke; fi
out=${1:-$root/fig4}
r=0.02:0.5:0.04 eta=-1:1:0.1 trials=${TRIALS:-1e7} chunk=1e5
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then r=0.02,0.1 eta=0,0.5,1 trials=2000 chunk=1000; fi

# --resume: a re-run (or a run after an interruption) reuses every finished chunk of OUT/checkpoint.jsonl
$COLLAPSE probability --r "$r" --eta "$eta" --I 1.5 --trials "$trials" --chunk-size "$chunk" --seed 0 --resume --out "$out"
