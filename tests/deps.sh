#!/usr/bin/env bash
# make deps: checks what a target needs, and installs what is missing with
# apt-get (Debian, Ubuntu) as root or with sudo. Elsewhere it installs
# nothing: it prints one line naming what is missing and the command that
# installs it on this system (Homebrew, dnf, pacman), and fails.
#
# Usage: tests/deps.sh CC GROUP...; each target of the Makefile names the
# groups it uses, so that make and make run need the build's alone:
#   build   pkg-config, OpenEXR (3.1 or newer), stb_image_write.h (the pkg-config
#           module stb, else the header in an include directory, STB_DIRS below)
#   check   cmocka (make check)
#   test    clang with OpenMP, which also runs libFuzzer, and Python 3 (the
#           course tool's tests): make test
#   zip     zip (make gradescope)
#   ci      valgrind, zip and unzip (the Gradescope zip and its check): make ci
set -uo pipefail
cc=${1:-cc}
shift || true
groups=${*:-build check test ci}

# name  Debian  Homebrew  Fedora  Arch: one package per system, "-" where the
# system has none ("clang-omp" is clang's OpenMP runtime).
table="
pkg-config  pkg-config      pkg-config  pkgconf              pkgconf
openexr     libopenexr-dev  openexr     openexr-devel        openexr
cmocka      libcmocka-dev   cmocka      libcmocka-devel      cmocka
stb         libstb-dev      -           stb_image_write-devel stb
valgrind    valgrind        -           valgrind             valgrind
clang       clang           llvm        clang                clang
clang-omp   libomp-dev      libomp      libomp-devel         openmp
zip         zip             zip         zip                  zip
unzip       unzip           unzip       unzip                unzip
python3     python3         python3     python3              python
"
# the names of each group
group_build="pkg-config openexr stb"
group_check="cmocka"
group_test="clang clang-omp python3"
group_zip="zip"
group_ci="valgrind zip unzip"
# The include directories searched for stb_image_write.h without pkg-config
# (the Makefile searches the same ones).
STB_DIRS="/usr/include /usr/local/include /opt/homebrew/include"
# OpenEXR 3.1 brought the C API (openexr.h) that volren uses. Ubuntu 22.04
# packages only OpenEXR 2.5; Debian 12 and Ubuntu 24.04 have 3.1, Fedora 3.1
# to 3.4, Homebrew 3.
EXR_MIN=3.1

has_stb() {
    pkg-config --exists stb 2>/dev/null && return 0
    local d
    for d in $STB_DIRS; do [ -e "$d/stb_image_write.h" ] || [ -e "$d/stb/stb_image_write.h" ] && return 0; done
    return 1
}
# compiles and links a program that calls OpenMP with clang; Apple's clang
# takes Homebrew's libomp as the Makefile gives it (OMP_APPLE)
clang_has_openmp() {
    local flags="-fopenmp" omp
    if [ "$(uname -s)" = Darwin ] && omp=$(brew --prefix libomp 2>/dev/null); then
        flags="-Xpreprocessor -fopenmp -I$omp/include -L$omp/lib -lomp"
    fi
    printf '#include <omp.h>\nint main(void) { return omp_get_max_threads() < 1; }\n' |
        clang $flags -x c - -o /dev/null 2>/dev/null
}
has() {
    case $1 in
    pkg-config) command -v pkg-config >/dev/null ;;
    openexr) pkg-config --atleast-version=$EXR_MIN OpenEXR 2>/dev/null ;;
    cmocka) pkg-config --exists cmocka 2>/dev/null ;;
    stb) has_stb ;;
    valgrind|zip|unzip|python3) command -v "$1" >/dev/null ;;
    clang) command -v clang >/dev/null ;;
    clang-omp) command -v clang >/dev/null && clang_has_openmp ;;  # missing with clang: apt-get installs both at once
    esac
}
# column N (2 Debian ... 5 Arch) of the packages missing
packages() {
    local name col=$1
    for name in $missing; do awk -v n="$name" -v c="$col" '$1 == n && $c != "-" { print $c }' <<<"$table"; done | tr '\n' ' '
}
check() {
    missing=""
    local name
    local group names=""
    for group in $groups; do
        case $group in
        build) names="$names $group_build" ;; check) names="$names $group_check" ;;
        test) names="$names $group_test" ;; zip) names="$names $group_zip" ;; ci) names="$names $group_ci" ;;
        *) echo "tests/deps.sh: no group '$group' (build, check, test, zip, ci)" >&2; exit 2 ;;
        esac
    done
    for name in $names; do has "$name" || missing="$missing $name"; done
    # valgrind does not run on macOS: make test skips it there
    [ "$(uname -s)" = Darwin ] && missing=${missing/ valgrind/}
    [ -z "$missing" ]
}

# An OpenEXR older than EXR_MIN, which no package of this system replaces:
# one line says so, with the fix.
old_openexr() {
    local v
    v=$(pkg-config --modversion OpenEXR 2>/dev/null) || return 1
    pkg-config --atleast-version=$EXR_MIN OpenEXR && return 1
    echo "volren needs OpenEXR $EXR_MIN or newer (its C API, openexr.h), and this system has OpenEXR $v" \
         "(Ubuntu 22.04 packages only OpenEXR 2): use Ubuntu 24.04 or Debian 12, or build OpenEXR 3 from" \
         "https://openexr.com/en/latest/install.html into /usr/local, run sudo ldconfig, and make with" \
         "PKG_CONFIG_PATH=/usr/local/lib/pkgconfig" >&2
}

check && exit 0
old_openexr && exit 1

if command -v apt-get >/dev/null; then
    pkgs=$(packages 2)
    if [ "$(id -u)" = 0 ]; then sudo=""
    elif command -v sudo >/dev/null; then sudo="sudo"
    else echo "volren needs these packages; install them as root: apt-get install $pkgs" >&2; exit 1; fi
    echo "volren: installing $pkgs with apt-get"
    if ! { $sudo env DEBIAN_FRONTEND=noninteractive apt-get update -qq >/dev/null &&
           $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $pkgs >/dev/null; }; then
        echo "volren needs these packages; apt-get could not install them: apt-get install $pkgs" >&2; exit 1
    fi
    check && exit 0
    old_openexr && exit 1
    echo "volren: still missing after apt-get:$missing" >&2; exit 1
fi

# No apt-get: say what to run, run nothing.
stb_note=""
case $missing in *stb*) stb_note="; stb_image_write.h (github.com/nothings/stb) goes in one of: $STB_DIRS";; esac
if [ "$(uname -s)" = Darwin ]; then how="brew install $(packages 3)"
elif command -v dnf >/dev/null; then how="sudo dnf install $(packages 4)"
elif command -v pacman >/dev/null; then how="sudo pacman -S $(packages 5)"
else how="your package manager's packages for:$missing"; fi
echo "volren needs:$missing; install with: ${how% }$stb_note" >&2
exit 1
