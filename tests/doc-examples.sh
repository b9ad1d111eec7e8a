#!/usr/bin/env bash
# Renders every example of docs/scene-format.md, so that the reference and
# the parser cannot drift apart. Run from the repository root, after
# `make volren scenes`:
#     tests/doc-examples.sh [DOC]        (DOC: docs/scene-format.md)
#
# An example is a fenced block whose info string is `scene`:
#     ```scene
#     camera eye 0 0 4 target 0 0 0
#     ...
#     ```
# Blocks marked otherwise (```text, say: the deliberately broken scenes of
# the Errors section) are not rendered. Each block is written to its own
# file, named after the page and the line of its opening fence
# (TMP/scene-format.md:123.scene), and rendered small and fast:
#     ./volren -q --width 32 --spp 1 -o TMP/x.png BLOCK
# A block that does not render fails the script with
#     docs/scene-format.md:LINE: example does not render: <volren's message>
# VOLREN=path/to/volren picks another binary (default ./volren).
set -euo pipefail

doc=${1:-docs/scene-format.md}
volren=${VOLREN:-./volren}

[[ -f $doc ]] || { echo "$0: no $doc (run me from the repository root)" >&2; exit 2; }
[[ -x $volren ]] || { echo "$0: no $volren; build it first: make volren" >&2; exit 2; }

tmp=$(mktemp -d "${TMPDIR:-/tmp}/volren-doc-examples.XXXXXX")
trap 'rm -rf "$tmp"' EXIT

# Grid files. The examples are written to be saved in the repository root,
# so they name the example grids `scenes/grids/NAME.vol` (made by
# `make scenes`), and volren finds a relative grid path next to the scene
# file. The block files lie in $tmp, so a link $tmp/scenes -> ./scenes
# makes the same path work there.
ln -s "$PWD/scenes" "$tmp/scenes"

# Cut the blocks out: each goes to $tmp/PAGE:LINE.scene, where LINE is
# the line of its opening fence; a list of those files keeps their order.
page=$(basename "$doc")
: >"$tmp/blocks"
lineno=0 start=0 out=""
while IFS= read -r line || [[ -n $line ]]; do
    lineno=$((lineno + 1))
    if [[ -z $out ]]; then
        if [[ $line == '```scene' ]]; then
            start=$lineno out="$tmp/$page:$lineno.scene"
            : >"$out"
            echo "$lineno $out" >>"$tmp/blocks"
        fi
    elif [[ $line == '```'* ]]; then
        out=""
    else
        printf '%s\n' "$line" >>"$out"
    fi
done <"$doc"
if [[ -n $out ]]; then
    echo "$doc:$start: the \`\`\`scene block is never closed" >&2
    exit 1
fi

count=0 failed=0
while read -r start file; do
    if ! message=$("$volren" -q --width 32 --spp 1 -o "$tmp/x.png" "$file" 2>&1 </dev/null); then
        message=${message//"$file"/example}  # "example:3: ...": line 3 of the block
        echo "$doc:$start: example does not render: $message" >&2
        failed=$((failed + 1))
    else
        count=$((count + 1))
    fi
done <"$tmp/blocks"

if ((failed > 0)); then
    echo "$doc: $failed of $((count + failed)) examples do not render" >&2
    exit 1
fi
if ((count == 0)); then
    echo "$doc: no \`\`\`scene examples found" >&2
    exit 1
fi
echo "$doc: all $count examples render"
