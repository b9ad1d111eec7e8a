# Helpers shared by tests/bench.sh and tests/estimators.sh (sourced, not run).

# stat NAME LINE: the value after NAME in a "stats:" line of volren --stats
stat() { awk -v k="$1" '{ for (i = 1; i < NF; i++) if ($i == k) print $(i + 1) }' <<<"$2"; }
# calc EXPR: an awk expression's value
calc() { awk "BEGIN { print $* }"; }
# with_march SCENE SETTINGS OUT: a copy of SCENE with SETTINGS appended to its
# march line; a relative grid file, found next to the scene, becomes absolute
with_march() {
  local dir
  dir=$(cd "$(dirname "$1")" && pwd)
  sed -e "s/^march .*/& $2/" -e "s|density grid \([^/ ][^ ]*\)|density grid $dir/\1|" "$1" > "$3"
}
# diffcol N A B: column N of the R row of `volren diff A B` (2 rmse,
# 3 rel_rmse, 4 mean_abs), with the volren of $vr, else ./volren
diffcol() { local out; out=$("${vr:-./volren}" diff "$2" "$3"); awk -v c="$1" 'NR == 2 { print $c }' <<<"$out"; }
