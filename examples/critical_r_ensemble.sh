#!/bin/sh
# Sec. V of Schorghofer & Zhou (1996): the critical restitution of many-body collapse, verified. The fraction of
# runs with a verified collapse within MAX_CPP collisions per disk (2000), at area fraction 0.22, I = 1.5:
#   rotating     eta = 0.3, N = 1024, r = 0.5 .. 0.85 in steps of 0.025
#   nonrotating  eta = 1,   N = 1024, r = 0.5 .. 0.7  in steps of 0.025
#   size         eta = 0.3, N = 256, 1024, 4096, 16384 at r = 0.6 and 0.7 (the N = 1024 points are the rotating
#                series' own runs)
# SEEDS runs per point (default 16); every r sees the same SEEDS initial states (common random numbers). Runs go on
# past verified false alarms and stop at a verified collapse or at the cap, so the fraction is the answer, not a
# bracket. The critical r is where the fraction crosses 1/2 (linear between the two r values around the crossing;
# its interval where the 95% Wilson band crosses 1/2), printed and drawn by `collapse critical-r`.
#
# Resumable: each point (series, N, r) is one ensemble written to OUT/SERIES/nN_rR/; a point whose ensemble.csv
# exists is skipped, so an interrupted series is continued by running the script again. The wall time of each
# point goes to OUT/times.txt; its verification time is the sum of the column verify_wall_time of its runs.
#
# usage: examples/critical_r_ensemble.sh [OUT]   (default OUT = out/critical_r; out/smoke/critical_r in smoke mode)
# env:   COLLAPSE        the command (default: collapse)
#        SEEDS           runs per point (default 16); MAX_CPP cap on collisions per disk (default 2000)
#        WORKERS         worker processes per ensemble (default 2)
#        SERIES          which series, any of "rotating nonrotating size" (default: all three)
#        COLLAPSE_SMOKE  1: N = 64 (size: 64, 128), r = 0.5, 0.8 (nonrotating 0.5, 0.6; size 0.6, 0.7), 2 runs per
#                        point, at most 200 collisions per disk (same pipeline)
# files: OUT/SERIES/nN_rR/ensemble_runs.csv, ensemble.csv, ensemble.png, metadata.json (one point each);
#        OUT/critical_r.csv (one row per series, N and r: runs, verified collapses, fraction, Wilson interval,
#        frozen and undecided runs counted apart), OUT/critical_r.png, OUT/times.txt
set -eu
COLLAPSE=${COLLAPSE:-collapse}
root=out
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then root=out/smoke; fi
out=${1:-$root/critical_r}
seeds=${SEEDS:-16} cpp=${MAX_CPP:-2000} workers=${WORKERS:-2} series=${SERIES:-rotating nonrotating size}
rot_r=$(seq 0.5 0.025 0.85) non_r=$(seq 0.5 0.025 0.7) size_n="256 4096 16384" size_r="0.6 0.7" n=1024
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then
    rot_r="0.5 0.8" non_r="0.5 0.6" size_n="128" size_r="0.6 0.7" n=64 seeds=2 cpp=200
fi
mkdir -p "$out"

point() {  # point SERIES N R ETA: one ensemble, skipped if done
    dir="$out/$1/n$2_r$(printf '%.3f' "$3")"
    if [ -f "$dir/ensemble.csv" ]; then return 0; fi
    start=$(date +%s)
    $COLLAPSE many-body --n "$2" --nu 0.22 --r "$3" --eta "$4" --I 1.5 --seeds "$seeds" --max-cpp "$cpp" \
        --workers "$workers" --out "$dir"
    echo "$1 n=$2 r=$3 seeds=$seeds wall_s=$(( $(date +%s) - start ))" >> "$out/times.txt"
}

for s in $series; do
    case $s in
        rotating) for r in $rot_r; do point rotating "$n" "$r" 0.3; done ;;
        nonrotating) for r in $non_r; do point nonrotating "$n" "$r" 1; done ;;
        size) for nn in $size_n; do for r in $size_r; do point size "$nn" "$r" 0.3; done; done ;;
        *) echo "critical_r_ensemble.sh: unknown series '$s'" >&2; exit 2 ;;
    esac
done

# the fractions, the critical r of each series and the figure, from every point's ensemble_runs.csv
$COLLAPSE critical-r "$out"
