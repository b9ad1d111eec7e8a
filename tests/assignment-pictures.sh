#!/usr/bin/env bash
# tests/assignment-pictures.sh - the stub and solved pictures of the
# assignment pages (docs/assignments/N-NAME.md). For each assignment k with
# a picture it builds volren at stage k - 1 (assignments 1..k-1 solved, k on
# stubs: `python3 tests/course tree DIR --from k`) and at stage k (`--from
# k + 1`, or the repository itself for the last one), renders one scene
# with each, small, and writes docs/images/assignments/N-NAME-stub.png and
# N-NAME-solved.png. Assignment 3 (phase) has no picture of its own: its
# effect shows through in-scattering, assignment 4.
#
#   1 transmittance  src/absorption.scene   absorbing balls before a sky: L = T L_background
#   2 emission       src/emission.scene     a noise fireball and a constant glow
#   4 in_scattering  scenes/phase.scene     back- and forward-scattering balls
#   5 integrator     scenes/default.scene   the lit floor and red ball, and their shadows
#   6 heterogeneous  scenes/smoke.scene     the noise worn away towards its box (fade on)
#
# usage: tests/assignment-pictures.sh [--level guided|full]   (default guided;
# the pictures are the same at both levels). Runs from any folder; about
# half a minute on 2 cores, most of it building the stages.
set -euo pipefail

level=guided
case $# in
0) ;;
2) [ "$1" = --level ] && [ "$2" = guided -o "$2" = full ] && level=$2 ||
       { echo "usage: tests/assignment-pictures.sh [--level guided|full]" >&2; exit 2; } ;;
*) echo "usage: tests/assignment-pictures.sh [--level guided|full]" >&2; exit 2 ;;
esac

cd "$(dirname "$0")/.."
OUT=docs/images/assignments
SRC=$OUT/src
WIDTH=240
[ -f tests/assignments.txt ] && [ -d "$SRC" ] || { echo "assignment-pictures: no tests/assignments.txt or $SRC in $(pwd)" >&2; exit 1; }
work=$(mktemp -d "${TMPDIR:-/tmp}/volren-assignment-pictures.XXXXXX")
trap 'rm -rf "$work"' EXIT

# the assignments in the course's order
mapfile -t names < <(python3 tests/course list --public)
n=${#names[@]}

# stage K: prints the path of a volren binary of stage K, built once
stage() {
    local k=$1 dir=$work/stage-$1
    if [ "$k" -ge "$n" ]; then
        make -s volren >&2 && echo "$(pwd)/volren"
        return
    fi
    if [ ! -x "$dir/volren" ]; then
        python3 tests/course tree "$dir" --level "$level" --from $((k + 1)) >&2
        make -s -C "$dir" volren >&2
    fi
    echo "$dir/volren"
}

# picture K SCENE SPP: assignment K's stub and solved pictures of SCENE
picture() {
    local k=$1 scene=$2 spp=$3 name=${names[$(($1 - 1))]} stub solved
    stub=$(stage $((k - 1)))
    solved=$(stage "$k")
    echo "== $k $name: $scene at stage $((k - 1)) and $k"
    "$stub" -q --width "$WIDTH" --spp "$spp" -o "$OUT/$k-$name-stub.png" "$scene"
    "$solved" -q --width "$WIDTH" --spp "$spp" -o "$OUT/$k-$name-solved.png" "$scene"
    ls -l "$OUT/$k-$name-stub.png" "$OUT/$k-$name-solved.png" | awk '{ print "  " $NF ": " int($5 / 1024) " KB" }'
}

picture 1 "$SRC/absorption.scene" 4
picture 2 "$SRC/emission.scene" 4
picture 4 scenes/phase.scene 8
picture 5 scenes/default.scene 8
picture 6 scenes/smoke.scene 8
