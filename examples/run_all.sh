#!/bin/sh
# Run every example, one output folder each under ROOT.
#
# usage: examples/run_all.sh [ROOT]             (default ROOT = out; out/smoke in smoke mode)
# env:   COLLAPSE (the command, default collapse), COLLAPSE_SMOKE=1 (every example in seconds),
#        and the knobs of the single examples (TRIALS, SEEDS, MAX_CPP, SEED)
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=out
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then root=out/smoke; fi
root=${1:-$root}

for example in fig2_three_body:fig2 fig3_region:fig3 region_uniform_disk:region_disk fig4_probability:fig4 \
               fig5_theta:fig5 fig6_many_body:fig6 critical_r_ensemble:critical_r paper_numbers:numbers \
               past_collapse_tc:past_collapse three_d_figures:three_d many_body_3d:many_body_3d \
               critical_r_3d:critical_r_3d; do
    script=${example%%:*} folder=${example#*:}
    echo "== $script -> $root/$folder" >&2
    sh "$here/$script.sh" "$root/$folder"
done
