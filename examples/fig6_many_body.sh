#!/bin/sh
# Fig. 6 of Schorghofer & Zhou (1996): 1024 disks in a periodic box at area fraction 0.22, run until a trigger of
# the separation criterion (gap 1e-12) is verified a collapse (the whole box continued in double-double; verified
# false alarms are passed over and the run goes on from the verified state). A few seconds per run.
#   rotating:    r = 0.7, eta = 0.3, I = 1.5 -> the collapsing disks form a wiggled line
#   nonrotating: r = 0.6, eta = 1 (smooth)   -> a straight line (the paper's inset)
# The filled disks are those of the last 200 collisions. Printed: the collapse line's straightness
# (end-to-end / contour length, 1 = straight), its transverse rms (disk diameters) and mean bend angle.
#
# usage: examples/fig6_many_body.sh [OUT]       (default OUT = out/fig6; out/smoke/fig6 in smoke mode)
# env:   COLLAPSE        the command (default: collapse)
#        SEED            initial-state seed (default 0)
#        COLLAPSE_SMOKE  1: N = 128 and at most 300 collisions per disk (same pipeline)
# files: OUT/rotating/ and OUT/nonrotating/: fig6.png, cooling.png, state.csv, events.csv, energy.csv,
#        summary.json, checkpoint.npz (continue a capped run with collapse many-body --resume --out DIR), metadata.json
set -eu
COLLAPSE=${COLLAPSE:-collapse}
root=out
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then root=out/smoke; fi
out=${1:-$root/fig6}
n=1024 cpp=100000 seed=${SEED:-0}
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then n=128 cpp=300; fi

$COLLAPSE many-body --n "$n" --nu 0.22 --r 0.7 --eta 0.3 --I 1.5 --seed "$seed" --max-cpp "$cpp" --out "$out/rotating"
$COLLAPSE many-body --n "$n" --nu 0.22 --r 0.6 --eta 1 --seed "$seed" --max-cpp "$cpp" --out "$out/nonrotating"

for run in rotating nonrotating; do
    printf '%s: ' "$run"
    # summary.json is flat JSON written one "key": value per line
    awk -F': ' '/"(verdict|collisions_per_particle|line_disks|line_straightness|line_transverse_rms_diameters|line_mean_bend_deg)"/ {
                   gsub(/[",]/, ""); gsub(/^ +/, ""); printf "%s=%s  ", $1, $2 } END { print "" }' "$out/$run/summary.json"
done
