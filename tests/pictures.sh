#!/usr/bin/env bash
# tests/pictures.sh - renders the pictures of docs/theory.md from the scenes
# in docs/images/src into docs/images/*.png, measures the numbers their
# captions quote (with `volren diff`), prints them, and fails when a caption's
# claim no longer holds. `make pictures` runs it from the repository root;
# about a minute on 2 cores. VOLREN=path picks another binary.
#
#   banding.scene        jitter off, and the same with jitter on
#   phase-backlit.scene  three balls, g = -0.7 / 0 / +0.7, lights behind
#   phase-frontlit.scene the same balls, lights in front
#   bias.scene           step 1, step 0.25, and step 0.05 (the reference)
set -euo pipefail

VOLREN=${VOLREN:-./volren}
SRC=docs/images/src
OUT=docs/images

[ -x "$VOLREN" ] || { echo "pictures.sh: no $VOLREN; run make volren first" >&2; exit 1; }
[ -d "$SRC" ] || { echo "pictures.sh: run me from the repository root (no $SRC here)" >&2; exit 1; }
declare -a off on
declare -A ball bias
work=$(mktemp -d "${TMPDIR:-/tmp}/volren-pictures.XXXXXX")
trap 'rm -rf "$work"' EXIT

render() { "$VOLREN" -q "$@"; }

# variant BASE NAME 'march ...': BASE with its march line replaced, as $work/NAME.scene
variant() {
    grep -q '^march ' "$1" || { echo "pictures.sh: $1 has no march line to vary" >&2; exit 1; }
    sed "s/^march .*/$3/" "$1" > "$work/$2.scene"
}

# black SCENE: a black EXR as large as SCENE's image (the zero for `mean`)
black() {
    { grep '^image ' "$1"; echo 'camera eye 0 0 1 target 0 0 0'; echo 'spp 1'; } > "$work/black.scene"
    render -o "$work/black.exr" "$work/black.scene"
}

# diff_stat A.exr B.exr COLUMN: a column of `volren diff A B` for the green
# channel: 3 = rmse relative to B's mean, 4 = mean absolute error
diff_stat() { "$VOLREN" diff "$1" "$2" | awk -v c="$3" '$1 == "G" { print $c }'; }
mean() { diff_stat "$1" "$work/black.exr" 4; }                 # mean radiance (G) of an EXR
pct() { awk -v x="$1" 'BEGIN { printf "%.1f%%", 100 * x }'; }
ratio() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.2f", a / b }'; }
# claim 'WHAT' A OP B: fail loudly when a caption's claim (A OP B) is false
claim() {
    awk -v a="$2" -v b="$4" -v op="$3" 'BEGIN { exit !(op == "<" ? a < b : a > b) }' ||
        { echo "pictures.sh: the caption says $1, but $2 $3 $4 is false: update docs/theory.md" >&2; exit 1; }
}

echo "== banding: jitter off and on, step 0.5 (reference: step 0.1, jitter on, 32 spp)"
variant "$SRC/banding.scene" banding-on 'march step 0.5 jitter on'
variant "$SRC/banding.scene" banding-ref 'march step 0.1 jitter on'
render -o "$OUT/banding-jitter-off.png" "$SRC/banding.scene"
render -o "$OUT/banding-jitter-on.png" "$work/banding-on.scene"
render --spp 32 -o "$work/banding-ref.exr" "$work/banding-ref.scene"
for spp in 8 32; do
    render --spp "$spp" -o "$work/off-$spp.exr" "$SRC/banding.scene"
    render --spp "$spp" -o "$work/on-$spp.exr" "$work/banding-on.scene"
    off[$spp]=$(diff_stat "$work/off-$spp.exr" "$work/banding-ref.exr" 3)
    on[$spp]=$(diff_stat "$work/on-$spp.exr" "$work/banding-ref.exr" 3)
    echo "relative RMSE at $spp spp: jitter off $(pct "${off[$spp]}"), jitter on $(pct "${on[$spp]}")"
done
claim "more samples help jitter on more than jitter off" \
    "$(awk -v a="${on[32]}" -v b="${on[8]}" 'BEGIN { print a / b }')" '<' \
    "$(awk -v a="${off[32]}" -v b="${off[8]}" 'BEGIN { print a / b }')"
claim "jitter on beats jitter off at 32 spp" "${on[32]}" '<' "${off[32]}"

echo "== phase functions: each ball's mean radiance, lit from behind and from the front"
for lit in backlit frontlit; do
    render -o "$OUT/phase-$lit.png" "$SRC/phase-$lit.scene"
    black "$SRC/phase-$lit.scene"
    line="$lit: mean radiance of the picture with one ball at a time:"
    for g in -0.7 0 +0.7; do
        # the scene without the other two balls (all the lights stay)
        { grep -v '# ball g=' "$SRC/phase-$lit.scene"; grep "# ball g=$g\$" "$SRC/phase-$lit.scene"; } > "$work/ball.scene"
        render -o "$work/ball.exr" "$work/ball.scene"
        ball[$lit$g]=$(mean "$work/ball.exr")
        line="$line  g=$g $(awk -v m="${ball[$lit$g]}" 'BEGIN { printf "%.4f", m }')"
    done
    echo "$line"
done
echo "backlit:  g=+0.7 is $(ratio "${ball[backlit+0.7]}" "${ball[backlit0]}") x as bright as g=0, g=-0.7 $(ratio "${ball[backlit-0.7]}" "${ball[backlit0]}") x"
echo "frontlit: g=-0.7 is $(ratio "${ball[frontlit-0.7]}" "${ball[frontlit0]}") x as bright as g=0, g=+0.7 $(ratio "${ball[frontlit+0.7]}" "${ball[frontlit0]}") x"
claim "lit from behind, g = +0.7 is the brightest" "${ball[backlit+0.7]}" '>' "${ball[backlit0]}"
claim "lit from behind, g = -0.7 is the darkest" "${ball[backlit-0.7]}" '<' "${ball[backlit0]}"
claim "lit from the front, g = -0.7 is the brightest" "${ball[frontlit-0.7]}" '>' "${ball[frontlit0]}"
claim "lit from the front, g = +0.7 is the darkest" "${ball[frontlit+0.7]}" '<' "${ball[frontlit0]}"

echo "== step-size bias: step 1 at 512 spp, step 0.25 at 128 spp (reference: step 0.05, 64 spp)"
variant "$SRC/bias.scene" bias-fine 'march step 0.25'
variant "$SRC/bias.scene" bias-ref 'march step 0.05'
render -o "$work/bias-coarse.exr" "$SRC/bias.scene"
render --spp 128 -o "$work/bias-fine.exr" "$work/bias-fine.scene"
render --spp 64 -o "$work/bias-ref.exr" "$work/bias-ref.scene"
render --spp 64 -o "$work/bias-coarse-64.exr" "$SRC/bias.scene"
render -o "$OUT/bias-coarse.png" "$SRC/bias.scene"
render --spp 128 -o "$OUT/bias-fine.png" "$work/bias-fine.scene"
render --spp 64 -o "$OUT/bias-reference.png" "$work/bias-ref.scene"
"$VOLREN" diff "$work/bias-coarse.exr" "$work/bias-ref.exr" -o "$OUT/bias-heat.png" | grep '^heat image'
black "$SRC/bias.scene"
ref=$(mean "$work/bias-ref.exr")
for s in coarse fine coarse-64; do
    m=$(mean "$work/bias-$s.exr")
    bias[${s//-/_}]=$(awk -v m="$m" -v r="$ref" 'BEGIN { print m / r - 1 }')
    echo "bias-$s: mean $(ratio "$m" "$ref") x the reference's ($(pct "${bias[${s//-/_}]}") brighter)," \
         "relative RMSE $(pct "$(diff_stat "$work/bias-$s.exr" "$work/bias-ref.exr" 3)")"
done
claim "step 1 is over 30% too bright" "${bias[coarse]}" '>' 0.3
claim "step 1 is as biased at 64 spp as at 512" "$(awk -v a="${bias[coarse]}" -v b="${bias[coarse_64]}" 'BEGIN { print (a > b ? a / b : b / a) }')" '<' 1.05
claim "step 0.25 is under 2% off" "$(awk -v b="${bias[fine]}" 'BEGIN { print (b < 0 ? -b : b) }')" '<' 0.02

for f in "$OUT"/banding-*.png "$OUT"/phase-*lit.png "$OUT"/bias-*.png; do
    [ "$(wc -c < "$f")" -le 122880 ] || { echo "pictures.sh: $f is over 120 KB; render it smaller" >&2; exit 1; }
done
echo "pictures.sh: wrote $OUT/banding-jitter-{off,on}.png, phase-{backlit,frontlit}.png, bias-{coarse,fine,reference,heat}.png"
