# Thin wrapper around CMake: `make demo` and `make test` are the README's two commands.
BUILD      ?= build
BUILD_SAN  ?= build-sanitize
JOBS       ?= $(shell nproc)
CMAKE_TYPE ?= Release

.PHONY: all deps configure build demo demos test test-fast test-sanitize bench study clean

all: build

deps:
	@bash scripts/install-deps.sh

configure: deps
	@cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=$(CMAKE_TYPE) > /dev/null

build: configure
	@cmake --build $(BUILD) -j $(JOBS)

demo: build
	@mkdir -p out
	$(BUILD)/demos/fracture-sim run demos/scenes/soft_box_drop.json --out out/soft_box_drop

# Every scene under demos/scenes/ in full, with pictures, into out/<scene>/ (the list grows by
# dropping a JSON file there).
demos: build
	@mkdir -p out
	@failed=""; for scene in demos/scenes/*.json; do \
	  name=$$(basename $$scene .json); \
	  $(BUILD)/demos/fracture-sim run $$scene --out out/$$name --quiet || failed="$$failed $$name"; \
	done; \
	if [ -n "$$failed" ]; then echo "make demos: failed:$$failed" >&2; exit 1; fi

# The whole suite: the optimised build, then the same tests under ASan + UBSan.
test: build
	@cd $(BUILD) && ctest --output-on-failure -j $(JOBS)
	@$(MAKE) --no-print-directory test-sanitize

test-sanitize: deps
	@cmake -S . -B $(BUILD_SAN) -DCMAKE_BUILD_TYPE=Release "-DCMAKE_CXX_FLAGS_RELEASE=-O1" -DBF_SANITIZE=ON -DBF_BUILD_BENCHMARKS=OFF > /dev/null
	@cmake --build $(BUILD_SAN) -j $(JOBS)
	@cd $(BUILD_SAN) && ctest --output-on-failure -j $(JOBS)

bench: build
	$(BUILD)/tests/bf_bench

# The full speed/accuracy study and its figures (about 15 minutes here; never part of `make test`):
# out/study/trade.csv, trade.png, bullet_settings.json, figures.json.
study: build
	$(BUILD)/demos/fracture-sim study --out out/study --figures

clean:
	rm -rf $(BUILD) $(BUILD_SAN) out
