#!/usr/bin/env bash
# Mutation testing of the assignments (docs/assignments.md, "Wrong solutions
# the tests catch"): plausible wrong solutions, made from each region's own
# solution line by line, one change at a time:
#
#   flip    a binary operator: + and -, * and /, < and <=, > and >=, == and !=
#   negate  a unary minus dropped
#   vector  add() for sub() and back, max2() for min2() and back
#   drop    a term or a factor: add(a, b), mul(a, b) or scale(a, k) becomes
#           one of its arguments; a statement deleted
#   const   a number changed: 0 -> 1, 1 -> 2, n -> n + 1
#   swap    a name for its neighbour: m.dz for m.step (dt), .x for .z,
#           i0 for i1, o->min for o->max, sigma_s for sigma_a, d[k] for 1, ...
#
# Each mutant replaces its line in volren.c (at one level, the other regions
# solved), builds the suite and runs the region's own tests
# (tests/assignments.txt), each in its own process with a timeout. A mutant
# is caught when one of them fails; one that does not compile is stillborn
# and not counted. Survivors are listed: each is either equivalent to the
# solution (no input can tell them apart) or a gap in the tests.
#
# Besides the assignments' regions there is the region "path": the path
# tracer's own code, the >>path section of volren.c outside the two bonus
# regions (its flights, next-event estimation, direction sampling, the loop
# of path_terms), less comments and function heads, each mutant judged by
# the path tests (path_tests below), the fastest first. The region
# "majorant" is the same for the >>majorant and >>ratio sections (the
# majorant grid and its walk, track(), the check of the bounds, ratio
# tracking), judged by the tests of the majorant grid, of the two trackers
# and of the path tracer (majorant_tests).
#
# At the full level an assignment's code is also the frame of the later
# ones (assignment 1 writes the camera march that adds emission and
# in-scattering), so there a mutant is judged by the tests of its
# assignment and of every later one; --own judges it by its own alone.
#
# usage: tests/mutants.sh [--level guided|full] [--own] [--jobs N] [--sanitize] [ASSIGNMENT... | path | majorant]
#        (--sanitize: the suite built with ASan and UBSan, as make test
#        builds it too, so that a memory error is caught even where the
#        value it reads happens to be right)
#        (all assignments, path and majorant by default; prints a table and the survivors,
#        and keeps them in mutants.txt)
set -euo pipefail
lvl=guided jobs=2 names="" san="" own=""
while [ $# -gt 0 ]; do
  case $1 in
    --level) lvl=$2; shift 2 ;;
    --jobs) jobs=$2; shift 2 ;;
    --sanitize) san=1; shift ;;
    --own) own=1; shift ;;
    *) names="$names $1"; shift ;;
  esac
done
list=tests/assignments.txt
work=$(mktemp -d /tmp/volren-mutants-XXXXXX)
trap 'rm -rf "$work"' EXIT
tests/assignment.sh level "$lvl" volren.c "$work/volren.c"
[ -n "${names// /}" ] || names="$(awk '!/^#/ && NF && !seen[$1]++ { print $1 }' "$list" | xargs) path majorant"

# The tests that judge a mutant of the path region, the fastest first.
path_tests="sampled_directions_should_agree_with_uniform_ones_weighted_by_f_over_pdf
  path_radiance_in_an_emission_gradient_should_match_its_closed_form
  a_majorant_too_low_should_be_counted_and_ratio_tracking_stay_unbiased
  free_flights_should_be_exponential_in_a_homogeneous_medium delta_tracking_transmittance_should_be_unbiased
  path_emission_absorption_should_match_closed_form path_emission_should_be_counted_along_the_track_in_constant_spans
  path_chromatic_media_should_be_unbiased_per_channel
  runs_statistics_should_be_the_sum_of_the_renders path_image_should_match_its_reference_within_noise
  max_depth_should_count_medium_emission_as_an_interaction path_depth_one_should_equal_the_march_single_scattering
  path_furnace_should_converge_to_one hg_sampling_should_follow_its_pdf
  integrator_march_should_be_the_default_and_path_thread_independent"
# And those of the majorant region: the trackers' own tests first.
majorant_tests="majorant_grid_should_bound_every_cell majorant_walk_should_bound_every_segment
  grid_cells_should_bound_exactly_their_voxels puff_cells_should_be_as_tight_as_their_densities
  failed_allocations_should_return_nomem_with_a_message
  ratio_tracking_should_be_unbiased ratio_tracking_should_multiply_constant_spans
  russian_roulette_should_keep_shadow_transmittance_unbiased
  majorant_grid_should_cut_the_null_collisions majorant_grid_should_leave_path_images_unchanged_in_distribution
  $path_tests"

# generate FILE NAMES: one mutant a line, "number<TAB>region<TAB>operator<TAB>the line mutated",
# from the code lines of the regions NAMES (comments and braces skipped).
generate() {
  awk -v names=" $2 " '
    function emit(op, text) {  # the mutated code, and the comment of the line again
      if (text != $0 && !((NR, text) in done)) { done[NR, text] = 1; printf "%d\t%s\t%s\t%s\n", NR, region, op, text == "" ? "" : text comment }
    }
    # every occurrence of the literal string a, in turn, replaced by b
    function each(op, a, b,    i, from) {
      from = 1
      while ((i = index(substr($0, from), a)) > 0) {
        i += from - 1
        emit(op, substr($0, 1, i - 1) b substr($0, i + length(a)))
        from = i + length(a)
      }
    }
    # the end of the call whose "(" is at position open: the position of
    # its ")" and, in comma, that of its first top-level comma
    function call_end(open,    depth, i, c) {
      depth = 0; comma = 0
      for (i = open; i <= length($0); i++) {
        c = substr($0, i, 1)
        if (c == "(") depth++
        else if (c == ")") { if (--depth == 0) return i }
        else if (c == "," && depth == 1 && !comma) comma = i
      }
      return 0
    }
    # drop: each call of f(a, b) replaced by a, and (both) by b
    function drop_args(f, both,    from, i, open, shut, a, b) {
      from = 1
      while ((i = index(substr($0, from), f "(")) > 0) {
        i += from - 1
        from = i + length(f) + 1
        if (i > 1 && substr($0, i - 1, 1) ~ /[A-Za-z_0-9]/) continue  # a longer name
        open = i + length(f)
        shut = call_end(open)
        if (shut && comma) {
          a = substr($0, open + 1, comma - open - 1)
          b = substr($0, comma + 1, shut - comma - 1); sub(/^ /, "", b)
          emit("drop", substr($0, 1, i - 1) a substr($0, shut + 1))
          if (both) emit("drop", substr($0, 1, i - 1) b substr($0, shut + 1))
        }
      }
    }
    # negate: each unary minus, after "(", "," or " ", dropped
    function negations(    i, c) {
      for (i = 2; i < length($0); i++)
        if (substr($0, i, 1) == "-" && substr($0, i - 1, 1) ~ /[(, ]/ && substr($0, i + 1, 1) ~ /[A-Za-z0-9_(]/)
          emit("negate", substr($0, 1, i - 1) substr($0, i + 1))
    }
    function numbers(    s, from, i, n, m, repl) {
      from = 1
      while (match(substr($0, from), /[0-9]+(\.[0-9]+)?/)) {
        i = from + RSTART - 1; n = substr($0, i, RLENGTH)
        if (i > 1 && substr($0, i - 1, 1) ~ /[A-Za-z_0-9.]/) { from = i + RLENGTH; continue }  # in a name: i0, v3s
        m = n + 0
        repl = m == 0 ? "1" : m == 1 ? "2" : (m + 1) ""
        if (n ~ /\./ && repl !~ /\./) repl = repl ".0"
        emit("const", substr($0, 1, i - 1) repl substr($0, i + RLENGTH))
        from = i + RLENGTH
      }
    }
    # whether the next line starts inside a comment, after line s
    function comment_state(s, state,    i, c2) {
      for (i = 1; i < length(s); i++) {
        c2 = substr(s, i, 2)
        if (!state && c2 == "/*") { state = 1; i++ }
        else if (state && c2 == "*/") { state = 0; i++ }
      }
      return state
    }
    { was_comment = in_comment; in_comment = comment_state($0, in_comment) }
    />>majorant  Majorants/ { own_part = "majorant" }
    />>noise  The gradient noise/ { own_part = "" }
    />>path  The volumetric path tracer/ { own_part = "path" }
    /Part III: the framework/ { own_part = "" }
    /^[ \t]*\/\* SOLUTION BEGIN [a-z_]+/ { region = $4; inside = index(names, " " region " ") > 0; head = 1; solution = 1 }
    inside && head { if ($0 ~ /\*\/[ \t]*$/) head = 0; next }
    /^[ \t]*\/\* SOLUTION END \*\// { inside = 0; solution = 0; next }
    # the path and majorant regions: their sections outside the regions of
    # assignments, less comments and the heads of functions
    !solution { region = own_part; inside = own_part != "" && index(names, " " own_part " ") > 0 }
    inside && (region == "path" || region == "majorant") && (was_comment || $0 ~ /^(static|typedef|enum|#)/) { next }
    !inside { next }
    /^[ \t]*(\/\*|\*|$|[{}][ \t]*$)/ { next }  # comments, blank lines, lone braces
    /^[ \t]*#/ { next }
    {
      comment = ""  # a comment at the end of the line is not mutated
      if ((c = index($0, "/*")) > 0) { comment = substr($0, c); $0 = substr($0, 1, c - 1) }
      each("flip", " + ", " - "); each("flip", " - ", " + ")
      each("flip", " * ", " / "); each("flip", " / ", " * ")
      each("flip", " < ", " <= "); each("flip", " <= ", " < ")
      each("flip", " > ", " >= "); each("flip", " >= ", " > ")
      each("flip", " == ", " != "); each("flip", " != ", " == ")
      negations()
      each("vector", "add(", "sub("); each("vector", "sub(", "add(")
      each("vector", "max2(", "min2("); each("vector", "min2(", "max2(")
      drop_args("add", 1); drop_args("mul", 1); drop_args("scale", 0)
      each("swap", "m.dz", "m.step"); each("swap", "m->dz", "m->step"); each("swap", ", dz)", ", 1)")
      each("swap", ".x", ".z"); each("swap", ".z", ".x"); each("swap", ".y", ".x")
      each("swap", "i0[", "i1["); each("swap", "i1[", "i0[")
      each("swap", "[0]", "[2]"); each("swap", "[2]", "[0]"); each("swap", "[1]", "[0]")
      each("swap", "o->min", "o->max"); each("swap", "o->max", "o->min")
      each("swap", "sigma_s", "sigma_a"); each("swap", "d[k]", "1")
      each("swap", "w_camera", "scale(w_camera, -1)")
      each("swap", "nx,", "nxy,"); each("swap", "* nx", "* nxy")
      numbers()
      if ($0 ~ /;[ \t]*$/ && $0 !~ /^[ \t]*(return|(const )?(double|int|long|size_t|vr_vec3|ray|march|float)[ \t])/) emit("drop", "")
    }
  ' "$1"
}

generate "$work/volren.c" "$names" > "$work/all.tsv"
total=$(wc -l < "$work/all.tsv")
echo "== $total mutants of the $lvl level's regions ($names), $jobs at a time$([ "$lvl" = full ] && [ -z "$own" ] && echo ", each judged by the tests of its assignment and the later ones")"

# one N: build mutant N (line N of all.tsv) and run its region's tests
one() {
  local n=$1 line region op text dir t tests verdict=survived
  IFS=$'\t' read -r line region op text < <(sed -n "${n}p" "$work/all.tsv")
  dir="$work/m$n"
  mkdir -p "$dir/tests"
  cp Makefile volren.h "$dir/" && cp tests/*.c tests/*.h tests/deps.sh "$dir/tests/"
  awk -v n="$line" -v text="$text" 'NR == n { if (text != "") print text; next } { print }' "$work/volren.c" > "$dir/volren.c"
  if ! make -s -C "$dir" OPT="-O1 -ffp-contract=off" OPENMP=0 SANITIZE="$san" tests/test_volren >/dev/null 2>&1; then
    verdict=stillborn
  else
    tests=$(awk -v a="$region" -v later="$later" '$1 == a { mine = 1 } ($1 == a || (later && mine && !/^#/ && NF)) && $3 !~ /^handin:/ { print $3 }' "$list")
    [ "$region" = path ] && tests=$path_tests
    [ "$region" = majorant ] && tests=$majorant_tests
    for t in $tests; do
      if ! timeout 60 "$dir/tests/test_volren" "$t" >/dev/null 2>&1; then verdict="caught by $t"; break; fi
    done
  fi
  rm -rf "$dir"
  printf '%s\t%s\t%s\t%s\t%s\n' "$region" "$line" "$op" "$verdict" "$text"
}
export -f one
later=$([ "$lvl" = full ] && [ -z "$own" ] && echo 1 || true)
export work list san later path_tests majorant_tests
seq 1 "$total" | xargs -P "$jobs" -I{} bash -c 'one {}' > "$work/results.tsv"
sort -t$'\t' -k1,1 -k2,2n "$work/results.tsv" > mutants.txt

awk -F'\t' '
  { n[$1]++; if ($4 == "stillborn") still[$1]++; else if ($4 == "survived") surv[$1]++; else caught[$1]++
    if (!($1 in order)) { order[$1] = ++k; name[k] = $1 } }
  END {
    printf "%-14s %7s %9s %7s %8s %6s\n", "assignment", "mutants", "stillborn", "caught", "survived", "score"
    for (i = 1; i <= k; i++) { a = name[i]; live = caught[a] + surv[a]
      printf "%-14s %7d %9d %7d %8d %5.1f%%\n", a, n[a], still[a], caught[a], surv[a], live ? 100 * caught[a] / live : 100
      T += n[a]; S += still[a]; C += caught[a]; U += surv[a] }
    printf "%-14s %7d %9d %7d %8d %5.1f%%\n", "all", T, S, C, U, C + U ? 100 * C / (C + U) : 100
  }' mutants.txt
echo "== the survivors (volren.c at the $lvl level, line: operator: the line mutated)"
awk -F'\t' '$4 == "survived" { t = $5; sub(/^[ \t]+/, "", t); printf "%s %s: %s: %s\n", $1, $2, $3, t == "" ? "(line deleted)" : t }' mutants.txt
