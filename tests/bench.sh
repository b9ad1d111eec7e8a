#!/usr/bin/env bash
# make bench: renders the fixed benchmark scenes in tests/bench and writes
# docs/performance.md (also printed). Usage: tests/bench.sh [OUTPUT.md]
set -euo pipefail
out=${1:-docs/performance.md}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

. tests/bench-lib.sh  # stat, calc, with_march
render() { ./volren -q --stats "$@"; }

{
echo "# volren: performance"
echo
echo "Written by \`make bench\` (tests/bench.sh) on $(date -u +%Y-%m-%d):"
echo "$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), $(nproc) cores;"
echo "$(cc --version | head -1); \`${OPT:-see Makefile} -fopenmp\`. Times are wall-clock seconds of one run."
echo
echo "## Benchmark scenes, brute force (a marched shadow ray at every camera step)"
echo
echo "| scene | 1 thread (s) | 2 threads (s) | speed-up | same image | samples/s | lookups/sample | lookups/s | camera steps/ray |"
echo "|---|---|---|---|---|---|---|---|---|"
for s in tests/bench/*.scene; do
  n=$(basename "$s" .scene)
  one=$(render --threads 1 -o "$tmp/$n-1.exr" "$s")
  two=$(render --threads 2 -o "$tmp/$n-2.exr" "$s")
  same=$(cmp -s "$tmp/$n-1.exr" "$tmp/$n-2.exr" && echo yes || echo NO)
  t1=$(stat seconds "$one"); t2=$(stat seconds "$two"); samples=$(stat samples "$two")
  echo "$t2" > "$tmp/$n-brute.seconds"  # for the cache table
  printf '| %s | %.2f | %.2f | %.2fx | %s | %.3g | %.1f | %.3g | %.1f |\n' "$n" "$t1" "$t2" \
    "$(calc "$t1 / $t2")" "$same" "$(calc "$samples / $t2")" \
    "$(stat lookups_per_sample "$two")" "$(stat lookups_per_second "$two")" "$(stat camera_steps_per_sample "$two")"
done
echo
echo "## The light cache (\`march light_cache 64\`), 2 threads; brute force from the table above"
echo
echo "| scene | brute force (s) | cache (s) | lookups/sample | relative RMSE vs brute force, 4 spp | same, converged (32 px wide, 1024 spp) | brute force vs brute force, converged |"
echo "|---|---|---|---|---|---|---|"
for s in tests/bench/*.scene; do
  n=$(basename "$s" .scene)
  with_march "$s" "light_cache 64" "$tmp/$n-cache.scene"
  c=$(render -o "$tmp/$n-cache.exr" "$tmp/$n-cache.scene")
  noisy=$(./volren diff "$tmp/$n-cache.exr" "$tmp/$n-2.exr" | awk 'NR == 2 { print $3 }')
  render --width 32 --spp 1024 -o "$tmp/$n-cb.exr" "$tmp/$n-cache.scene" >/dev/null
  render --width 32 --spp 1024 -o "$tmp/$n-bb.exr" "$s" >/dev/null
  render --width 32 --spp 1024 --seed 1 -o "$tmp/$n-bb2.exr" "$s" >/dev/null
  conv=$(./volren diff "$tmp/$n-cb.exr" "$tmp/$n-bb.exr" | awk 'NR == 2 { print $3 }')
  floor=$(./volren diff "$tmp/$n-bb2.exr" "$tmp/$n-bb.exr" | awk 'NR == 2 { print $3 }')
  printf '| %s | %.2f | %.2f | %.1f | %.2f%% | %.2f%% | %.2f%% |\n' "$n" "$(cat "$tmp/$n-brute.seconds")" \
    "$(stat seconds "$c")" "$(stat lookups_per_sample "$c")" "$(calc "$noisy * 100")" \
    "$(calc "$conv * 100")" "$(calc "$floor * 100")"
done
echo
echo "## Render time against 1/step (noise smoke, 64 px wide, 4 spp, shadow_step = 2 step)"
echo
echo "| step | brute force (s) | lookups/sample | light cache 64 (s) | lookups/sample |"
echo "|---|---|---|---|---|"
for step in 0.08 0.04 0.02 0.01; do
  sed "s/^march .*/march step $step shadow_step $(calc "2 * $step")/" tests/bench/smoke.scene > "$tmp/step.scene"
  b=$(render --width 64 -o "$tmp/x.exr" "$tmp/step.scene")
  with_march "$tmp/step.scene" "light_cache 64" "$tmp/step-cache.scene"
  c=$(render --width 64 -o "$tmp/x.exr" "$tmp/step-cache.scene")
  printf '| %s | %.2f | %.0f | %.2f | %.0f |\n' "$step" "$(stat seconds "$b")" "$(stat lookups_per_sample "$b")" \
    "$(stat seconds "$c")" "$(stat lookups_per_sample "$c")"
done
echo
echo "## Voxel grids"
echo
echo "| what | figure |"
echo "|---|---|"
echo "| one trilinear lookup in the 64^3 plume grid (tests/bench_lookup, 1 thread) | $(tests/bench_lookup scenes/plume.scene smoke | awk '{ print $2 }') ns |"
echo "| one lookup of the 4-octave noise of the smoke benchmark, for comparison | $(tests/bench_lookup tests/bench/smoke.scene smoke | awk '{ print $2 }') ns |"
p=$(render --width 512 --spp 16 -o "$tmp/plume.exr" scenes/plume.scene)
echo "| scenes/plume.scene at 512x512, 16 spp, 2 threads | $(printf '%.2f' "$(stat seconds "$p")") s ($(printf '%.1f' "$(stat lookups_per_sample "$p")") lookups/sample) |"
echo
echo "## The example scenes (scenes/), at their own settings, 2 threads"
echo
echo "| scene | image | spp | seconds | samples/s |"
echo "|---|---|---|---|---|"
for s in scenes/*.scene; do
  r=$(render -o "$tmp/x.png" "$s")
  size=$(awk '$1 == "image" { print $2 "x" $3 }' "$s"); spp=$(awk '$1 == "spp" { print $2 }' "$s")
  printf '| %s | %s | %s | %.2f | %.3g |\n' "$(basename "$s" .scene)" "$size" "$spp" "$(stat seconds "$r")" \
    "$(calc "$(stat samples "$r") / $(stat seconds "$r")")"
done
} | tee "$tmp/table.md"

# keep the hand-written part of docs/performance.md (below the marker)
marker='<!-- notes: not written by make bench -->'
notes=""
[ -f "$out" ] && notes=$(sed -n "/^$marker\$/,\$p" "$out")
{ cat "$tmp/table.md"; echo; [ -n "$notes" ] && echo "$notes"; } > "$tmp/out.md"
mv "$tmp/out.md" "$out"
echo "(written to $out)"
