# volren: `make run` renders the default scene, `make test` runs the tests.
# Flags live here, in one place. `make SANITIZE=1 test` adds ASan + UBSan.

CC      ?= cc
STD      = -std=c99 -pedantic
WARN     = -Wall -Wextra -Wshadow -Wstrict-prototypes -Wmissing-prototypes \
           -Wpointer-arith -Wcast-align -Wwrite-strings -Wundef -Wvla
# Portable by default: the binary runs on any CPU of its architecture, and
# the noise's SIMD loop picks AVX2 or AVX-512 at run time where the CPU has it
# (VR_SIMD_CLONES in volren.c). `make NATIVE=1` tunes for this CPU alone;
# that binary may not start on another machine, nor under valgrind.
# -ffp-contract=off: no fused multiply-add, so every CPU and compiler
# computes the same floats and the images are the same bit for bit.
ARCH     = $(if $(NATIVE),-march=native)
OPT      = -O3 $(ARCH) -ffp-contract=off
WERROR   = $(if $(CI),-Werror)
SAN      = -fsanitize=address,undefined,float-cast-overflow -fno-sanitize-recover=all -fno-omit-frame-pointer -g
SANFLAGS = $(if $(SANITIZE),$(SAN))

# OpenMP from the compiler where it has it: -fopenmp (gcc, clang with
# libomp), or Apple's clang with Homebrew's libomp. Without it (or with
# OPENMP=0) volren builds single-threaded, and the omp pragmas are ignored.
# (X = $(eval X := ...)$(X) finds a value once, when first used: after
# make deps has installed what was missing.)
OPENMP  ?= 1
omp_ok   = $(shell printf '\043include <omp.h>\nint main(void) { return omp_get_max_threads() < 1; }\n' | \
             $(1) $(2) -x c - -o /dev/null 2>/dev/null && echo yes)
LIBOMP   = $(if $(filter Darwin,$(shell uname -s)),$(shell brew --prefix libomp 2>/dev/null))
OMP_APPLE = -Xpreprocessor -fopenmp -I$(LIBOMP)/include -L$(LIBOMP)/lib -lomp
omp_flags = $(if $(filter 1,$(OPENMP)),$(if $(call omp_ok,$(1),-fopenmp),-fopenmp,$(if $(LIBOMP),$(if $(call omp_ok,$(1),$(OMP_APPLE)),$(OMP_APPLE)))))
OMPFLAGS = $(eval OMPFLAGS := $(call omp_flags,$(CC)))$(OMPFLAGS)
CLANG_OMP = $(eval CLANG_OMP := $(call omp_flags,clang))$(CLANG_OMP)
NO_OMP   = -Wno-unknown-pragmas
OMP      = $(if $(OMPFLAGS),$(OMPFLAGS),$(NO_OMP))
OMP_NOTE = $(if $(OMPFLAGS),,@echo "volren: $(CC) has no OpenMP$(if $(filter 1,$(OPENMP)),, (OPENMP=0)): building single-threaded$(if $(filter 1,$(OPENMP)),; for threads: apt-get install libomp-dev (clang) or brew install libomp)")

# stb_image_write: its pkg-config module (Debian's libstb-dev, with the code
# in libstb), or else the bare header in a usual include directory, whose
# code volren.c then compiles itself (VR_STB_IMPLEMENTATION).
STB_DIRS = /usr/include /usr/local/include /opt/homebrew/include
STB_HDR  = $(firstword $(foreach d,$(STB_DIRS),$(wildcard $(d)/stb_image_write.h $(d)/stb/stb_image_write.h)))
STB_PKG  = $(eval STB_PKG := $(shell pkg-config --exists stb 2>/dev/null && echo stb))$(STB_PKG)
STB_CFLAGS = $(if $(STB_PKG),,$(if $(STB_HDR),-I$(dir $(STB_HDR)) -DVR_STB_IMPLEMENTATION))
# pkg-config's -I becomes -isystem: library headers are not ours to warn about.
PKG      = $(patsubst -I%,-isystem %,$(shell pkg-config --cflags $(STB_PKG) OpenEXR 2>/dev/null) $(STB_CFLAGS))
CFLAGS   = $(STD) $(WARN) $(WERROR) $(OPT) $(OMP) $(SANFLAGS) $(PKG)
# LDFLAGS from the command line come first, as in a cross build:
# make CC=aarch64-linux-gnu-gcc LDFLAGS=-Wl,-rpath-link,SYSROOT/usr/lib/aarch64-linux-gnu
LDLIBS   = $(LDFLAGS) $(shell pkg-config --libs $(STB_PKG) OpenEXR 2>/dev/null) -lm
TESTLIBS = $(shell pkg-config --libs cmocka 2>/dev/null)
REFDEFS  = -DREF_WIDTH=$(REF_WIDTH) -DREF_SPP=$(REF_SPP)

SCENE   ?= scenes/default.scene
# The lecturer's tree (the student tree has no autograder, hand-in checks or mutants).
LECTURER = $(wildcard tests/course/gradescope.py)


.PHONY: all run check test ci gradescope-check mutants grader-flags deps-build deps-check deps-test deps-ci fuzz bench references scenes deps clean assignment assignment-check grade gradescope pictures doc-links estimators \
        handin-references handin-check cross-check
SHELL = /bin/bash

all: volren

# Installs what a target needs and is missing, with apt-get, or says how
# (tests/deps.sh): make and make run need the build's libraries alone,
# make check cmocka too, make test clang, make ci valgrind, zip and unzip.
deps: deps-ci
deps-build:
	@tests/deps.sh $(CC) build
deps-check:
	@tests/deps.sh $(CC) build check
deps-test:
	@tests/deps.sh $(CC) build check test
deps-ci:
	@tests/deps.sh $(CC) build check test ci

volren: volren.c volren.h | deps-build
	$(OMP_NOTE)
	$(CC) $(CFLAGS) -o $@ volren.c $(LDLIBS)

run: volren
	./volren $(SCENE)

# The example grids: each scenes/bake/NAME.scene baked into scenes/grids/NAME.vol.
GRIDS = $(patsubst scenes/bake/%.scene,scenes/grids/%.vol,$(wildcard scenes/bake/*.scene))
scenes: $(GRIDS)
scenes/grids/%.vol: scenes/bake/%.scene volren
	@mkdir -p scenes/grids
	./volren bake $< $* 64 $@

# The cmocka suite, and what every build of it links.
HIDDEN = $(if $(wildcard tests/hidden/tests.c),-DVR_HIDDEN_TESTS)
SUITE = $(REFDEFS) $(HIDDEN) -DVR_NO_MAIN -o $@ tests/test_volren.c $(LDLIBS) $(TESTLIBS)
tests/test_volren: tests/test_volren.c volren.c volren.h $(wildcard tests/hidden/*.c) | deps-check
	$(CC) $(CFLAGS) $(SUITE)

# The suite as the grader runs it (tests/probe.h): each graded test writes
# the values it computes, at inputs drawn from a seed, for the grader to
# judge (tests/course/grade.py). No cmocka.
PROBE = -DVR_PROBE -Wno-unused-variable -Wno-unused-but-set-variable -Wno-unused-function $(REFDEFS) -DVR_NO_MAIN
tests/probe_volren: tests/test_volren.c tests/probe.h volren.c volren.h $(wildcard tests/hidden/*.c) | deps-build
	$(CC) $(CFLAGS) $(PROBE) $(HIDDEN) -o $@ tests/test_volren.c $(LDLIBS)

# The compiler and the flags the grader builds a student's file with, a line each.
grader-flags:
	@printf '%s\n' '$(CC)' '$(filter-out -Werror,$(CFLAGS))' '$(LDLIBS)' '$(PROBE)'

# The same suite under AddressSanitizer + UndefinedBehaviorSanitizer.
tests/test_volren_san: tests/test_volren.c volren.c volren.h | deps-check
	$(CC) $(STD) $(WARN) $(WERROR) -O1 -ffp-contract=off $(OMP) $(SAN) $(PKG) $(SUITE)

# The suite as other students' compilers build it: clang with OpenMP, and
# $(CC) without OpenMP (as Apple's clang has none), single-threaded.
tests/test_volren_clang: tests/test_volren.c volren.c volren.h | deps-test
	clang $(STD) $(WARN) $(WERROR) $(OPT) $(if $(CLANG_OMP),$(CLANG_OMP),$(NO_OMP)) $(PKG) $(SUITE)
tests/test_volren_serial: tests/test_volren.c volren.c volren.h | deps-check
	$(CC) $(STD) $(WARN) $(WERROR) $(OPT) $(NO_OMP) $(PKG) $(SUITE)

# valgrind decodes no AVX-512 (nor other code newer than it), so it runs a
# build of its own for the baseline CPU, whatever NATIVE says.
tests/volren_valgrind: volren.c volren.h | deps-ci
	$(CC) $(STD) $(WARN) $(WERROR) -O2 -g -ffp-contract=off $(OMP) $(PKG) -o $@ volren.c $(LDLIBS)

# libFuzzer harnesses of the scene parser and the grid reader (clang; no OpenMP needed).
tests/fuzz_%: tests/fuzz_%.c volren.c volren.h | deps-test
	clang $(STD) -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all $(NO_OMP) $(PKG) \
	  -DVR_NO_MAIN -o $@ $< $(LDLIBS)

# `make check`: the cmocka suite alone, for iterating (under 30 s on 2
# cores), less its statistical image regression, which renders every scene
# 96 times (nine tenths of the suite's CPU time) and runs in make test.
# Failures are listed by assignment, the first one's with their messages
# (tests/check.sh). `make check A=NAME`: exactly the tests of assignment
# NAME (tests/assignments.txt), its hand-ins too. One test, or those
# matching a glob: ./tests/test_volren 'noise_*'.
check: scenes tests/test_volren
	@VR_SKIP_REGRESSION=1 tests/check.sh $(if $(A),-a $(A))
	$(if $(A),,@echo "make check skipped the statistical image regression; make test runs it, or ./tests/test_volren '*_within_noise' and 'regression_*'")

# `make cross-check`: volren and the suite built for aarch64 by Debian's cross
# compiler at these flags (without OpenMP), run under qemu-user: every scene
# renders the same bit for bit, and the suite passes but for its statistical
# image regression (tests/cross-check.sh; a few minutes). Elsewhere it says
# in one line what it skipped. CROSS_WORK keeps the arm64 sysroot.
CROSS_WORK ?= /tmp/volren-cross
cross-check: volren scenes
	STD='$(STD)' WARN='$(WARN) $(WERROR)' OPT='$(filter-out -march=%,$(OPT))' DEFS='$(REFDEFS) $(HIDDEN)' \
	  CROSS_WORK='$(CROSS_WORK)' tests/cross-check.sh

# `make test` (under 3 minutes on 2 cores): the suite; the suite again
# under ASan + UBSan, built by clang with OpenMP and built without OpenMP,
# each less its statistical image regression; the course tool's own tests
# and the student tree's check for solution lines; the links from docs/ to
# volren.c and the examples of docs/scene-format.md; FUZZ_SECONDS of each
# fuzzer (5). The builds go two at a time.
# `make ci` (the long checks, about 15 minutes; .ci/run runs it after make
# test): the suite without OpenMP with its image regression, a render
# under valgrind, the stage walk and the grader's scores, the hand-ins,
# the aarch64 cross check, the Gradescope autograder against hostile
# submissions, and a minute of each fuzzer.
TEST_BUILDS = tests/test_volren tests/test_volren_san tests/test_volren_clang tests/test_volren_serial \
              tests/fuzz_scene tests/fuzz_grid
test: | deps-test
	@$(MAKE) --no-print-directory -j2 volren $(TEST_BUILDS)
	@$(MAKE) --no-print-directory scenes
	./tests/test_volren
	@echo "== the suite again under ASan + UBSan, built by clang with OpenMP, and without OpenMP (less the image regression)"
	VR_SKIP_REGRESSION=1 ./tests/test_volren_san > /tmp/volren-san.log 2>&1 || { cat /tmp/volren-san.log; exit 1; }
	VR_SKIP_REGRESSION=1 ./tests/test_volren_clang > /tmp/volren-clang.log 2>&1 || { cat /tmp/volren-clang.log; exit 1; }
	VR_SKIP_REGRESSION=1 ./tests/test_volren_serial > /tmp/volren-serial.log 2>&1 || { cat /tmp/volren-serial.log; exit 1; }
	@echo "== the course tool's own tests"
	python3 tests/course/test_course.py
ifneq ($(LECTURER),)
	@echo "== the student tree holds no line of a solution outside its region"
	python3 tests/course tree /tmp/volren-student-tree --refuse-leaks > /dev/null
endif
	@echo "== the links from docs/ to line ranges of volren.c are current"
	tests/doc-links.sh
	@echo "== every example of docs/scene-format.md renders"
	bash tests/doc-examples.sh
	@$(MAKE) --no-print-directory fuzz FUZZ_SECONDS=$(FUZZ_SECONDS)

ci: volren scenes tests/test_volren_serial tests/volren_valgrind tests/fuzz_scene tests/fuzz_grid
	@echo "== the suite without OpenMP, single-threaded, its image regression too"
	./tests/test_volren_serial > /tmp/volren-serial.log 2>&1 || { cat /tmp/volren-serial.log; exit 1; }
	@echo "== a small render under valgrind (a baseline build)"
	valgrind -q --error-exitcode=1 --leak-check=full ./tests/volren_valgrind -q --threads 1 -o /tmp/volren-valgrind.exr tests/valgrind.scene
	@$(MAKE) --no-print-directory assignment-check
	@$(MAKE) --no-print-directory handin-check
	@$(MAKE) --no-print-directory cross-check
	@$(MAKE) --no-print-directory gradescope-check
	@$(MAKE) --no-print-directory fuzz FUZZ_SECONDS=$(CI_FUZZ_SECONDS)

# Compares the shadow-ray estimators (march transmittance quadrature|ratio) on
# tests/estimators.scene against a ratio-tracking reference; writes
# docs/estimators.md and its plots. Needs gnuplot (apt-get install
# gnuplot-nox; not installed by deps, which every build runs). About 3 minutes.
estimators: volren
	OPT='$(OPT) $(OMP)' tests/estimators.sh docs/estimators.md

# The pictures of docs/theory.md from docs/images/src, and their captions'
# numbers (about a minute on 2 cores).
pictures: volren
	tests/pictures.sh

# Rewrites the line ranges of the links from docs/*.md to functions of volren.c.
doc-links:
	tests/doc-links.sh --fix

# The student tree (docs/assignments.md): the assignments from the FROM-th
# on as stubs (1: all), at LEVEL guided (small regions with TODOs; in
# dist/assignment) or full (whole functions; in dist/assignment-full), as in
# `make assignment LEVEL=full FROM=4`.
LEVEL ?= guided
FROM  ?= 1
assignment:
	python3 tests/course tree dist/assignment$(if $(filter full,$(LEVEL)),-full) --level $(LEVEL) --from $(FROM)

# Grades as the autograder does (tests/course/grade.py): in the lecturer's
# tree, STUDENT=FILE (a student's volren.c; default: the solution), each
# test run at drawn inputs in the solution's build and in the student's,
# and judged apart; in a student's tree, that tree's own code against the
# suite and the public references. A table, and RESULTS (results.json) in
# Gradescope's format. ONLY="NAME..." grades the assignments named alone.
RESULTS ?= results.json
grade:
	@python3 tests/course grade $(if $(STUDENT),--student "$(STUDENT)") $(if $(ONLY),--only $(ONLY)) --results $(RESULTS)

# The Gradescope autograder in dist/gradescope.zip (docs/assignments.md,
# "Gradescope"): ONLY="NAME..." the assignments one upload grades (one
# Gradescope assignment per homework; default all), BUDGET its seconds
# (480, under Gradescope's 10 minutes), HIDDEN_VISIBILITY what students see
# of the hidden tests (after_published), EARLIER=own to grade the
# assignments before the first graded with the student's own code, not
# the lecturer's released solutions.
gradescope:
	@tests/deps.sh $(CC) zip
	python3 tests/course gradescope zip dist/gradescope.zip $(if $(ONLY),--only $(ONLY)) $(if $(BUDGET),--budget $(BUDGET)) \
	  $(if $(HIDDEN_VISIBILITY),--hidden-visibility $(HIDDEN_VISIBILITY)) $(if $(EARLIER),--earlier $(EARLIER))

# The autograder unpacked in a copy of Gradescope's layout, set up, and run
# on hostile submissions (tests/course/hostile.py): each gets its honest
# score, in its budget, with a valid results.json. Needs root (as
# Gradescope has); about 5 minutes on 2 cores.
gradescope-check: | deps-ci
ifneq ($(LECTURER),)
	python3 tests/course gradescope check
else
	@echo "gradescope-check: the lecturer's tree alone has the autograder"
endif

# Wrong solutions the tests must catch (docs/assignments.md): A=NAME those
# of one assignment (or path, majorant), LEVEL=full those of the full level.
mutants:
ifneq ($(LECTURER),)
	python3 tests/course mutants --level $(LEVEL) $(A)
else
	@echo "mutants: a check of the lecturer's tree"
endif

# Every stage at both levels builds without warnings, passes the tests of
# the assignments solved and fails each test of the next one; the solution
# re-inserted into the student's file is volren.c again.
assignment-check: volren tests/test_volren
	python3 tests/course stages

FUZZ_SECONDS    ?= 5
CI_FUZZ_SECONDS ?= 60
FUZZ_WORK    ?= /tmp/volren-fuzz

# Fuzzes the scene parser and the grid reader for FUZZ_SECONDS each, from
# the seeds in tests/fuzz-corpus (and scenes/) and tests/fuzz-grid-corpus;
# the corpora they grow and any crash they find go to FUZZ_WORK.
FUZZ_FLAGS = -timeout=10 -rss_limit_mb=2048 -print_final_stats=1
FUZZ_SHOW  = grep -E "^(Done|stat::(number_of_executed_units|average_exec_per_sec|peak_rss_mb)|==|SUMMARY|artifact)"
fuzz: tests/fuzz_scene tests/fuzz_grid
	@mkdir -p $(FUZZ_WORK)/scene $(FUZZ_WORK)/grid
	@cp tests/fuzz-corpus/* scenes/*.scene $(FUZZ_WORK)/scene/ && cp tests/fuzz-grid-corpus/* $(FUZZ_WORK)/grid/
	@echo "== fuzzing the scene parser for $(FUZZ_SECONDS) s"
	@./tests/fuzz_scene -max_total_time=$(FUZZ_SECONDS) $(FUZZ_FLAGS) -max_len=8192 -dict=tests/fuzz-scene.dict \
	  -artifact_prefix=$(FUZZ_WORK)/ $(FUZZ_WORK)/scene 2>&1 | $(FUZZ_SHOW); exit $${PIPESTATUS[0]}
	@echo "== fuzzing the grid reader for $(FUZZ_SECONDS) s"
	@./tests/fuzz_grid -max_total_time=$(FUZZ_SECONDS) $(FUZZ_FLAGS) -max_len=4096 \
	  -artifact_prefix=$(FUZZ_WORK)/ $(FUZZ_WORK)/grid 2>&1 | $(FUZZ_SHOW); exit $${PIPESTATUS[0]}

# The statistical image regression compares renders of every scene with
# these references, rendered by volren at high spp, and the path tracer's
# image (tests/path.scene) is graded as a hand-in against the mean and sd
# of HANDIN_RUNS renders (docs/testing.md; about a minute on 2 cores).
REF_WIDTH = 48
REF_SPP   = 1024
references: volren scenes
	@mkdir -p tests/reference
	@for s in scenes/*.scene; do n=$$(basename $$s .scene); echo "tests/reference/$$n.exr"; \
	  ./volren -q --width $(REF_WIDTH) --spp $(REF_SPP) --seed 977 -o tests/reference/$$n.exr $$s || exit 1; done
	@echo tests/reference/path.exr; ./volren -q --runs $(HANDIN_RUNS) --seed $(HANDIN_REF_SEED) -o tests/reference/path.exr tests/path.scene

# The hand-ins (docs/testing.md, "Grading hand-ins"): each scenes/handin/NAME.scene
# at its own size and spp, graded by volren diff --z against
# tests/reference/handin/NAME.exr, the mean and sd of HANDIN_RUNS renders
# with seeds from HANDIN_REF_SEED on (about 3 minutes on 2 cores).
HANDIN_RUNS     = 256
HANDIN_REF_SEED = 1000000
handin-references: volren scenes
	@mkdir -p tests/reference/handin
	@for s in scenes/handin/*.scene; do n=$$(basename $$s .scene); echo "tests/reference/handin/$$n.exr"; \
	  ./volren -q --runs $(HANDIN_RUNS) --seed $(HANDIN_REF_SEED) -o tests/reference/handin/$$n.exr $$s || exit 1; done

# Each hand-in rendered once with seed HANDIN_SEED, as a student renders
# it, must pass against its reference (a few seconds).
HANDIN_SEED ?= 4242
handin-check: volren scenes
ifneq ($(LECTURER),)
	@echo "== each hand-in scene, rendered with seed $(HANDIN_SEED), passes volren diff --z"
	python3 tests/course handin check $(HANDIN_SEED)
	@echo "== and renders so in the student trees of its stage, at both levels"
	python3 tests/course handin stages $(HANDIN_SEED)
else
	@echo "handin-check: a check of the lecturer's tree (make check A=NAME checks your hand-ins)"
endif

# Renders the fixed benchmarks (tests/bench) and every example scene, and
# writes the tables to docs/performance.md and the README's pictures to
# docs/images. About 15 minutes on 2 cores.
bench: volren scenes tests/bench_lookup tests/volren_native
	OPT='$(OPT) $(OMP)' tests/bench.sh docs/performance.md

# For make bench's portable-against-native row: the build of make NATIVE=1.
tests/volren_native: volren.c volren.h | deps-build
	$(CC) $(STD) $(WARN) $(WERROR) -O3 -march=native -ffp-contract=off $(OMP) $(PKG) -o $@ volren.c $(LDLIBS)

tests/bench_lookup: tests/bench_lookup.c volren.c volren.h | deps-build
	$(CC) $(CFLAGS) -DVR_NO_MAIN -o $@ tests/bench_lookup.c $(LDLIBS)

clean:
	rm -f volren $(TEST_BUILDS) tests/probe_volren tests/volren_valgrind tests/bench_lookup tests/volren_native *.png *.exr
	rm -rf scenes/grids
