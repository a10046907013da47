#!/bin/sh
# The collapse region of Fig. 3 for a physical uniform disk, I = 0.5 (moment about the centre), beside the
# paper's I = 1.5 on the same grid. The paper's equations need the centre moment; its figures use 1.5
# (DESIGN.md erratum 3). For I <= 1 there is no critical angle: the summary says "none".
#
# usage: examples/region_uniform_disk.sh [OUT]  (default OUT = out/region_disk; out/smoke/region_disk in smoke mode)
# env:   COLLAPSE        the command (default: collapse)
#        COLLAPSE_SMOKE  1: a 21 x 19 grid with a coarse scan instead of 201 x 181 (same pipeline)
# files: OUT/I0.5/{fig3_region.png,region.csv,metadata.json}, OUT/I1.5/{...}
set -eu
COLLAPSE=${COLLAPSE:-collapse}
root=out
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then root=out/smoke; fi
out=${1:-$root/region_disk}
eta=-1:1:0.01 theta=0:180:1 scan=200
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then eta=-1:1:0.1 theta=0:180:10 scan=50; fi

for I in disk paper; do   # disk = 0.5 (uniform disk), paper = 1.5
    case $I in disk) sub=I0.5 ;; *) sub=I1.5 ;; esac
    $COLLAPSE region --I "$I" --eta "$eta" --theta "$theta" --scan "$scan" --out "$out/$sub"
done
