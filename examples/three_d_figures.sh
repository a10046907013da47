#!/bin/sh
# Spheres (--dim 3, q = 0.4) side by side with disks (2D, the paper's I = 1.5 and the uniform disk I = 0.5):
# collapse probability over a coarse Fig. 4 grid, the theta histogram of spheres (Fig. 5's twin) with the disks'
# at the same points, the 3D Fig. 2 (eigenmode collapse with the out-of-plane ratio |W_c|) and the 3D region
# (with the outline where the out-of-plane pair dominates |u|). The paper computes disks only.
# Default: 1e6 trials at each of 7 x 8 grid points, 3e6 per theta-histogram point (about 3 minutes on two loaded
# cores).
#
# usage: examples/three_d_figures.sh [OUT]     (default OUT = out/three_d; out/smoke/three_d in smoke mode)
# env:   COLLAPSE        the command (default: collapse)
#        TRIALS          trials per (r, eta) grid point (default 1e6)
#        COLLAPSE_SMOKE  1: 2 x 2 grid points and two theta points with 2000 trials each, a coarse region and a
#                        double-double Fig. 2 (same pipeline)
# files: OUT/spheres_vs_disks.csv (p and p_verified with Wilson 95% intervals: spheres, disks I = 1.5, I = 0.5),
#        OUT/{p3d,p2d,p2d_disk}/ (probability runs: probability.csv, fig4_probability{,_verified}.png, ...),
#        OUT/{theta3d,theta2d}/ (fig5_theta.png, theta_hist.csv, ...), OUT/strip3d/ (spheres at r = 0.02,
#        eta = -0.15), OUT/fig2/ (fig2.png, sequence.csv with W_c, ratios.csv), OUT/region/ (fig3_region.png,
#        region.csv with the out-of-plane columns);
#        stdout: the side-by-side table and the most probable theta bin per r, spheres and disks.
#        Re-running continues interrupted probability runs (same counts).
set -eu
COLLAPSE=${COLLAPSE:-collapse}
root=out
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then root=out/smoke; fi
out=${1:-$root/three_d}
r=0.02:0.5:0.08 eta=-1,-0.5,-0.25,0,0.25,0.5,0.75,1 trials=${TRIALS:-1e6} chunk=1e5
theta_r=0.1,0.2,0.3 theta_eta=0.2 theta_trials=3e6
digits=50 region_eta=-1:1:0.01 region_theta=0:180:1
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then
    r=0.02,0.1 eta=0,0.5 trials=2000 chunk=1000 theta_r=0.1,0.2 theta_trials=2000
    digits=dd region_eta=-1:1:0.1 region_theta=0:180:10
fi

# the same grid, seed and chunks for spheres and disks (--resume: a re-run reuses every finished chunk)
grid="--r $r --eta $eta --trials $trials --chunk-size $chunk --seed 0 --resume"
$COLLAPSE probability --dim 3 $grid --out "$out/p3d"
# disks on collapse 0.2.0's random stream, the one docs/three_d.md's table was computed on (same law as the default)
$COLLAPSE probability --I 1.5 $grid --stream disks2d/1 --out "$out/p2d"
$COLLAPSE probability --I 0.5 $grid --stream disks2d/1 --out "$out/p2d_disk"

# Fig. 5's twin: spheres at r = 0.1, 0.2, 0.3 (eta = 0.2, as in Fig. 5), and the paper's disks at the same points
hist="--r $theta_r --eta $theta_eta --trials $theta_trials --chunk-size $chunk --seed 0 --resume"
$COLLAPSE probability --dim 3 $hist --out "$out/theta3d"
$COLLAPSE probability --I 1.5 $hist --stream disks2d/1 --out "$out/theta2d"

# inside the strip where the out-of-plane pair dominates |u| (docs/three_d.md, "Linear theory"): r = 0.02, eta = -0.15
$COLLAPSE probability --dim 3 --r 0.02 --eta -0.15 --trials "$trials" --chunk-size "$chunk" --seed 0 --resume --out "$out/strip3d"

# the 3D Fig. 2: in-plane eigenmode plus the out-of-plane W mode (10%), followed at 50 digits
$COLLAPSE three-body --dim 3 --r 0.1 --eta 0.3 --theta 39.5 --digits "$digits" --out "$out/fig2"
# the 3D region (in-plane region at I = q, dashed where the out-of-plane pair dominates |u|)
$COLLAPSE region --dim 3 --eta "$region_eta" --theta "$region_theta" --out "$out/region"

# side by side: one row per (r, eta), columns by header name (the runs share the grid, so the rows pair up)
awk -F, -v OFS=, '
    FNR == 1 { file++; for (i = 1; i <= NF; i++) c[file, $i] = i; next }
    { key = $c[file, "r"] OFS $c[file, "eta"]
      if (file == 1) order[++n] = key
      row[file, key] = $c[file, "trials"] OFS $c[file, "p"] OFS $c[file, "p_low"] OFS $c[file, "p_high"] OFS \
                       $c[file, "p_verified"] OFS $c[file, "p_verified_low"] OFS $c[file, "p_verified_high"] }
    END {
      printf "r,eta"
      split("3d_q0.4 2d_I1.5 2d_I0.5", tag, " ")
      for (f = 1; f <= 3; f++)
          printf ",trials_%s,p_%s,p_low_%s,p_high_%s,p_verified_%s,p_verified_low_%s,p_verified_high_%s",
                 tag[f], tag[f], tag[f], tag[f], tag[f], tag[f], tag[f]
      printf "\n"
      for (k = 1; k <= n; k++) print order[k], row[1, order[k]], row[2, order[k]], row[3, order[k]]
    }' "$out/p3d/probability.csv" "$out/p2d/probability.csv" "$out/p2d_disk/probability.csv" \
    > "$out/spheres_vs_disks.csv"

echo "p_verified (Wilson 95%): spheres q = 0.4 | disks I = 1.5 | disks I = 0.5"
awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) c[$i] = i; next }
         { printf "r = %-4s eta = %-4s", $1, $2
           split("3d_q0.4 2d_I1.5 2d_I0.5", tag, " ")
           for (f = 1; f <= 3; f++)
               printf " | %.3g (%.3g..%.3g)", $c["p_verified_" tag[f]], $c["p_verified_low_" tag[f]],
                      $c["p_verified_high_" tag[f]]
           printf "\n" }' "$out/spheres_vs_disks.csv"

echo "most probable theta bin per r (eta = $theta_eta; criterion: theta_hist.csv, real: verified real collapses):"
for run in theta3d theta2d; do
    awk -F, -v run="$run" 'NR == 1 { for (i = 1; i <= NF; i++) c[$i] = i; next }
         $c["collapses"] + 0 > best[$c["r"]] + 0 { best[$c["r"]] = $c["collapses"]; bin[$c["r"]] = $c["theta_lo_deg"] "-" $c["theta_hi_deg"] }
         END { for (r in bin) printf "%s r = %s: criterion theta %s deg (%d collapses)\n", run, r, bin[r], best[r] }' \
        "$out/$run/theta_hist.csv" | sort -k3,3n
    # the same 10-degree bins over the trigger angle of the candidates verified real (a tie: the lower bin)
    awk -F, -v run="$run" 'NR == 1 { for (i = 1; i <= NF; i++) c[$i] = i; next }
         $c["verdict"] == "real" { n[$c["r"], int($c["trigger_theta_deg"] / 10)]++; rs[$c["r"]] = 1 }
         END { for (r in rs) { best = 0
                   for (b = 0; b < 18; b++) if (n[r, b] + 0 > best) { best = n[r, b]; bin = b }
                   printf "%s r = %s: real theta %d-%d deg (%d real collapses)\n", run, r, 10 * bin, 10 * bin + 10, best } }' \
        "$out/$run/verification.csv" | sort -k3,3n
done
