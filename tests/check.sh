#!/usr/bin/env bash
# make check: the cmocka suite, its failures sorted by assignment
# (tests/assignments.txt). The first assignment, in the course's order,
# with a failed test is the one in progress: its failures are shown with
# their messages; each later assignment gets one line, and so do the tests
# that use the code of several assignments.
#
# usage: tests/check.sh                 the whole suite
#        tests/check.sh -a NAME         exactly the tests of assignment NAME,
#                                       its hand-ins too (rendered and compared
#                                       with their references)
#        tests/check.sh PATTERN         the tests whose names match (a glob)
set -uo pipefail
cd "$(dirname "$0")/.."
lists=tests/assignments.txt
[ -f tests/hidden/assignments.txt ] && lists="$lists tests/hidden/assignments.txt"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# the tests of an assignment, a line each: POINTS TEST
tests_of() { awk -v a="$1" '!/^#/ && NF && $1 == a { print $2, $3 }' $lists; }

if [ "${1:-}" = -a ]; then
  a=${2:?usage: tests/check.sh -a ASSIGNMENT}
  if [ -z "$(tests_of "$a")" ]; then
    echo "make check: no assignment '$a'; the assignments are: $(awk '!/^#/ && NF && !s[$1]++ { printf "%s ", $1 }' $lists)" >&2
    exit 2
  fi
  passed=0 failed=0
  while read -r points t; do
    case $t in
      handin:*)
        h=${t#handin:}
        if ./volren -q --seed 4242 -o "$work/$h.exr" "scenes/handin/$h.scene" > "$work/out" 2>&1 &&
           ./volren diff --z "$work/$h.exr" "tests/reference/handin/$h.exr" >> "$work/out" 2>&1; then
          ok=1; else ok=0; fi ;;
      *) if ./tests/test_volren "$t" > "$work/out" 2>&1; then ok=1; else ok=0; fi ;;
    esac
    if [ $ok = 1 ]; then
      passed=$((passed + 1)); printf '  ok    %s\n' "$t"
    else
      failed=$((failed + 1)); printf '  FAIL  %s\n' "$t"
      grep -v -e '^\[ RUN' -e '^\[  FAILED' -e '^\[====' -e '^\[  PASSED' -e 'FAILED TEST' -e '^ *$' "$work/out" |
        sed "s|$work/||g; s/^/        /" | head -20
    fi
  done < <(tests_of "$a")
  echo "$a: $passed of $((passed + failed)) tests pass"
  [ $failed = 0 ]
  exit
fi

./tests/test_volren "$@" > "$work/log" 2>&1
status=$?
if [ $status = 0 ]; then
  grep '^\[==========\]\|^\[  PASSED  \]' "$work/log"
  exit 0
fi
awk -v lists="$lists" '
  BEGIN {
    n = split(lists, files, " ")
    for (f = 1; f <= n; f++)
      while ((getline line < files[f]) > 0) {
        split(line, w, " ")
        if (line ~ /^#/ || w[3] == "" || w[3] ~ /^handin:/) continue
        if (!(w[1] in number)) { number[w[1]] = ++k; name[k] = w[1] }
        of[w[3]] = w[1]; count[w[1]]++
      }
  }
  /^\[ RUN      \] / { test = $4; block[test] = "" }
  test != "" { block[test] = block[test] $0 "\n" }
  /^\[       OK \] / || /^\[  SKIPPED \] / { test = "" }
  /^\[  FAILED  \] [a-z_0-9]+$/ && !seen[$4]++ {
    failed++; a = ($4 in of) ? of[$4] : ""; nf[a]++; list[a] = list[a] " " $4; test = ""
  }
  /^\[  PASSED  \] / { passed = $4 }
  END {
    for (i = 1; i <= k && !nf[name[i]]; i++) continue
    first = i
    if (first <= k) {
      a = name[first]
      printf "== assignment %d, %s: %d of its %d test(s) fail (make check A=%s runs its tests alone)\n\n", first, a, nf[a], count[a], a
      m = split(list[a], t, " ")
      for (j = 1; j <= m; j++) printf "%s\n", block[t[j]]
      for (i = first + 1; i <= k; i++) if (nf[name[i]])
        printf "== assignment %d, %s: %d of its %d test(s) fail%s\n", i, name[i], nf[name[i]], count[name[i]],
               nf[name[i]] == count[name[i]] ? " (not written yet?)" : ""
    }
    if (nf[""]) printf "== %d test(s) of the code of several assignments fail (they pass once all are written):%s\n", nf[""], list[""]
    if (first > k && nf[""]) {
      m = split(list[""], t, " ")
      for (j = 1; j <= m; j++) printf "\n%s", block[t[j]]
    }
    printf "\n%d test(s) passed, %d failed; ./tests/test_volren NAME runs one of them with its whole output\n", passed, failed
  }' "$work/log"
exit "$status"
