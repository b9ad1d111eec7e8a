#!/usr/bin/env bash
# Gradescope's setup.sh (docs/assignments.md, "Gradescope"): run once, as
# root, when Gradescope builds the autograder's image, in
# /autograder/source (this zip's contents). It installs what the grader
# needs, then `python3 tests/course gradescope setup` builds the grader's
# folder (the lecturer's builds, the hand-ins' secret variants and their
# references), makes the user that runs the students' code, and checks
# that the solution scores in full.
set -euo pipefail
cd "$(dirname "$0")"
export DEBIAN_FRONTEND=noninteractive
need=""
for tool in cc:build-essential make:build-essential pkg-config:pkg-config setpriv:util-linux unshare:util-linux \
            python3:python3 zip:zip; do
  command -v "${tool%%:*}" >/dev/null || need="$need ${tool#*:}"
done
if [ -n "$need" ]; then
  apt-get update -qq && apt-get install -y -qq $need >/dev/null
fi
tests/deps.sh cc build  # the libraries the builds need, with apt-get
version=$(pkg-config --modversion OpenEXR)
case $version in
  3.*) ;;
  *) echo "setup.sh: this image has OpenEXR $version, and volren needs OpenEXR 3 (its C API): choose Ubuntu 24.04 as the autograder's base image (Ubuntu 22.04 packages OpenEXR 2.5)" >&2
     exit 1 ;;
esac
exec python3 tests/course gradescope setup
