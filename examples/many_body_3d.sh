#!/bin/sh
# The rough-sphere gas in 3D (issue 25; docs/many_body_3d.md): the three reference runs and a collapse.
#   elastic:  N = 4096 smooth elastic spheres at nu = 0.2, 2e6 collisions (energy conserved, Enskog-CS rate)
#   rough:    the same, perfectly rough (r = 1, eta = -1): equipartition R = 1
#   cooling:  r = 0.9, eta = 0, nu = 0.1, N = 4096, 40 collisions per sphere: R against R* = 0.5738
#   collapse: N = 1000, r = 0.3, smooth: the criterion trigger verified (whole cube in double-double), the chain
# Printed per run: status, verdict, T_tr, T_rot, R, collisions per sphere and the chain's shape.
#
# usage: examples/many_body_3d.sh [OUT]         (default OUT = out/many_body_3d; out/smoke/... in smoke mode)
# env:   COLLAPSE        the command (default: collapse)
#        COLLAPSE_SMOKE  1: N = 256, a few collisions per sphere (same pipeline)
# files: OUT/elastic, OUT/rough, OUT/cooling, OUT/collapse: fig6.png, cooling.png, state.csv, events.csv,
#        energy.csv, summary.json, checkpoint.npz, metadata.json
set -eu
COLLAPSE=${COLLAPSE:-collapse}
root=out
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then root=out/smoke; fi
out=${1:-$root/many_body_3d}
n=4096 elastic=2000000 cool=40 nc=1000 ccpp=2000
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then n=256 elastic=2000 cool=4 nc=256 ccpp=20; fi

$COLLAPSE many-body --dim 3 --n "$n" --r 1 --eta 1 --max-collisions "$elastic" --max-cpp 0 --no-rescale \
    --out "$out/elastic" --quiet
$COLLAPSE many-body --dim 3 --n "$n" --r 1 --eta -1 --max-collisions "$elastic" --max-cpp 0 --no-rescale \
    --out "$out/rough" --quiet
$COLLAPSE many-body --dim 3 --n "$n" --nu 0.1 --r 0.9 --eta 0 --max-cpp "$cool" --out "$out/cooling" --quiet
$COLLAPSE many-body --dim 3 --n "$nc" --r 0.3 --eta 1 --max-cpp "$ccpp" --out "$out/collapse" --quiet

for run in elastic rough cooling collapse; do
    printf '%s: ' "$run"
    awk -F': ' '/"(status|verdict|verified|collisions_per_particle|t_tr|t_rot|ratio|ratio_hcs_theory|line_spheres|line_straightness|line_plane_rms_diameters)"/ {
                   gsub(/[",]/, ""); gsub(/^ +/, ""); printf "%s=%s  ", $1, $2 } END { print "" }' "$out/$run/summary.json"
done
