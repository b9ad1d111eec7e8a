#!/usr/bin/env bash
# make estimators: compares the two shadow-ray estimators of volren
# (march transmittance quadrature|ratio) on the fixed scene
# tests/estimators.scene against a high-spp ratio-tracking reference,
# draws docs/images/estimators-error-vs-time.png and
# docs/images/estimators-bias-vs-step.png with gnuplot, and writes
# docs/estimators.md (also printed). About 3 minutes on 2 idle cores.
# Usage: tests/estimators.sh [OUTPUT.md], from the repository root.
# VOLREN=path picks another binary; REF_SPP, BIAS_SPP, SPPS, TIME_STEPS and
# BIAS_STEPS override the settings below (for a quick look only: the
# committed docs/estimators.md uses the defaults).
set -euo pipefail
command -v gnuplot >/dev/null 2>&1 || { echo "tests/estimators.sh needs gnuplot: apt-get install gnuplot-nox"; exit 1; }

vr=${VOLREN:-./volren}
scene=tests/estimators.scene
out=${1:-docs/estimators.md}
images=docs/images
ref_spp=${REF_SPP:-2048}                         # the reference: ratio tracking, unbiased shadow rays
bias_spp=${BIAS_SPP:-1024}                       # each render of bias versus step
spps=${SPPS:-4 16 64 256}                        # the costs of error versus time (and bias_spp)
time_steps=${TIME_STEPS:-0.4 0.1 0.025}          # quadrature's shadow_steps there
bias_steps=${BIAS_STEPS:-0.4 0.2 0.1 0.05 0.025} # and for bias versus step
ref_seed=977                                     # the reference's seed; every other render uses --seed 1

[ -x "$vr" ] || { echo "tests/estimators.sh: no $vr; run make volren first" >&2; exit 1; }
[ -f "$scene" ] || { echo "tests/estimators.sh: run me from the repository root (no $scene here)" >&2; exit 1; }
if grep -Eq '^march .*(shadow_step|transmittance)' "$scene"; then
  echo "tests/estimators.sh: the march line of $scene must set neither shadow_step nor transmittance" >&2; exit 1
fi
start=$SECONDS
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

. tests/bench-lib.sh  # stat, calc, with_march, diffcol
# the estimators, by key: ratio, or q followed by the shadow_step
march_of() { case $1 in ratio) echo "transmittance ratio" ;; q*) echo "shadow_step ${1#q}" ;; esac; }
label_of() { case $1 in ratio) echo "ratio tracking" ;; q*) echo "quadrature, shadow_step ${1#q}" ;; esac; }
list() { echo $1 | sed 's/ /, /g'; }

# A black image of the same size: `volren diff A black.exr` prints the mean
# of A as its mean_abs, so mean(A) / mean(ref) - 1 is A's signed bias.
{ grep '^image ' "$scene"; grep '^camera ' "$scene"; } > "$tmp/black.scene"
"$vr" -q -o "$tmp/black.exr" "$tmp/black.scene"
pixels=$(awk '$1 == "image" { print $2 * $3 }' "$scene")

# measure KEY SPP SEED: renders KEY to $tmp/KEY-SPP.exr and appends to $tmp/all.dat
#   key spp wall_s cpu_s lookups/sample shadow_rays/sample shadow_steps/sample rmse rel_rmse mean
TIMEFORMAT='%3U %3S'
measure() {
  local key=$1 spp=$2 seed=$3 s cpu rmse rel mean
  [ -f "$tmp/$key.scene" ] || with_march "$scene" "$(march_of "$key")" "$tmp/$key.scene"
  { time "$vr" -q --stats --spp "$spp" --seed "$seed" -o "$tmp/$key-$spp.exr" "$tmp/$key.scene" > "$tmp/stats" 2>&3; } 3>&2 2> "$tmp/time"
  s=$(cat "$tmp/stats")
  cpu=$(awk '{ print $1 + $2 }' "$tmp/time")
  if [ "$key" = ref ]; then ref_s=$(stat seconds "$s"); return; fi
  rmse=$(diffcol 2 "$tmp/$key-$spp.exr" "$tmp/ref-$ref_spp.exr")
  rel=$(diffcol 3 "$tmp/$key-$spp.exr" "$tmp/ref-$ref_spp.exr")
  mean=$(diffcol 4 "$tmp/$key-$spp.exr" "$tmp/black.exr")
  echo "$key $spp $(stat seconds "$s") $cpu $(stat lookups_per_sample "$s") $(stat shadow_rays_per_sample "$s")" \
       "$(stat shadow_steps_per_sample "$s") $rmse $rel $mean" >> "$tmp/all.dat"
  echo "  $(label_of "$key"), $spp spp: $(stat seconds "$s") s" >&2
}

echo "tests/estimators.sh: the reference (ratio tracking, $ref_spp spp)" >&2
with_march "$scene" "transmittance ratio" "$tmp/ref.scene"
measure ref "$ref_spp" "$ref_seed"
ref_mean=$(diffcol 4 "$tmp/ref-$ref_spp.exr" "$tmp/black.exr")
echo "tests/estimators.sh: error versus time, and bias versus step" >&2
: > "$tmp/all.dat"
time_keys="ratio $(for h in $time_steps; do printf 'q%s ' "$h"; done)"
bias_keys="$(for h in $bias_steps; do printf 'q%s ' "$h"; done)ratio"
for k in $time_keys; do for n in $spps; do measure "$k" "$n" 1; done; done
for k in $bias_keys; do measure "$k" "$bias_spp" 1; done

# The majorant of ratio tracking, sigma_bar = (1 + 2 amplitude) max(sigma_a + sigma_s)
# (docs/scene-format.md, march), and the largest density really there (a 64^3 bake).
medium=$(awk '$1 == "medium" { print $2; exit }' "$scene")
read -r sigma_bar bound sigma_t_max < <(awk '$1 == "medium" { a = 1
  for (i = 3; i < NF; i++) { if ($i == "sigma_a") for (j = 1; j <= 3; j++) sa[j] = $(i + j)
    if ($i == "sigma_s") for (j = 1; j <= 3; j++) ss[j] = $(i + j); if ($i == "amplitude") a = $(i + 1) }
  m = 0; for (j = 1; j <= 3; j++) if (sa[j] + ss[j] > m) m = sa[j] + ss[j]
  print (1 + 2 * a) * m, 1 + 2 * a, m; exit }' "$scene")
"$vr" bake "$scene" "$medium" 64 "$tmp/density.vol" > "$tmp/bake.log" 2>&1 || { cat "$tmp/bake.log" >&2; exit 1; }
density_max=$(od -A n -v -f -j 48 "$tmp/density.vol" | awk '{ for (i = 1; i <= NF; i++) if ($i > m) m = $i } END { print m }')
render_s=$((SECONDS - start))

# ---- error versus time: the data, and a fit of the model ----
# Each pixel's error is noise plus bias, so error^2 = A / spp + b^2 + R: A the
# relative variance of one sample, b^2 the mean square per-pixel bias, R the
# reference's own noise. Ratio tracking has b = 0, and the reference is ratio
# tracking too, so R = A_ratio / ref_spp: ratio tracking is fitted with
# error^2 = A (1 / spp + 1 / ref_spp), each quadrature with A / spp + b^2 on
# error^2 - R. Weighted least squares with weights 1 / error^4 (each measured
# error^2 is uncertain by about the same fraction); the sigmas come from the
# scatter about the fit.
# model.dat: key seconds_per_spp A sigma_A b^2 sigma_b^2
for k in $time_keys; do
  awk -v k="$k" '$1 == k { print $3, 100 * $9, $2 }' "$tmp/all.dat" | sort -g > "$tmp/time-$k.dat"
done
awk -v r="$ref_spp" '$1 == "ratio" { u = 1 / $2 + 1 / r; y = $9 ^ 2; w = 1 / y ^ 2; n++; t += $3; spp += $2
    U[n] = u; Y[n] = y; W[n] = w; suu += w * u * u; suy += w * u * y }
  END { A = suy / suu; for (i = 1; i <= n; i++) res += W[i] * (Y[i] - A * U[i]) ^ 2
    print "ratio", t / spp, A, sqrt((n > 1 ? res / (n - 1) : 0) / suu), 0, 0 }' "$tmp/all.dat" > "$tmp/model.dat"
model() { awk -v k="$1" -v c="$2" '$1 == k { print $c }' "$tmp/model.dat"; }
ref_var=$(calc "$(model ratio 3) / $ref_spp")
ref_noise=$(calc "100 * sqrt($ref_var)")
for k in $time_keys; do
  [ "$k" = ratio ] && continue
  awk -v k="$k" -v R="$ref_var" '$1 == k { x = 1 / $2; y = $9 ^ 2 - R; w = 1 / $9 ^ 4; n++; t += $3; spp += $2
      X[n] = x; Y[n] = y; W[n] = w; sw += w; sx += w * x; sxx += w * x * x; sy += w * y; sxy += w * x * y }
    END { d = sw * sxx - sx * sx; A = (sw * sxy - sx * sy) / d; B = (sxx * sy - sx * sxy) / d
      for (i = 1; i <= n; i++) res += W[i] * (Y[i] - A * X[i] - B) ^ 2
      s2 = n > 2 ? res / (n - 2) : 0
      print k, t / spp, A, sqrt(s2 * sw / d), B, sqrt(s2 * sxx / d) }' "$tmp/all.dat" >> "$tmp/model.dat"
done
# mexpr KEY [R]: the model's relative RMSE in % at time x, the reference's
# noise R included (default: without it), for gnuplot and awk
mexpr() { local b; b=$(model "$1" 5); echo "100 * sqrt($(model "$1" 3) * $(model "$1" 2) / x + ($b > 0 ? $b : 0) + ${2:-0})"; }
# crossing KEY: from when on ratio tracking has a lower error than quadrature
# KEY at equal time: "always", "never" (quadrature is less noisy per second
# and b^2 <= 0), or "after T" (seconds), with " unresolved" when b^2 is within 2 sigma of 0
crossing() {
  awk -v k="$1" '$1 == "ratio" { ar = $2 * $3 } $1 == k { aq = $2 * $3; b = $5; sb = $6 }
    END { if (ar <= aq) print "always"; else if (b <= 0) print "never"
      else printf "after %.3g%s\n", (ar - aq) / b, (b > 2 * sb ? "" : " unresolved") }' "$tmp/model.dat"
}

# ---- bias versus step ----
# bias.dat: step, relative bias (%), its 1 sigma (%): the noise of the mean of
# the difference, rmse / sqrt(pixels) (an upper bound: the rmse holds the
# bias too), and the rounding of both means to the 4 digits volren diff prints
bias_awk='function ulp(v) { return v > 0 ? 10 ^ (int(log(v) / log(10) + 100) - 100 - 3) : 0 }
  { b = $10 / r - 1; s = sqrt(($8 / sqrt(n) / r) ^ 2 + (ulp($10) ^ 2 + ulp(r) ^ 2) / 12 / r ^ 2) }'
bias_of() { awk -v r="$ref_mean" -v n="$pixels" -v spp="$bias_spp" "$bias_awk $1" "$tmp/all.dat"; }
bias_of '$1 ~ /^q/ && $2 == spp { print substr($1, 2), 100 * b, 100 * s }' | sort -g > "$tmp/bias.dat"
read -r ratio_bias ratio_sigma < <(bias_of '$1 == "ratio" && $2 == spp { print 100 * b, 100 * s }')
read -r c_step c_bias _ < <(tail -1 "$tmp/bias.dat")  # the coarsest step
fine=$(awk 'NR == 1 { print $1 }' "$tmp/bias.dat")  # the finest
cam_step=$(awk '$1 == "march" { for (i = 2; i < NF; i++) if ($i == "step") print $(i + 1) }' "$scene")

# ---- the plots ----
mkdir -p "$images"
colours=("#000000" "#d62728" "#ff7f0e" "#1f77b4" "#2ca02c" "#9467bd")
plots=""; i=0
for k in $time_keys; do
  c=${colours[$i]}
  plots+="'$tmp/time-$k.dat' using 1:2 with points pt 7 ps 0.9 lc rgb '$c' title '$(label_of "$k")', "
  plots+="'' using 1:2:(sprintf('%d', \$3)) with labels offset char 0,0.8 font ',7' tc rgb '$c' notitle, "
  plots+="$(mexpr "$k" "$ref_var") with lines lw 1.5 lc rgb '$c' notitle, "
  i=$((i + 1))
done
t_min=$(awk 'NR == 1 || $3 < m { m = $3 } END { print m / 1.5 }' "$tmp/all.dat")
t_max=$(awk '$3 > m { m = $3 } END { print m * 1.5 }' "$tmp/all.dat")
e_min=$(awk -v m="$ref_noise" '100 * $9 < m { m = 100 * $9 } END { print m / 1.5 }' "$tmp/all.dat")
e_max=$(awk '100 * $9 > m { m = 100 * $9 } END { print m * 1.5 }' "$tmp/all.dat")
gnuplot <<EOF
set terminal pngcairo size 720,460 font "sans,10" noenhanced
set output "$images/estimators-error-vs-time.png"
set logscale xy
set grid
set samples 200
set xrange [$t_min:$t_max]
set yrange [$e_min:$e_max]
set format y "%g%%"
set xlabel "render time (wall-clock seconds, 2 threads); the labels are samples per pixel"
set ylabel "relative RMSE against the reference"
set title "Shadow-ray estimators: error versus time (lines: fits of error^2 = a / t + b^2 + R)"
set key bottom left box opaque
set ytics (1, 2, 3, 5, 10, 20, 30, 50, 100, 200)
plot $plots $ref_noise with lines dt 2 lw 1.5 lc rgb "#7f7f7f" title "the reference's own noise ($ref_spp spp)"
EOF
gnuplot <<EOF
set terminal pngcairo size 720,460 font "sans,10" noenhanced
set output "$images/estimators-bias-vs-step.png"
set logscale xy
set grid
set xtics ($(list "$(awk '{ print $1 }' "$tmp/bias.dat" | xargs)"))
set xrange [$(calc "0.8 * $fine"):$(calc "1.25 * $c_step")]
set yrange [$(awk -v m="$ratio_sigma" '{ v = ($2 > 0 ? $2 : -$2); if (v > 0 && v < m) m = v } END { print m / 2 }' "$tmp/bias.dat"):*]
set format y "%g%%"
set xlabel "shadow_step (scene units); the camera step stays $cam_step"
set ylabel "image too bright by: mean(image) / mean(reference) - 1"
set title "Quadrature's Jensen bias against shadow_step, $bias_spp spp against the ratio-tracking reference"
set key top left box opaque
plot "$tmp/bias.dat" using 1:(\$2 > 2 * \$3 ? \$2 : 1/0):3 with yerrorbars pt 7 ps 1 lw 1.5 lc rgb "#d62728" \
       title "quadrature: bias above 2 sigma (error bars: 1 sigma)", \
     "" using 1:(\$2 <= 2 * \$3 ? abs(\$2) : 1/0):3 with yerrorbars pt 6 ps 1 lw 1.5 lc rgb "#d62728" \
       title "quadrature: |bias| within 2 sigma of 0 (noise)", \
     $c_bias * (x / $c_step) with lines dt 3 lw 1.5 lc rgb "#555555" title "proportional to step", \
     $c_bias * (x / $c_step)**2 with lines dt 4 lw 1.5 lc rgb "#555555" title "proportional to step^2", \
     2 * $ratio_sigma with lines dt 2 lw 1.5 lc rgb "#1f77b4" \
       title sprintf("2 sigma of this measurement; ratio tracking: %+.2f%% +- %.2f%%", $ratio_bias, $ratio_sigma)
EOF

# ---- numbers for the reading ----
q_fine=q$(echo $time_steps | tr " " "\n" | sort -g | head -1)  # the finest step of error versus time
per_ray() { awk -v k="$1" -v n="$2" '$1 == k && $2 == n { print $7 / $6 }' "$tmp/all.dat"; }
ratio_per_ray=$(per_ray ratio "$bias_spp")
h_equal=$(calc "$fine * $(per_ray "q$fine" "$bias_spp") / $ratio_per_ray")
resolved=$(awk '$2 > 2 * $3 { print $1 }' "$tmp/bias.dat" | head -1)
slope=$(awk '$2 > 2 * $3 { x = log($1); y = log($2); n++; sx += x; sy += y; sxx += x * x; sxy += x * y }
  END { if (n >= 2) printf "%.2f", (n * sxy - sx * sy) / (n * sxx - sx * sx) }' "$tmp/bias.dat")
ratio_ok=$(awk -v b="$ratio_bias" -v s="$ratio_sigma" 'BEGIN { print ((b < 0 ? -b : b) <= 3 * s ? "yes" : "no") }')
fine_ok=$(awk 'NR == 1 { print (($2 < 0 ? -$2 : $2) <= 3 * $3 ? "yes" : "no") }' "$tmp/bias.dat")
# the equal-time table: each model's error at these times (seconds)
equal_times="0.1 1 10 100"

# ---- docs/estimators.md ----
{
echo "# volren: shadow-ray estimators"
echo
echo "Written by \`make estimators\` (tests/estimators.sh) on $(date -u +%Y-%m-%d):"
echo "$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), $(nproc) cores;"
echo "$(cc --version | head -1); \`${OPT:-see Makefile}\`. Times are wall-clock"
echo "seconds of one run on 2 threads, with the CPU seconds (user + system) beside"
echo "them: other work on the machine stretches wall time (load average at the end:"
echo "$(cut -d' ' -f1-3 /proc/loadavg)). The renders took ${render_s} s."
cat <<EOF

## What is compared, and why

A shadow ray needs the transmittance \`T = exp(-tau)\` from a point in the
medium to the light. volren has two estimators of it (docs/scene-format.md,
\`march\`; docs/theory.md):

* \`march transmittance quadrature\` (the default, the lecture's method):
  \`tau\` is ray-marched with \`shadow_step\` and one random offset per ray,
  and \`T = exp(-tau_est)\`. \`tau_est\` is unbiased, but \`exp\` is convex, so
  by Jensen's inequality \`T\` comes out too large on average, by about
  \`Var(tau_est) T / 2\`: the medium looks too thin, the more so the coarser
  the step. \`Var(tau_est)\` shrinks like \`step^2\` where the density is
  smooth at the scale of the step, but only like \`step\` where the step is
  longer than the density's finest detail (the samples along the ray are then
  nearly independent). Cost: about \`L / shadow_step\` density lookups a ray.
* \`march transmittance ratio\`: ratio tracking. Unbiased for any density,
  with no step; about \`sigma_bar L\` lookups a ray, where \`sigma_bar\` is
  the medium's majorant, a bound on \`sigma_t\`.

Camera rays are marched with \`step\` either way. So that only the shadow
rays differ, every render keeps the scene's camera \`step\` and varies only
\`shadow_step\` or the estimator, and the reference is a ratio-tracking
render of the same scene at $ref_spp spp (\`--seed $ref_seed\`; the others use
\`--seed 1\`): it makes the same camera-step error as every render, so what
is left is the shadow rays' noise and bias.

* **Error versus time**: ratio tracking, and quadrature at shadow_step
  $(list "$time_steps"), each at $(list "$spps") and $bias_spp spp. The error is the
  relative RMSE of \`volren diff\` against the reference (its RMSE over the
  reference's mean). It holds noise, which falls like 1/sqrt(time), and
  bias, which does not: \`error^2 = A / spp + b^2 + R\`, with \`A\` the
  relative variance of one sample, \`b\` the rms per-pixel bias and \`R\` the
  reference's own noise. Ratio tracking has \`b = 0\` and the reference is
  ratio tracking too, so \`R = A_ratio / $ref_spp\`; ratio tracking is fitted
  with \`A (1 / spp + 1 / $ref_spp)\`, each quadrature with \`A / spp + b^2\`
  on \`error^2 - R\` (weighted least squares), and time is
  \`seconds_per_spp x spp\`. The lines of the plot are these fits.
* **Bias versus step**: quadrature at shadow_step $(list "$bias_steps"),
  and ratio tracking, at $bias_spp spp. The bias is the signed relative
  difference of the image's mean from the reference's, mean(A) / mean(ref) - 1:
  \`volren diff A black.exr\` against a black image of the same size prints
  mean(A) as its mean_abs. Averaging over the $pixels pixels divides the noise
  by sqrt($pixels); the error bar (1 sigma) is rmse(A against the reference) /
  sqrt(pixels) (an upper bound: the rmse holds the bias too), with the
  rounding of both means to the 4 digits that \`volren diff\` prints.

## The scene

tests/estimators.scene, $(awk '$1 == "image" { print $2 "x" $3 }' "$scene") pixels: a dense, detailed noise cloud lit from
the side and behind. Ratio tracking's majorant is sigma_bar = (1 + 2 amplitude)
max(sigma_a + sigma_s) = $bound x $sigma_t_max = $sigma_bar per unit; the largest density of a 64^3
bake of the cloud is $(printf '%.2f' "$density_max"), a sigma_t of $(printf '%.1f' "$(calc "$density_max * $sigma_t_max")"): the majorant is $(printf '%.1f' "$(calc "$bound / $density_max")") times that.

![the scene: quadrature, shadow_step $fine, 64 spp, 96 pixels wide](images/estimators-scene.png)

\`\`\`text
$(grep -v '^#' "$scene")
\`\`\`

## Error versus time

![relative RMSE against render time, with the fitted model](images/estimators-error-vs-time.png)

| estimator | spp | seconds | CPU seconds | lookups/sample | lookups/shadow ray | relative RMSE |
|---|---|---|---|---|---|---|
EOF
for k in $time_keys; do
  awk -v k="$k" -v l="$(label_of "$k")" '$1 == k { printf "| %s | %d | %.3g | %.3g | %.1f | %.2f | %.2f%% |\n",
    l, $2, $3, $4, $5, $7 / $6, 100 * $9 }' "$tmp/all.dat" | sort -t'|' -k3 -n
done
echo
echo "The fit (+- 1 sigma, from the scatter about it): A is the relative variance of"
echo "one sample, A x seconds/spp the noise bought per second; b is the rms per-pixel bias."
echo
echo "| estimator | seconds/spp | A (noise) | A x seconds/spp | b^2 | rms bias per pixel b | ratio tracking has the lower error |"
echo "|---|---|---|---|---|---|---|"
for k in $time_keys; do
  awk -v k="$k" -v l="$(label_of "$k")" -v x="$( [ "$k" = ratio ] && echo - || crossing "$k")" -v cr="$(model ratio 2)" '
    $1 == k { c = $2; a = $3; sa = $4; b = $5; sb = $6 }
    END { if (k == "ratio") { b2 = "0 (unbiased)"; bias = "0" } else {
        b2 = sprintf("%.3g +- %.2g", b, sb); bias = b > 2 * sb ? sprintf("%.2f%%", 100 * sqrt(b)) : "not resolved" }
      if (x ~ /^after/) { split(x, t, " "); x = sprintf("after %.3g s (%.0f spp of ratio tracking)%s", t[2], t[2] / cr, t[3] ? "; b is not resolved, so this is uncertain" : "") }
      else if (x == "never") x = "never, as far as this benchmark can tell"
      printf "| %s | %.4g | %.3g +- %.2g | %.3g | %s | %s | %s |\n", l, c, a, sa, a * c, b2, bias, x }' "$tmp/model.dat"
done
echo
echo "The reference's own noise, sqrt(A_ratio / $ref_spp), is $(printf '%.2f' "$ref_noise")% (it took $(printf '%.0f' "$ref_s") s)."
echo
echo "The models' relative RMSE at equal time, the reference's own noise left out"
echo "(beyond the measured $(printf '%.2g' "$(calc "$t_min * 1.5")") to $(printf '%.3g' "$(calc "$t_max / 1.5")") s, extrapolated):"
echo
printf '| seconds'; for k in $time_keys; do printf ' | %s' "$(label_of "$k")"; done; echo ' | lowest |'
printf '|---'; for k in $time_keys; do printf '|---'; done; echo '|---|'
for t in $equal_times; do
  row="| $t"; best=""; e_best=""
  for k in $time_keys; do
    e=$(awk -v x="$t" "BEGIN { print $(mexpr "$k") }")
    row+=" | $(printf '%.2f' "$e")%"
    if [ -z "$e_best" ] || awk -v a="$e" -v b="$e_best" 'BEGIN { exit !(a < b) }'; then e_best=$e; best=$(label_of "$k"); fi
  done
  echo "$row | $best |"
done
cat <<EOF

## Bias versus step

![relative bias of quadrature against shadow_step](images/estimators-bias-vs-step.png)

| estimator | lookups/shadow ray | seconds | mean of image | bias | 1 sigma | above 2 sigma |
|---|---|---|---|---|---|---|
EOF
for k in $bias_keys; do
  bias_of '$1 == "'"$k"'" && $2 == spp { printf "| %s | %.2f | %.3g | %s | %+.2f%% | %.2f%% | %s |\n",
    "'"$(label_of "$k")"'", $7 / $6, $3, $10, 100 * b, 100 * s, (b > 2 * s ? "yes" : "no") }'
done
echo "| the reference: ratio tracking, $ref_spp spp | | $(printf '%.3g' "$ref_s") | $ref_mean | | | |"
echo
echo "## Reading"
echo
echo "Computed from the tables above by tests/estimators.sh."
echo
echo "**The cost of a shadow ray.** Ratio tracking made $(printf '%.1f' "$ratio_per_ray") density lookups a shadow"
echo "ray, as many as quadrature with a shadow_step of $(printf '%.2g' "$h_equal") would (at $fine it made"
echo "$(printf '%.1f' "$(per_ray "q$fine" "$bias_spp")")). Its cost is proportional to its majorant, here $(printf '%.1f' "$(calc "$bound / $density_max")") times the largest"
echo "sigma_t there is. Per sample, ratio tracking is the $(awk -v a="$(model ratio 3)" -v b="$(model "$q_fine" 3)" 'BEGIN { print (a > b ? "noisier" : "less noisy") }'): A = $(printf '%.3g' "$(model ratio 3)") against $(printf '%.3g' "$(model "$q_fine" 3)") for"
echo "$(label_of "$q_fine") ($(printf '%.1f' "$(per_ray "$q_fine" "$bias_spp")") lookups a shadow ray). A ratio-tracked T has the"
echo "relative variance exp(integral of sigma_t^2 / sigma_bar ds) - 1, so a tighter majorant would cut its"
echo "lookups but raise that variance."
echo
if [ -n "$resolved" ]; then
  echo "**Bias.** Quadrature's image is too bright by $(printf '%+.2f%% +- %.2f%%' "$c_bias" "$(awk 'END { print $3 }' "$tmp/bias.dat")") at shadow_step $c_step;"
  echo "the bias stays above 2 sigma down to shadow_step $resolved$([ -n "$slope" ] && echo ", falling like step^$slope over those steps (least squares, log-log)")$([ "$resolved" = "$fine" ] && echo ": at every step measured." || echo ",")"
  [ "$resolved" = "$fine" ] || echo "and below that it is lost in the noise of this measurement ($(awk 'NR == 1 { printf "%.2f%%", $3 }' "$tmp/bias.dat") at shadow_step $fine)."
else
  echo "**Bias.** No quadrature step shows a bias above 2 sigma: this scene does not resolve it."
fi
if [ "$ratio_ok" = yes ]; then
  echo "Ratio tracking at --seed 1 differs from the reference by $(printf '%+.2f%% +- %.2f%%' "$ratio_bias" "$ratio_sigma"), within 3 sigma of zero, as it must;"
else
  echo "**Ratio tracking at --seed 1 differs from the reference by $(printf '%+.2f%% +- %.2f%%' "$ratio_bias" "$ratio_sigma"), more than 3 sigma: one of the estimators, or this measurement, is wrong.**"
fi
if [ "$fine_ok" = yes ]; then
  echo "and quadrature at shadow_step $fine agrees with the reference within 3 sigma: the two estimators converge to the same image."
else
  echo "but quadrature at shadow_step $fine is still more than 3 sigma from the reference."
fi
echo
echo "**At equal time** (the fit):"
echo
for k in $time_keys; do
  [ "$k" = ratio ] && continue
  x=$(crossing "$k")
  case $x in
  always) echo "- $(label_of "$k"): ratio tracking has the lower error at any time." ;;
  never) echo "- $(label_of "$k"): lower error than ratio tracking at every time: it is less noisy per second, and the fit finds no bias." ;;
  *) t=${x#after }; t=${t% unresolved}
     echo "- $(label_of "$k"): lower error than ratio tracking for renders shorter than $t s ($(printf '%.0f' "$(calc "$t / $(model ratio 2)")") spp of ratio tracking, at $(printf '%.2f' "$(awk -v x="$t" "BEGIN { print $(mexpr ratio) }")")% error); beyond that ratio tracking wins, and quadrature's error levels off at its bias$(case $x in *unresolved) echo " (but this bias is within 2 sigma of 0 in the fit, so the crossing is uncertain; the bias-versus-step table measures it better)" ;; esac)." ;;
  esac
done
} > "$tmp/table.md"

# a preview of the scene for the page
with_march "$scene" "shadow_step $fine" "$tmp/preview.scene"
"$vr" -q --spp 64 --width 96 -o "$images/estimators-scene.png" "$tmp/preview.scene"

# keep the hand-written part of docs/estimators.md (below the marker)
marker='<!-- notes: not written by make estimators -->'
notes=""
[ -f "$out" ] && notes=$(sed -n "/^$marker\$/,\$p" "$out")
[ -n "$notes" ] || notes=$(printf '%s\n\n## Notes\n\nWhy tests/estimators.scene is as it is (each setting and its reason).' "$marker")
{ cat "$tmp/table.md"; echo; echo "$notes"; } > "$tmp/out.md"
mv "$tmp/out.md" "$out"
cat "$out"
echo "(written to $out, $images/estimators-error-vs-time.png and $images/estimators-bias-vs-step.png, in $((SECONDS - start)) s)"
