#!/bin/sh
# The 3D critical r (issue 25 item 4): the fraction of runs with a verified collapse within MAX_CPP collisions per
# sphere (2000), rough spheres (q = 0.4) in a periodic cube at volume fraction 0.2, every trigger verified over the
# whole cube in double-double:
#   smooth         eta = 1,   N = 1000, r = 0.15 .. 0.5 in steps of 0.05
#   rotating       eta = 0.3, N = 1000, r = 0.3  .. 0.7 in steps of 0.05
#   size_smooth    eta = 1,   N = 4096 at r = SIZE_R_SMOOTH (0.35)   } the N = 1000 points are the smooth and
#   size_rotating  eta = 0.3, N = 4096 at r = SIZE_R_ROTATING (0.5)  } rotating series' own runs
# SEEDS runs per point (default 16; SIZE_SEEDS for N = 4096, default SEEDS); every r sees the same initial states
# (common random numbers). Runs go on past verified false alarms and stop at a verified collapse or at the cap.
# The crossing of 1/2 and its interval: `collapse critical-r` (as in 2D, examples/critical_r_ensemble.sh).
#
# Resumable: each point (series, N, r) is one ensemble in OUT/SERIES/nN_rR/; a point whose ensemble.csv exists is
# skipped, so an interrupted series is continued by running the script again. Wall time per point: OUT/times.txt.
#
# usage: examples/critical_r_3d.sh [OUT]   (default OUT = out/critical_r_3d; out/smoke/critical_r_3d in smoke mode)
# env:   COLLAPSE        the command (default: collapse)
#        SEEDS, SIZE_SEEDS, MAX_CPP, WORKERS (default 2), SERIES (any of "smooth rotating size", size = size_smooth
#        size_rotating; default all),
#        SMOOTH_R, ROTATING_R (the r lists), SIZE_R_SMOOTH, SIZE_R_ROTATING, SIZE_N (default 4096)
#        COLLAPSE_SMOKE  1: N = 64 (size: 128), smooth r = 0.3, 0.5, rotating 0.3, 2 runs per point, 100
#                        collisions per sphere, one worker (the same pipeline)
# files: OUT/SERIES/nN_rR/ensemble_runs.csv, ensemble.csv, ensemble.png, metadata.json; OUT/critical_r.csv,
#        OUT/critical_r.png, OUT/times.txt
set -eu
COLLAPSE=${COLLAPSE:-collapse}
root=out
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then root=out/smoke; fi
out=${1:-$root/critical_r_3d}
seeds=${SEEDS:-16} cpp=${MAX_CPP:-2000} workers=${WORKERS:-2} series=${SERIES:-smooth rotating size}
smooth_r=${SMOOTH_R:-$(seq 0.15 0.05 0.5)} rot_r=${ROTATING_R:-$(seq 0.3 0.05 0.7)}
size_rs=${SIZE_R_SMOOTH:-0.35} size_rr=${SIZE_R_ROTATING:-0.5} size_n=${SIZE_N:-4096} n=1000
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then
    smooth_r="0.3 0.5" rot_r="0.3" size_rs=0.3 size_rr=0.3 size_n=128 n=64 seeds=2 cpp=100 workers=1
fi
size_seeds=${SIZE_SEEDS:-$seeds}
mkdir -p "$out"

point() {  # point SERIES N R ETA SEEDS: one ensemble, skipped if done
    dir="$out/$1/n$2_r$(printf '%.3f' "$3")"
    if [ -f "$dir/ensemble.csv" ]; then return 0; fi
    start=$(date +%s)
    $COLLAPSE many-body --dim 3 --n "$2" --nu 0.2 --r "$3" --eta "$4" --I sphere --seeds "$5" --max-cpp "$cpp" \
        --workers "$workers" --quiet --out "$dir"
    echo "$1 n=$2 r=$3 seeds=$5 wall_s=$(( $(date +%s) - start ))" >> "$out/times.txt"
}

for s in $series; do
    case $s in
        smooth) for r in $smooth_r; do point smooth "$n" "$r" 1 "$seeds"; done ;;
        rotating) for r in $rot_r; do point rotating "$n" "$r" 0.3 "$seeds"; done ;;
        size) point size_smooth "$size_n" "$size_rs" 1 "$size_seeds"
              point size_rotating "$size_n" "$size_rr" 0.3 "$size_seeds" ;;
        size_smooth) point size_smooth "$size_n" "$size_rs" 1 "$size_seeds" ;;
        size_rotating) point size_rotating "$size_n" "$size_rr" 0.3 "$size_seeds" ;;
        *) echo "critical_r_3d.sh: unknown series '$s'" >&2; exit 2 ;;
    esac
done

# the fractions, the critical r of each series and the figure, from every point's ensemble_runs.csv
$COLLAPSE critical-r "$out"
