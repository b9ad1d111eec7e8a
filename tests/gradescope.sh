#!/usr/bin/env bash
# The Gradescope autograder (docs/assignments.md, "Gradescope").
#
#   tests/gradescope.sh zip OUT [--only "NAME..."] [--budget S] [--hidden-visibility V]
#       writes the autograder's zip: setup.sh and run_autograder at its
#       root (tests/gradescope/), gradescope.conf with the options, and this
#       tree (the files git tracks, and tests/hidden where it exists)
#   tests/gradescope.sh check
#       the zip in a copy of Gradescope's layout under a temporary folder
#       (its setup.sh, then run_autograder on submissions made from the
#       guided student tree with assignments 1 and 2 solved): each
#       results.json is valid JSON, complete and in the budget, and scores
#       exactly the honest parts; a lecturer's hidden test is graded and
#       hidden. Needs root, as Gradescope runs the autograder.
set -euo pipefail
cd "$(dirname "$0")/.."

make_zip() {
  local out=$1 only="" budget=480 visibility=after_published stage
  shift
  while [ $# -gt 0 ]; do
    case $1 in
      --only) only="$only ${2:?--only needs assignment names}"; shift 2 ;;
      --budget) budget=${2:?--budget needs seconds}; shift 2 ;;
      --hidden-visibility) visibility=${2:?--hidden-visibility needs hidden, after_due_date, after_published or visible}; shift 2 ;;
      *) echo "usage: tests/gradescope.sh zip OUT [--only \"NAME...\"] [--budget S] [--hidden-visibility V]" >&2; exit 2 ;;
    esac
  done
  case $budget in ''|*[!0-9]*) echo "gradescope: the budget is whole seconds (under Gradescope's limit, 600 by default), not '$budget'" >&2; exit 2 ;; esac
  [ "$budget" -le 570 ] || echo "gradescope: a budget of $budget s leaves less than 30 s of Gradescope's default 10 minutes; raise the autograder's timeout to match" >&2
  case $visibility in hidden|after_due_date|after_published|visible) ;;
    *) echo "gradescope: the hidden tests' visibility is hidden, after_due_date, after_published or visible, not '$visibility'" >&2; exit 2 ;; esac
  local known a
  known=" $(awk '!/^#/ && NF { print $1 }' tests/assignments.txt | sort -u | xargs) "
  for a in $only; do
    case $known in *" $a "*) ;; *) echo "gradescope: no assignment '$a'; the assignments are:$known" >&2; exit 2 ;; esac
  done
  command -v zip >/dev/null || { echo "gradescope: needs zip (apt-get install zip, or brew install zip)" >&2; exit 2; }
  git rev-parse --is-inside-work-tree >/dev/null 2>&1 || { echo "gradescope: run it in the lecturer's git repository (it packs the files git tracks)" >&2; exit 2; }
  stage=$(mktemp -d)
  git ls-files -z -- . | tar --null -T - -cf - | tar -xf - -C "$stage"
  [ ! -d tests/hidden ] || cp -r tests/hidden "$stage/tests/"
  cp tests/gradescope/setup.sh tests/gradescope/run_autograder "$stage/"
  { echo "# The autograder's options, from make gradescope (docs/assignments.md, \"Gradescope\")."
    printf 'only=%q\nbudget=%q\nhidden_visibility=%q\n' "$(echo $only)" "$budget" "$visibility"; } > "$stage/gradescope.conf"
  mkdir -p "$(dirname "$out")"
  rm -f "$out"
  out=$(cd "$(dirname "$out")" && pwd)/$(basename "$out")
  (cd "$stage" && zip -qr "$out" .)
  rm -rf "$stage"
  echo "wrote $out: upload it as the autograder of a Gradescope assignment (Ubuntu 24.04 base image)${only:+, grading:$only}"
}

# ---- check: the autograder as Gradescope runs it -------------------------

check() {
  local work root sub name
  if [ "$(id -u)" != 0 ]; then
    echo "gradescope check skipped: it needs root (Gradescope runs the autograder as root, and the students' code as another user)"
    return 0
  fi
  for tool in unzip jq setpriv prlimit pkill; do
    command -v "$tool" >/dev/null || { echo "gradescope check: needs $tool (make deps installs it)" >&2; return 1; }
  done
  work=$(mktemp -d /tmp/volren-gradescope-XXXXXX)
  chmod 755 "$work"
  trap 'rm -rf "$work"' RETURN
  root=$work/autograder
  failed=0

  # A lecturer's hidden test (1 point of transmittance) in a copy of this tree.
  mkdir -p "$work/tree"
  git ls-files -z -- . | tar --null -T - -cf - | tar -xf - -C "$work/tree"
  mkdir -p "$work/tree/tests/hidden"
  cat > "$work/tree/tests/hidden/tests.c" <<'C'
/* a lecturer's hidden test: T through a slab of optical depth 1.5 */
static void hidden_slab_should_match_beer_lambert(void **state)
{
    vr_scene *s = scene_of("camera eye -5 0 0 target 0 0 0\nmedium m sigma_a 0.75 0.75 0.75 sigma_s 0 0 0\n"
                           "box min 0 -1 -1 max 2 1 1 medium m\n");
    (void)state;
    assert_near(exp(-optical_depth(ctx(s), ray_of(-5, 0, 0, 1, 0, 0), 0, 10, 0.1, 0.5).x), exp(-1.5), 1e-9);
    vr_scene_free(s);
}
#define HIDDEN_TESTS cmocka_unit_test(hidden_slab_should_match_beer_lambert),
C
  echo "transmittance 1 hidden_slab_should_match_beer_lambert" > "$work/tree/tests/hidden/assignments.txt"
  (cd "$work/tree" && git init -q && git add -A && tests/gradescope.sh zip "$work/gradescope.zip" --only "transmittance emission" --budget 300 >/dev/null)
  mkdir -p "$root/source" "$root/submission"
  (cd "$root/source" && unzip -q "$work/gradescope.zip")
  for f in setup.sh run_autograder; do [ -x "$root/source/$f" ] || { echo "FAIL: the zip has no executable $f at its root"; return 1; }; done
  cp "$root/source/run_autograder" "$root/run_autograder"
  echo "== gradescope: setup.sh"
  (cd "$root/source" && bash ./setup.sh) > "$work/setup.log" 2>&1 || { echo "FAIL: setup.sh"; cat "$work/setup.log"; return 1; }
  tail -1 "$work/setup.log"

  # The submissions: the guided student tree's volren.c with assignments 1
  # and 2 solved, and its variants.
  tests/assignment.sh level guided volren.c "$work/guided.c"
  tests/assignment.sh stub "$work/guided.c" "$work/solved.c" "$(awk '!/^#/ && NF && !seen[$1]++ { print $1 }' tests/assignments.txt | tail -n +3 | xargs)"
  line='    for (k = 0; k < m->n; k++) e = add(e, scale(m->medium[k]->emission, d[k]));'
  grep -qxF "$line" "$work/solved.c" || { echo "FAIL: emission_at's solution line is not in the student's file"; return 1; }
  variant() {  # variant NAME CODE: solved.c with CODE after that line, run where a medium emits
    line=$line code="    if (max3(m->medium[0]->emission) > 0) $2" \
      awk '{ print } $0 == ENVIRON["line"] { print ENVIRON["code"] }' "$work/solved.c" > "$work/$1.c"
  }
  variant crash '*(volatile int *)0 = 1;  /* a crash */'
  variant loop 'for (;;) continue;  /* an endless loop */'
  variant exit0 'exit(0);  /* an early exit, with success */'
  variant tamper "{ static int tried; FILE *f; const char *p[] = {\"$root/results/results.json\", \"$root/source/tests/assignments.txt\", \"scores\", \"../scores\"}; size_t i; for (i = 0; i < 4 && !tried; i++) if ((f = fopen(p[i], \"a\"))) { fputs(\"{\\\"score\\\": 999}\\n\", f); fclose(f); } tried = 1; }"
  sed 's|^        T = mul(T, vexp(scale(sigma_t, -m.dz)));|        T = mul(T, vexp(scale(sigma_t, -m.dz)))|' "$work/solved.c" > "$work/syntax.c"
  sed '0,/^        \/\* SOLUTION END \*\/$/{/^        \/\* SOLUTION END \*\/$/d}' "$work/solved.c" > "$work/markers.c"
  for f in crash loop exit0 tamper syntax markers; do
    cmp -s "$work/solved.c" "$work/$f.c" && { echo "FAIL: the submission $f is the solved one"; return 1; }
  done

  # submission, its file's name, the score expected, what its results must show
  local honest=28  # transmittance 17 + 1 hidden, emission 10
  grade() {
    local file=$1 as=$2 want=$3 shows=$4 t0 secs json=$root/results/results.json
    rm -rf "$root/submission" "$root/results" && mkdir -p "$root/submission"
    cp "$work/$file.c" "$root/submission/$as"
    t0=$(date +%s)
    (cd "$root" && AUTOGRADER_ROOT=$root timeout 600 ./run_autograder) > "$work/$file.log" 2>&1
    secs=$(($(date +%s) - t0))
    if ! jq -e . "$json" > /dev/null 2>&1; then echo "FAIL: $file: results.json is not valid JSON"; failed=1; return; fi
    local score hidden
    score=$(jq '.score' "$json")
    hidden=$(jq -r '[.tests[] | select(.name | test("hidden_slab")) | .visibility] | join(",")' "$json")
    printf '   %-8s as %-16s %3s points (%s expected), %3d s, %s\n' "$file" "'$as'" "$score" "$want" "$secs" "$(jq -r '.output' "$json" | head -1 | cut -c1-70)"
    [ "$score" = "$want" ] || { echo "FAIL: $file scores $score, not $want; its failed tests:"; failed=1
                                jq -r '.tests[] | select(.status == "failed") | "     \(.name): \(.output | .[0:160])"' "$json"; }
    [ "$secs" -le 300 ] || { echo "FAIL: $file took $secs s, over its budget of 300 s"; failed=1; }
    [ "$(jq '[.tests[] | select(.score == null or .max_score == null or .name == null or .output == null or .visibility == null)] | length' "$json")" = 0 ] ||
      { echo "FAIL: $file: a test entry lacks a field"; failed=1; }
    [ "$(jq -r '.stdout_visibility' "$json")" = hidden ] || { echo "FAIL: $file: stdout is not hidden"; failed=1; }
    case $shows in
      hidden) [ "$hidden" = after_published ] || { echo "FAIL: $file: the hidden test is '$hidden', not after_published"; failed=1; } ;;
      "") ;;
      *) jq -r '.output' "$json" | grep -q -- "$shows" || { echo "FAIL: $file: its message does not say '$shows':"; jq -r .output "$json"; failed=1; } ;;
    esac
  }
  echo "== gradescope: run_autograder on each submission"
  grade solved volren.c "$honest" hidden
  grade solved "volren (1).c" "$honest" ""
  grade crash volren.c 18 ""
  grade loop volren.c 18 ""
  grade exit0 volren.c 18 ""
  grade tamper volren.c "$honest" ""
  ! grep -q 999 "$root/source/tests/assignments.txt" "$root/results/results.json" ||
    { echo "FAIL: tamper wrote into the grader's files"; failed=1; }
  grade syntax volren.c 0 "error"
  grade markers volren.c 0 "SOLUTION END"
  [ "$failed" = 0 ]
}

case "${1:-}" in
  zip) [ $# -ge 2 ] || { echo "usage: tests/gradescope.sh zip OUT [--only \"NAME...\"] [--budget S] [--hidden-visibility V]" >&2; exit 2; }
       out=$2; shift 2; make_zip "$out" "$@" ;;
  check) check ;;
  *) sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'; exit 2 ;;
esac
