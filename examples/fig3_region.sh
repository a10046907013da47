#!/bin/sh
# Fig. 3 of Schorghofer & Zhou (1996): where collapse is possible in the linear theory, I = 1.5.
# Every interval of r in [0, 1] on a grid of (eta, theta); theta beyond 120 deg is a formal continuation.
# The summary (stderr) shows the critical angle 40.5 deg (corrected eq. 11) and the nonrotating
# threshold 9 - 4 sqrt(5) = 0.0557 at theta = 0.
#
# usage: examples/fig3_region.sh [OUT]          (default OUT = out/fig3; out/smoke/fig3 in smoke mode)
# env:   COLLAPSE        the command (default: collapse)
#        COLLAPSE_SMOKE  1: a 21 x 19 grid with a coarse scan instead of 201 x 181 (same pipeline)
# files: OUT/fig3_region.png, region.csv, metadata.json
set -eu
COLLAPSE=${COLLAPSE:-collapse}
root=out
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then root=out/smoke; fi
out=${1:-$root/fig3}
eta=-1:1:0.01 theta=0:180:1 scan=200
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then eta=-1:1:0.1 theta=0:180:10 scan=50; fi

$COLLAPSE region --I 1.5 --eta "$eta" --theta "$theta" --scan "$scan" --out "$out"
