#!/usr/bin/env bash
# Grading (docs/assignments.md, "Grading"): every test of every assignment
# in its own process, with a timeout, so that a crash or an endless loop
# costs only that test's points. The points are those of
# tests/assignments.txt (and of tests/hidden/assignments.txt, the
# lecturer's hidden tests, where that exists). Prints a table and writes
# Gradescope's results.json.
#
# usage: tests/grade.sh [--student FILE] [--only NAME...] [--results FILE] [--timeout S]
#   with no --student: grades this tree as it is (a student's, or the solution);
#   --student FILE: a student's volren.c, whose regions (of the assignments
#     --only names, default all) go into this tree's volren.c: the rest of
#     the student's file is not graded, and the assignments not named keep
#     the solution;
#   --only: grades only the assignments named (a hand-in at stage 3:
#     --only "transmittance emission phase").
set -euo pipefail
student="" only="" results=results.json limit=${GRADE_TIMEOUT:-120}
while [ $# -gt 0 ]; do
  case $1 in
    --student) student=${2:?--student needs a file}; shift 2 ;;
    --only) only="$only ${2:?--only needs assignment names}"; shift 2 ;;
    --results) results=${2:?--results needs a file}; shift 2 ;;
    --timeout) limit=${2:?--timeout needs seconds}; shift 2 ;;
    *) sed -n '2,17p' "$0" | sed 's/^# \{0,1\}//'; exit 2 ;;
  esac
done
lists=tests/assignments.txt
[ -f tests/hidden/assignments.txt ] && lists="$lists tests/hidden/assignments.txt"
known=" $(awk '!/^#/ && NF { print $1 }' $lists | sort -u | xargs) "
for a in $only; do
  case $known in *" $a "*) ;; *) echo "grade: no assignment '$a'; the assignments are:$known"; exit 2 ;; esac
done

work=$(mktemp -d /tmp/volren-grade-XXXXXX)
trap 'rm -rf "$work"' EXIT
mkdir -p "$work/tests"
cp Makefile volren.h "$work/" && cp tests/*.c tests/*.h tests/deps.sh "$work/tests/"
[ -d tests/hidden ] && cp -r tests/hidden "$work/tests/"
cp -r scenes "$work/" 2>/dev/null || true
if [ -n "$student" ]; then
  [ -r "$student" ] || { echo "grade: cannot read $student"; exit 2; }
  tests/assignment.sh reinsert volren.c "$student" "$work/volren.c" ${only:+--only $only}
else
  cp volren.c "$work/volren.c"
fi
if ! make -s -C "$work" tests/test_volren > "$work/build.log" 2>&1; then
  echo "grade: the tree does not build, so every test scores 0:"; tail -20 "$work/build.log"
fi

# one line per test: assignment, points, name, passed (1/0), its output
: > "$work/scores"
awk '!/^#/ && NF { print $1, $2, $3 }' $lists | while read -r a points t; do
  [ -z "${only// /}" ] || case " $only " in *" $a "*) ;; *) continue ;; esac
  out="$work/out"
  if [ -x "$work/tests/test_volren" ] && (cd "$work" && timeout "$limit" tests/test_volren "$t") > "$out" 2>&1; then
    pass=1
  else
    rc=$?
    pass=0
    [ -x "$work/tests/test_volren" ] || echo "the tree does not build" > "$out"
    [ "$rc" != 124 ] || echo "stopped after $limit s (an endless loop?)" >> "$out"
  fi
  printf '%s\t%s\t%s\t%s\t' "$a" "$points" "$t" "$pass" >> "$work/scores"
  { grep -v '^\[ *\(RUN\|OK\|PASSED\|==========\)' "$out" || true; } | head -c 1500 | tr '\n\t' '\036 ' >> "$work/scores"
  echo >> "$work/scores"
done

awk -F'\t' '
  { got = $4 ? $2 : 0; score[$1] += got; max[$1] += $2; total += got; all += $2
    if (!($1 in order)) { order[$1] = ++k; name[k] = $1 }
    printf "%-14s %-66s %2d/%d\n", $1, $3, got, $2 }
  END {
    print ""
    for (i = 1; i <= k; i++) printf "%-14s %3d/%d\n", name[i], score[name[i]], max[name[i]]
    printf "%-14s %3d/%d\n", "total", total, all
  }' "$work/scores"

# results.json: Gradescope's autograder format (a "tests" list of name,
# score, max_score, output), strings escaped for JSON.
awk -F'\t' '
  function json(s) {
    gsub(/\\/, "\\\\", s); gsub(/"/, "\\\"", s); gsub(/\036/, "\\n", s)
    gsub(/[\001-\037]/, " ", s)
    return "\"" s "\""
  }
  { got = $4 ? $2 : 0; total += got
    entry[++n] = sprintf("    {\"name\": %s, \"score\": %d, \"max_score\": %d, \"output\": %s}",
                         json($1 ": " $3), got, $2, json($4 ? "passed" : "failed\036" $5)) }
  END {
    printf "{\n  \"score\": %d,\n  \"tests\": [\n", total
    for (i = 1; i <= n; i++) printf "%s%s\n", entry[i], i < n ? "," : ""
    printf "  ]\n}\n"
  }' "$work/scores" > "$results.tmp" && mv "$results.tmp" "$results"
echo "wrote $results"
