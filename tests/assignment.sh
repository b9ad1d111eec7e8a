#!/usr/bin/env bash
# The assignment generator (docs/assignments.md). volren.c marks the code a
# student writes as regions:
#
#     /* SOLUTION BEGIN name
#        TODO: what to write, and the lecture's equation
#        STUB: code that compiles and returns a neutral value */
#     ... the solution ...
#     /* SOLUTION END */
#
# usage: tests/assignment.sh stub IN OUT [NAME...]    regions NAME (all if none) replaced by their stubs
#        tests/assignment.sh reinsert STUDENT SOLUTION OUT   the solution's regions put back
#        tests/assignment.sh tree DIR [NAME...]        the student tree: the repository, regions a stub
#        tests/assignment.sh check                     what CI checks (make assignment-check)
set -euo pipefail
list=tests/assignments.txt  # each region's own tests

# stub IN OUT NAMES: the student's form of each selected region is
#   /* SOLUTION BEGIN name */  /* TODO ... */  stub lines  /* SOLUTION END */
stub() {
  awk -v names=" ${3:-} " '
    function selected(n) { return names == "  " || index(names, " " n " ") }
    state == 0 && match($0, /^[ \t]*\/\* SOLUTION BEGIN [a-z_]+/) {
      indent = substr($0, 1, match($0, /[^ \t]/) - 1)
      name = $4
      if (!selected(name)) { print; next }
      state = 1; todo = ""; code = ""; first = 1; line = $0
      sub(/^[ \t]*\/\* SOLUTION BEGIN [a-z_]+:?[ \t]*/, "", line)
    }
    state == 0 { print; next }
    state == 1 {
      if (!first) line = $0
      first = 0
      done = sub(/[ \t]*\*\/[ \t]*$/, "", line)
      sub(/^[ \t]+/, "", line)
      if (line ~ /^STUB:/) { sub(/^STUB:[ \t]*/, "", line); code = code indent line "\n" }
      else if (line != "") todo = todo (todo == "" ? indent "/* " : "\n" indent "   ") line
      line = ""
      if (done) {
        print indent "/* SOLUTION BEGIN " name " */"
        print todo " */"
        printf "%s", code
        state = 2
      }
      next
    }
    state == 2 && /^[ \t]*\/\* SOLUTION END \*\// { print; state = 0 }
    END { if (state) { print "unterminated SOLUTION region " name > "/dev/stderr"; exit 1 } }
  ' "$1" > "$2"
}

# reinsert STUDENT SOLUTION OUT: every region of STUDENT becomes the region
# of the same name and order in SOLUTION, header and all.
reinsert() {
  awk '
    FNR == NR {  # the solution: remember each region, in order per name
      if (match($0, /^[ \t]*\/\* SOLUTION BEGIN [a-z_]+/)) { key = $4 "#" (++count[$4]); region[key] = "" }
      if (key != "") region[key] = region[key] $0 "\n"
      if ($0 ~ /^[ \t]*\/\* SOLUTION END \*\//) key = ""
      next
    }
    !inside && match($0, /^[ \t]*\/\* SOLUTION BEGIN [a-z_]+/) {
      key = $4 "#" (++seen[$4])
      if (!(key in region)) { print "no solution for region " key > "/dev/stderr"; exit 1 }
      printf "%s", region[key]; inside = 1; next
    }
    inside { if ($0 ~ /^[ \t]*\/\* SOLUTION END \*\//) inside = 0; next }
    { print }
  ' "$2" "$1" > "$3"
}

# tree DIR [NAMES]: the files git tracks, with volren.c's regions NAMES
# (all if none) stubbed.
tree() {
  rm -rf "$1" && mkdir -p "$1"
  git ls-files -z | tar --null -T - -cf - | tar -xf - -C "$1"
  stub volren.c "$1/volren.c" "${2:-}"
  { printf '> **A student tree**, made by `make assignment`: the SOLUTION regions of\n'
    printf '> `volren.c` (%s) are stubs to write. docs/assignments.md says\n' "$(grep -o 'SOLUTION BEGIN [a-z_]* \*/' "$1/volren.c" | awk '!s[$3]++ { printf "%s%s", n++ ? ", " : "", $3 }')"
    printf '> what to write, which tests check it, and what to hand in.\n>\n'
    printf '> While you work: `make check` runs the test suite alone (under half a\n'
    printf '> minute); `./tests/test_volren NAME` runs one test, and a glob such as\n'
    printf "> \`./tests/test_volren 'phase_*'\` those whose names match it. \`make test\`\n"
    printf '> runs everything: the suite built three ways, sanitizers, valgrind, fuzzing.\n\n'
    cat README.md; } > "$1/README.md"
  (cd "$1" && tests/doc-links.sh --fix >/dev/null)  # the docs' links, to the stubbed file's lines
}

# regions: the names of volren.c's regions, once each, in order
regions() { grep -o 'SOLUTION BEGIN [a-z_]*' volren.c | awk '!seen[$3]++ { print $3 }'; }
tests_of() { awk -v r="$1" '$1 == r { $1 = ""; print }' "$list"; }

# check: the three facts CI checks.
#  1. the student tree builds without a warning (-Werror);
#  2. with any one region a stub, each of its own tests fails;
#  3. the solution re-inserted gives volren.c back, byte for byte, and passes.
check() {
  local work r t
  if ! grep -q '^ *STUB:' volren.c; then echo "volren.c holds no solutions (a student tree): nothing to check"; return 0; fi
  work=$(mktemp -d)
  trap 'rm -rf "$work"' RETURN
  for r in $(regions); do
    [ -n "$(tests_of "$r")" ] || { echo "$list: region '$r' of volren.c has no tests"; return 1; }
    for t in $(tests_of "$r"); do
      grep -q "$t" docs/assignments.md || { echo "docs/assignments.md does not name $r's test $t"; return 1; }
    done
  done
  echo "== 1. the student tree (every region a stub) builds without warnings"
  tree "$work/student"
  make -s -C "$work/student" CI=1 volren tests/test_volren
  echo "== 2. with one region a stub, its own tests fail"
  for r in $(regions); do  # a copy of the sources with region r a stub, tests run from here
    mkdir -p "$work/$r/tests"
    cp Makefile volren.h "$work/$r/" && cp tests/*.c tests/*.h tests/deps.sh "$work/$r/tests/"
    stub volren.c "$work/$r/volren.c" "$r"
    make -s -C "$work/$r" CI=1 tests/test_volren
    for t in $(tests_of "$r"); do
      if "$work/$r/tests/test_volren" "$t" >/dev/null 2>&1; then
        echo "FAIL: with region '$r' a stub, test $t still passes"; return 1
      fi
      echo "   $r: $t fails"
    done
  done
  echo "== 3. the solution re-inserted is volren.c again, and its tests pass"
  mkdir -p "$work/back/tests"
  cp Makefile volren.h "$work/back/" && cp tests/*.c tests/*.h tests/deps.sh "$work/back/tests/"
  reinsert "$work/student/volren.c" volren.c "$work/back/volren.c"
  cmp volren.c "$work/back/volren.c"
  make -s -C "$work/back" CI=1 tests/test_volren
  for r in $(regions); do
    for t in $(tests_of "$r"); do
      "$work/back/tests/test_volren" "$t" >/dev/null 2>&1 || { echo "FAIL: $t fails with the solution"; return 1; }
    done
  done
  echo "   volren.c is back, byte for byte; the tests of all $(regions | wc -l) regions pass"
}

case "${1:-}" in
  stub) [ $# -ge 3 ] || { echo "usage: $0 stub IN OUT [NAME...]"; exit 2; }; in=$2 out=$3; shift 3; stub "$in" "$out" "$*" ;;
  reinsert) [ $# -eq 4 ] || { echo "usage: $0 reinsert STUDENT SOLUTION OUT"; exit 2; }; reinsert "$2" "$3" "$4" ;;
  tree) [ $# -ge 2 ] || { echo "usage: $0 tree DIR [NAME...]"; exit 2; }; dir=$2; shift 2
        tree "$dir" "$*"; echo "wrote the student tree $dir, with stubs for: ${*:-$(regions | xargs)}" ;;
  check) check ;;
  *) sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'; exit 2 ;;
esac
