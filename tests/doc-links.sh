#!/usr/bin/env bash
# tests/doc-links.sh [--fix] - keeps the docs' links to functions of volren.c
# pointing at the right lines.
#
# A link of the form [`NAME()`](../volren.c#LA-LB) in docs/*.md (and
# [`NAME()`](../../volren.c#LA-LB) in docs/*/*.md) names the
# function NAME and its line range A-B in volren.c: from the line where its
# definition starts (a line at column 0 such as `static double phase_hg(`,
# not a prototype ending in `;`) through its closing line, the first line
# after it that is exactly `}` (or the same line, for a one-line function).
#
#   tests/doc-links.sh        checks every such link; exits 1 listing each one
#                             whose range is stale, whose function is unknown,
#                             or that links to volren.c#L... in another form
#   tests/doc-links.sh --fix  rewrites the stale ranges in place (make doc-links);
#                             exits 1 only for what it cannot fix
#
# Plain bash, awk and sed; runs from any folder.
set -euo pipefail

usage() { echo "usage: tests/doc-links.sh [--fix]" >&2; exit 2; }
fix=0
case $# in
0) ;;
1) [ "$1" = --fix ] && fix=1 || usage ;;
*) usage ;;
esac

cd "$(dirname "$0")/.."
SRC=volren.c
[ -f "$SRC" ] || { echo "doc-links: no $SRC in $(pwd)" >&2; exit 1; }
shopt -s nullglob
docs=(docs/*.md docs/*/*.md)
[ ${#docs[@]} -gt 0 ] || { echo "doc-links: no docs/*.md in $(pwd)" >&2; exit 1; }

work=$(mktemp -d "${TMPDIR:-/tmp}/volren-doc-links.XXXXXX")
temps=()
trap 'rm -rf "$work" "${temps[@]}"' EXIT

# A snapshot of volren.c, so that an edit while this runs cannot mix two versions.
cp "$SRC" "$work/src.c"

# The functions of volren.c as "NAME FIRST LAST", in order, first definition
# of each name only. Block comments are skipped, so that comment text at
# column 0 is never taken for a definition.
awk '
function emit(name, first, last) {
    if (!(name in seen)) { seen[name] = 1; print name, first, last }
}
{
    line = $0
    sub(/\r$/, "", line)
    code = line
    # blank out comments, tracking /* ... */ across lines (no string literals
    # at column 0 start a definition, so strings need no care here)
    out = ""
    while (code != "") {
        if (in_comment) {
            k = index(code, "*/")
            if (!k) { code = ""; break }
            code = substr(code, k + 2); in_comment = 0; out = out " "
        } else {
            k = index(code, "/*")
            if (!k) { out = out code; break }
            out = out substr(code, 1, k - 1); code = substr(code, k + 2); in_comment = 1
        }
    }
    code = out

    # a column-0 definition while the last one is still open: that one never
    # closed (volren.c in the middle of an edit); drop it, it is not known
    starts = match(code, /^[A-Za-z_][A-Za-z0-9_ \t*]*[ \t*][A-Za-z_][A-Za-z0-9_]*\(/)
    if (state == 2 && starts) state = 0
    if (state == 0 && starts) {
        head = substr(code, 1, RLENGTH - 1)
        match(head, /[A-Za-z_][A-Za-z0-9_]*$/)
        name = substr(head, RSTART, RLENGTH)
        first = NR
        state = 1
        code = substr(code, length(head) + 1)   # from the "(" on
    }
    if (state == 1) {                           # a definition (first "{") or a prototype (first ";")?
        b = index(code, "{"); s = index(code, ";")
        if (b && (!s || b < s)) {
            tail = substr(code, b)
            if (gsub(/\{/, "{", tail) == gsub(/\}/, "}", tail)) { emit(name, first, NR); state = 0 }
            else state = 2
        } else if (s) state = 0
        next
    }
    if (state == 2 && line ~ /^\}[ \t]*$/) { emit(name, first, NR); state = 0 }
}' "$work/src.c" > "$work/functions"

[ -s "$work/functions" ] || { echo "doc-links: found no function definitions in $SRC" >&2; exit 1; }

# Each doc: every link checked (or fixed) against the table. Prints one
# message per problem, "FILE:LINE: ...", and writes the fixed text to
# $work/fixed; the last line of standard output is "stale unknown malformed".
status=0
stale_total=0
unfixable_total=0
for doc in "${docs[@]}"; do
    up=../
    case $doc in docs/*/*) up=../../ ;; esac
    awk -v doc="$doc" -v fix="$fix" -v fixed="$work/fixed" -v src="$up$SRC" '
    BEGIN {
        up = src; gsub(/\./, "\\.", up)  # the path as a regular expression
        form = "\\[`[A-Za-z_][A-Za-z0-9_]*\\(\\)`\\]\\(" up "#L[0-9]+-L[0-9]+\\)"
    }
    FNR == NR { first[$1] = $2; last[$1] = $3; next }
    {
        line = $0
        rest = line
        new = ""
        # the exact form: [`NAME()`](../volren.c#LA-LB)
        while (match(rest, form)) {
            link = substr(rest, RSTART, RLENGTH)
            before = substr(rest, 1, RSTART - 1)
            rest = substr(rest, RSTART + RLENGTH)
            name = substr(link, 3)
            name = substr(name, 1, index(name, "(") - 1)
            range = substr(link, index(link, "#L") + 2)
            range = substr(range, 1, length(range) - 1)         # "A-LB"
            a = substr(range, 1, index(range, "-") - 1)
            b = substr(range, index(range, "-L") + 2)
            if (!(name in first)) {
                printf "%s:%d: [`%s()`](%s#L%s-L%s): no function %s() in %s (defined at column 0, closed by a line \"}\"); correct the name by hand\n", \
                    doc, FNR, name, src, a, b, name, src
                unknown++
            } else if (a + 0 != first[name] || b + 0 != last[name]) {
                if (!fix)
                    printf "%s:%d: [`%s()`](%s#L%s-L%s) is stale: %s() is lines %d-%d of %s now\n", \
                        doc, FNR, name, src, a, b, name, first[name], last[name], src
                link = "[`" name "()`](" src "#L" first[name] "-L" last[name] ")"
                stale++
            }
            new = new before link
        }
        new = new rest
        # anything else that points into volren.c by line number cannot be kept current
        probe = new
        gsub(form, "", probe)
        if (index(probe, "volren.c#L")) {
            printf "%s:%d: a link to volren.c#L... that is not of the form [`NAME()`](%s#LA-LB); write it so\n", \
                doc, FNR, src
            malformed++
        }
        print new > fixed
    }
    END { printf "%d %d %d\n", stale, unknown, malformed }
    ' "$work/functions" "$doc" > "$work/report"
    sed '$d' "$work/report" >&2
    read -r stale unknown malformed < <(tail -n 1 "$work/report")
    if [ "$fix" = 1 ] && [ "$stale" -gt 0 ]; then
        # the whole new text into a file beside the doc (with its mode), then
        # renamed over it: the doc is never half written
        tmp=$(mktemp "$doc.tmp-XXXXXX")
        temps+=("$tmp")
        cp -p "$doc" "$tmp"
        cat "$work/fixed" > "$tmp"
        mv "$tmp" "$doc"
        echo "doc-links: $doc: fixed $stale link range(s)"
        stale=0
    fi
    rm -f "$work/fixed"
    stale_total=$((stale_total + stale))
    unfixable_total=$((unfixable_total + unknown + malformed))
done

if [ "$stale_total" -gt 0 ]; then
    echo "doc-links: $stale_total link(s) to $SRC point at old line numbers: run make doc-links (tests/doc-links.sh --fix)" >&2
    status=1
fi
if [ "$unfixable_total" -gt 0 ]; then
    echo "doc-links: $unfixable_total link(s) to $SRC need a fix by hand (see above), then run make doc-links" >&2
    status=1
fi
if [ "$status" = 0 ] && [ "$fix" = 0 ]; then
    n=$(cat "${docs[@]}" | grep -o '\[`[A-Za-z_][A-Za-z0-9_]*()`\](\(\.\./\)*volren\.c#L[0-9]*-L[0-9]*)' | wc -l)
    echo "doc-links: all $n links to functions of $SRC in docs/ are current"
fi
exit "$status"
