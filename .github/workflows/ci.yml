# CI for forks: the README's commands on the systems students build on.
# The project's own CI is .ci/run (make test, then the long checks of
# make ci) on Debian 12, x86-64; the first job runs it too, in a Debian 12
# container, the cross check and the Gradescope check and all.
# Each job also renders three scenes, and the last job compares them bit for
# bit across the systems.
name: ci

on:
  push:
  pull_request:
  workflow_dispatch:

permissions:
  contents: read

jobs:
  debian-12:
    name: Debian 12 x86-64 (.ci/run, with the aarch64 cross check)
    runs-on: ubuntu-24.04
    container: debian:12
    timeout-minutes: 60
    steps:
      - name: What the Makefile does not install itself (make, a compiler, git)
        run: apt-get update -qq && apt-get install -y -qq make gcc git ca-certificates
      - uses: actions/checkout@v4
      - name: make test and make ci, as .ci/run runs them (the Makefile installs the rest with apt-get)
        run: bash .ci/run
      - name: Renders to compare across systems
        run: tests/ci-renders.sh renders
      - uses: actions/upload-artifact@v4
        with:
          name: render-debian-12-x86-64
          path: renders/

  ubuntu-x86-64:
    name: Ubuntu 24.04 x86-64 (make run, make test)
    runs-on: ubuntu-24.04
    timeout-minutes: 60
    steps:
      - uses: actions/checkout@v4
      - name: make run (make deps installs what is missing with sudo apt-get)
        run: make run
      - name: make test
        run: make test
      - name: Renders to compare across systems
        run: tests/ci-renders.sh renders
      - uses: actions/upload-artifact@v4
        with:
          name: render-ubuntu-24.04-x86-64
          path: renders/

  ubuntu-arm64:
    name: Ubuntu 24.04 arm64 (make run, make test)
    runs-on: ubuntu-24.04-arm
    timeout-minutes: 60
    steps:
      - uses: actions/checkout@v4
      - name: make run (make deps installs what is missing with sudo apt-get)
        run: make run
      - name: make test (natively on aarch64)
        run: make test
      - name: Renders to compare across systems
        run: tests/ci-renders.sh renders
      - uses: actions/upload-artifact@v4
        with:
          name: render-ubuntu-24.04-arm64
          path: renders/

  macos-arm64:
    name: macOS arm64 with Homebrew (make run, make check)
    runs-on: macos-15
    timeout-minutes: 30
    steps:
      - uses: actions/checkout@v4
      - name: brew install, as the build's line says; stb_image_write.h, which Homebrew has not
        run: |
          brew install openexr cmocka libomp pkgconf
          # the stb of Debian 12's libstb-dev
          curl -fsSL -o "$(brew --prefix)/include/stb_image_write.h" \
            https://raw.githubusercontent.com/nothings/stb/8b5f1f37b5b75829fc72d38e7b5d4bcbf8a26d55/stb_image_write.h
      - name: make run (Apple's clang, with Homebrew's libomp)
        run: make run
      # make test needs a clang with libFuzzer, which Apple's clang has not
      - name: make check
        run: make check
      - name: Renders to compare across systems
        run: tests/ci-renders.sh renders
      - uses: actions/upload-artifact@v4
        with:
          name: render-macos-arm64
          path: renders/

  same-images:
    name: The same images bit for bit on every system
    needs: [debian-12, ubuntu-x86-64, ubuntu-arm64, macos-arm64]
    if: always()
    runs-on: ubuntu-24.04
    timeout-minutes: 10
    steps:
      - uses: actions/checkout@v4
      - uses: actions/download-artifact@v4
        with:
          pattern: render-*
          path: renders
      - name: Compare with Debian 12 x86-64
        run: tests/ci-renders.sh compare renders render-debian-12-x86-64
