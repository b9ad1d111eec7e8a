# volren: `make run` renders the default scene, `make test` runs the tests.
# Flags live here, in one place. `make SANITIZE=1 test` adds ASan + UBSan.

CC      ?= cc
STD      = -std=c99 -pedantic
WARN     = -Wall -Wextra -Wshadow -Wstrict-prototypes -Wmissing-prototypes \
           -Wpointer-arith -Wcast-align -Wwrite-strings -Wundef -Wvla
# -O3 turns the lane loops of the noise (gradient_noise_lanes) into SIMD code.
OPT      = -O3 -march=native
WERROR   = $(if $(CI),-Werror)
SAN      = -fsanitize=address,undefined,float-cast-overflow -fno-sanitize-recover=all -fno-omit-frame-pointer -g
SANFLAGS = $(if $(SANITIZE),$(SAN))
# pkg-config's -I becomes -isystem: library headers are not ours to warn about.
PKG      = $(patsubst -I%,-isystem %,$(shell pkg-config --cflags stb OpenEXR))
CFLAGS   = $(STD) $(WARN) $(WERROR) $(OPT) -fopenmp $(SANFLAGS) $(PKG)
LDLIBS   = $(shell pkg-config --libs stb OpenEXR) -lm
TESTLIBS = $(shell pkg-config --libs cmocka)
REFDEFS  = -DREF_WIDTH=$(REF_WIDTH) -DREF_SPP=$(REF_SPP)

SCENE   ?= scenes/default.scene

.PHONY: all run test fuzz bench references scenes deps clean assignment assignment-check pictures doc-links estimators
SHELL = /bin/bash

all: volren

# Debian/Ubuntu package of each pkg-config module, and of each tool, volren needs.
DEPS  = stb:libstb-dev OpenEXR:libopenexr-dev cmocka:libcmocka-dev
TOOLS = valgrind:valgrind clang:clang

deps:
	@missing=""; command -v pkg-config >/dev/null || missing="pkg-config"; \
	for d in $(DEPS); do pkg-config --exists "$${d%%:*}" 2>/dev/null || missing="$$missing $${d#*:}"; done; \
	for d in $(TOOLS); do command -v "$${d%%:*}" >/dev/null || missing="$$missing $${d#*:}"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then sudo=""; elif command -v sudo >/dev/null; then sudo="sudo"; \
	  else echo "volren needs these packages; install them as root: apt-get install$$missing"; exit 1; fi; \
	  echo "volren: installing$$missing with apt-get"; \
	  $$sudo env DEBIAN_FRONTEND=noninteractive apt-get update -qq >/dev/null && \
	  $$sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null || \
	  { echo "volren needs these packages; apt-get could not install them: apt-get install$$missing"; exit 1; }; \
	fi

volren: volren.c volren.h | deps
	$(CC) $(CFLAGS) -o $@ volren.c $(LDLIBS)

run: volren
	./volren $(SCENE)

# The example grids: each scenes/bake/NAME.scene baked into scenes/grids/NAME.vol.
GRIDS = $(patsubst scenes/bake/%.scene,scenes/grids/%.vol,$(wildcard scenes/bake/*.scene))
scenes: $(GRIDS)
scenes/grids/%.vol: scenes/bake/%.scene volren
	@mkdir -p scenes/grids
	./volren bake $< $* 64 $@

tests/test_volren: tests/test_volren.c volren.c volren.h | deps
	$(CC) $(CFLAGS) $(REFDEFS) -DVR_NO_MAIN -o $@ tests/test_volren.c $(LDLIBS) $(TESTLIBS)

# The same suite under AddressSanitizer + UndefinedBehaviorSanitizer.
tests/test_volren_san: tests/test_volren.c volren.c volren.h | deps
	$(CC) $(STD) $(WARN) $(WERROR) -O1 -fopenmp $(SAN) $(PKG) $(REFDEFS) -DVR_NO_MAIN -o $@ tests/test_volren.c $(LDLIBS) $(TESTLIBS)

# libFuzzer harnesses of the scene parser and the grid reader (clang; no OpenMP needed).
tests/fuzz_%: tests/fuzz_%.c volren.c volren.h | deps
	clang $(STD) -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all $(PKG) \
	  -DVR_NO_MAIN -o $@ $< $(LDLIBS)

# `make test`: the suite, the suite under sanitizers, a render under
# valgrind, and short runs of both fuzzers (FUZZ_SECONDS each: 60 in CI,
# 10 elsewhere). The example grids come first: scenes and references use them.
test: volren scenes tests/test_volren tests/test_volren_san tests/fuzz_scene tests/fuzz_grid
	./tests/test_volren
	@echo "== the links from docs/ to line ranges of volren.c are current"
	tests/doc-links.sh
	@echo "== every example of docs/scene-format.md renders"
	bash tests/doc-examples.sh
	@echo "== the suite again under ASan + UBSan"
	./tests/test_volren_san
	@echo "== a small render under valgrind"
	valgrind -q --error-exitcode=1 --leak-check=full ./volren -q --threads 1 -o /tmp/volren-valgrind.exr tests/valgrind.scene
	@$(MAKE) --no-print-directory assignment-check
	@$(MAKE) --no-print-directory fuzz

# Compares the shadow-ray estimators (march transmittance quadrature|ratio) on
# tests/estimators.scene against a ratio-tracking reference; writes
# docs/estimators.md and its plots. Needs gnuplot (apt-get install
# gnuplot-nox; not installed by deps, which every build runs). About 3 minutes.
estimators: volren
	OPT='$(OPT)' tests/estimators.sh docs/estimators.md

# The pictures of docs/theory.md from docs/images/src, and their captions'
# numbers (about a minute on 2 cores).
pictures: volren
	tests/pictures.sh

# Rewrites the line ranges of the links from docs/*.md to functions of volren.c.
doc-links:
	tests/doc-links.sh --fix

# The student tree (docs/assignments.md): every SOLUTION region of volren.c
# a stub, or only those named, as in `make assignment REGIONS="phase"`.
assignment:
	tests/assignment.sh tree dist/assignment $(REGIONS)

# The stubbed tree builds without warnings, each region's tests fail with it
# a stub, and the solution re-inserted is volren.c again and passes.
assignment-check: volren tests/test_volren
	tests/assignment.sh check

FUZZ_SECONDS ?= $(if $(CI),60,10)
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
# these references, rendered by volren at high spp (docs/testing.md).
REF_WIDTH = 48
REF_SPP   = 1024
references: volren scenes
	@mkdir -p tests/reference
	@for s in scenes/*.scene; do n=$$(basename $$s .scene); echo "tests/reference/$$n.exr"; \
	  ./volren -q --width $(REF_WIDTH) --spp $(REF_SPP) --seed 977 -o tests/reference/$$n.exr $$s || exit 1; done

# Renders the fixed benchmarks (tests/bench) and every example scene, and
# writes the tables to docs/performance.md and the README's pictures to
# docs/images. About 15 minutes on 2 cores.
bench: volren scenes tests/bench_lookup
	OPT='$(OPT)' tests/bench.sh docs/performance.md

tests/bench_lookup: tests/bench_lookup.c volren.c volren.h | deps
	$(CC) $(CFLAGS) -DVR_NO_MAIN -o $@ tests/bench_lookup.c $(LDLIBS)

clean:
	rm -f volren tests/test_volren tests/test_volren_san tests/fuzz_scene tests/fuzz_grid tests/bench_lookup *.png *.exr
	rm -rf scenes/grids
