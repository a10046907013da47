#!/bin/sh
# The paper's closed-form and three-body numbers next to the tool's, each from one `collapse` command
# (seconds in total). The many-body numbers (critical r, wiggled lines) come from critical_r_ensemble.sh
# and fig6_many_body.sh.
#
# usage: examples/paper_numbers.sh [OUT]        (default OUT = out/numbers; out/smoke/numbers in smoke mode)
# env:   COLLAPSE        the command (default: collapse)
#        COLLAPSE_SMOKE  1: coarser scans (same pipeline)
# files: OUT/numbers.csv (quantity, paper, tool, command); the same table on stdout
set -eu
COLLAPSE=${COLLAPSE:-collapse}
root=out
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then root=out/smoke; fi
out=${1:-$root/numbers}
step=0.000001 tstep=0.01
if [ "${COLLAPSE_SMOKE:-0}" = 1 ]; then step=0.00001 tstep=0.1; fi
mkdir -p "$out"

# col NAME: the field NAME of a CSV on stdin: a column of a wide table, or the row NAME of a quantity,value table
col() { awk -F, -v name="$1" 'NR == 1 { vertical = ($1 == "quantity"); for (i = 1; i <= NF; i++) if ($i == name) k = i; next }
                               vertical && $1 == name { print $2 } !vertical { print $k }'; }
row() { printf '%s,%s,%s,"%s"\n' "$1" "$2" "$3" "$4" >> "$out/numbers.csv"; }
echo 'quantity,paper,tool,command' > "$out/numbers.csv"

# 1. critical angle of corrected eq. (11), I = 1.5: closed form, and the first collapsing theta near eta = 1
c1="$COLLAPSE eigen --r 0.1 --eta 0.9999 --theta 60 --I 1.5 --format csv"
row "critical angle (deg): closed form of corrected eq. 11" 40.5 "$($c1 2>/dev/null | col critical_angle_deg)" "$c1"
c2="$COLLAPSE region --I 1.5 --eta 0.9999 --theta 35:45:$tstep --format csv"
row "critical angle (deg): first collapsing theta at eta = 0.9999" 40.5 \
    "$($c2 2>/dev/null | awk -F, 'NR > 1 && $3 >= 0 { print $2; exit }')" "$c2"
c3="$COLLAPSE eigen --r 0.1 --eta 0.9999 --theta 60 --I disk --format csv"
row "critical angle for a uniform disk I = 0.5 (none expected for I <= 1)" "-" "$($c3 2>/dev/null | col critical_angle_deg)" "$c3"

# 2. nonrotating thresholds at theta = 0 (eta = 1): lambda^3 > r gives 9 - 4 sqrt 5, reality of k+- 7 - 4 sqrt 3
c4="$COLLAPSE region --eta 1 --theta 0 --format csv"
row "nonrotating collapse threshold r (9 - 4 sqrt 5 = 0.0557281)" 0.056 "$($c4 2>/dev/null | col r_hi)" "$c4"
c5="$COLLAPSE eigen --eta 1 --theta 0 --r 0.0717:0.0719:$step --format csv"
row "nonrotating: largest r with real k+- (7 - 4 sqrt 3 = 0.0717968)" "-" \
    "$($c5 2>/dev/null | awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) c[$i] = i; next } $c["dominant_im"] == 0 { r = $c["r"] } END { print r }')" "$c5"

# 3. Fig. 2 ratios: the collapse on the eigenmode, in mpmath down to gaps of 1e-40
c6="$COLLAPSE three-body --r 0.1 --eta 0.05 --I 1.5 --theta 84.8 --gap 1e-40 --digits auto --out $out/fig2"
$c6 2>/dev/null
while IFS=, read -r q measured theory; do
    [ "$q" = quantity ] && continue
    row "Fig. 2 ratio $q per collision (theory $theory)" "agree precisely" "$measured" "$c6; cat $out/fig2/ratios.csv"
done < "$out/fig2/ratios.csv"

column -s, -t < "$out/numbers.csv" 2>/dev/null || cat "$out/numbers.csv"
