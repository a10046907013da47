#!/bin/sh
# Past the collapse with the TC model (Luding & McNamara 1998): the Fig. 6 gas (1024 disks, nu = 0.22, r = 0.7,
# eta = 0.3, I = 1.5) without TC stops at its confirmed collapse; with a contact duration t_c = 1e-4 (run units:
# R = 1, initial <v_x^2> = 1) it goes on to 1000 collisions per disk through clustering. At chosen moments
# (--snapshots, in collisions per disk) the run measures cluster sizes, the structure factor S(k) and the
# coarse-grained vorticity. Printed: where the plain run collapsed, the TC share, the ratio R = T_rot / T_tr and
# the largest cluster's share at each snapshot.
#
# usage: examples/past_collapse_tc.sh [OUT]     (default OUT = out/past_collapse; out/smoke/past_collapse in smoke mode)
# env:   COLLAPSE        the command (default: collapse)
#        SEED            initial-state seed (default 0)
#        TC              the contact duration (default 1e-4)
#        COLLAPSE_SMOKE  1: N = 128, 30 collisions per disk, snapshots at 5 and 30 (same pipeline)
# files: OUT/plain/ (the run that collapses) and OUT/tc/: energy.csv (with tc_elastic, tc_share), snapshots.csv,
#        clusters.csv, structure_factor.csv, vorticity.csv, snapshot_states.csv, cooling_log.png, ratio.png,
#        snapshots.png, structure_factor.png, summary.json, metadata.json, checkpoint.npz
set -eu
COLLAPSE=${COLLAPSE:-collapse}
root=out
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then root=out/smoke; fi
out=${1:-$root/past_collapse}
n=1024 cpp=1000 snapshots=1,10,30,100,300,1000 seed=${SEED:-0} tc=${TC:-1e-4}
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then n=128 cpp=30 snapshots=5,30; fi

$COLLAPSE many-body --n "$n" --nu 0.22 --r 0.7 --eta 0.3 --I 1.5 --seed "$seed" --max-cpp "$cpp" -q \
    --out "$out/plain"
$COLLAPSE many-body --n "$n" --nu 0.22 --r 0.7 --eta 0.3 --I 1.5 --seed "$seed" --max-cpp "$cpp" -q \
    --tc "$tc" --snapshots "$snapshots" --out "$out/tc"

printf 'plain: '
awk -F': ' '/"(verdict|collisions_per_particle)"/ { gsub(/[",]/, ""); gsub(/^ +/, ""); printf "%s=%s  ", $1, $2 }
            END { print "" }' "$out/plain/summary.json"
printf 'tc: '
awk -F': ' '/"(collisions_per_particle|tc_elastic_share|tc_would_be_collapses)"/ {
               gsub(/[",]/, ""); gsub(/^ +/, ""); printf "%s=%s  ", $1, $2 } END { print "" }' "$out/tc/summary.json"
# snapshots.csv: columns snapshot, collisions, collisions_per_particle, time, t_tr, t_rot, ratio, ...
awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) col[$i] = i; next }
         { printf "snapshot tau=%s: R=%s largest_cluster_share=%s\n", $col["collisions_per_particle"],
           $col["ratio"], $col["largest_cluster_share"] }' "$out/tc/snapshots.csv"
