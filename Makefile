# Thin wrapper around CMake: `make demo` and `make test` are the README's two commands.
BUILD      ?= build
BUILD_SAN  ?= build-sanitize
JOBS       ?= $(shell nproc)
# Each test executable runs as this many ctest tests, each one process for every SHARDS-th case
# (0: a process per case, which `ctest -R name` can pick out; tests/CMakeLists.txt).
SHARDS     ?= 4
CMAKE_TYPE ?= Release

.PHONY: all deps configure build demo demos gallery test test-fast test-sanitize bench study clean

all: build

deps:
	@bash scripts/install-deps.sh

configure: deps
	@cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=$(CMAKE_TYPE) -DBF_TEST_SHARDS=$(SHARDS) > /dev/null

build: configure
	@cmake --build $(BUILD) -j $(JOBS)

# The papers' glass slab struck by a heavy weight: about a minute here, pictures in
# out/glass_slab_heavy_weight/ (contact_sheet.png, frames/).
demo: build
	@mkdir -p out
	$(BUILD)/demos/fracture-sim run demos/scenes/glass_slab_heavy_weight.json --out out/glass_slab_heavy_weight

# Every scene under demos/scenes/ in full, with pictures, into out/<scene>/ (the list grows by
# dropping a JSON file there).
demos: build
	@mkdir -p out
	@failed=""; for scene in demos/scenes/*.json; do \
	  name=$$(basename $$scene .json); \
	  $(BUILD)/demos/fracture-sim run $$scene --out out/$$name --quiet || failed="$$failed $$name"; \
	done; \
	if [ -n "$$failed" ]; then echo "make demos: failed:$$failed" >&2; exit 1; fi

# The papers' scenes in full, then demos/README.md and docs/scenes/ rebuilt from their runs.
GALLERY = glass_slab_heavy_weight adobe_wall flower_tray bowls bunny sheet_a_brittle \
          sheet_b_light_brittle sheet_c_plastic sheet_d_plastic_anisotropic
gallery: build
	@mkdir -p out
	@for name in $(GALLERY); do \
	  $(BUILD)/demos/fracture-sim run demos/scenes/$$name.json --out out/$$name --quiet || exit 1; \
	done
	/usr/bin/python3 scripts/scene-gallery.py out

# The whole suite: the optimised build, then the same tests under ASan + UBSan.
test: build
	@cd $(BUILD) && ctest --output-on-failure -j $(JOBS)
	@$(MAKE) --no-print-directory test-sanitize

test-sanitize: deps
	@cmake -S . -B $(BUILD_SAN) -DCMAKE_BUILD_TYPE=Release "-DCMAKE_CXX_FLAGS_RELEASE=-O1" -DBF_SANITIZE=ON \
	  -DBF_TEST_SHARDS=$(SHARDS) -DBF_BUILD_BENCHMARKS=OFF -DBF_MESH_CACHE_DIR=$(abspath $(BUILD))/mesh_cache > /dev/null
	@cmake --build $(BUILD_SAN) -j $(JOBS)
	@cd $(BUILD_SAN) && ctest --output-on-failure -j $(JOBS)

# The benchmarks are not part of `make build` (nor of `make test`): this builds them first.
bench: build
	@cmake --build $(BUILD) -j $(JOBS) --target benchmarks
	$(BUILD)/tests/bf_bench
	$(BUILD)/tests/bf_bullet_bench

# The full speed/accuracy study and its figures (about 15 minutes here; never part of `make test`):
# out/study/trade.csv, trade.png, bullet_settings.json, figures.json.
study: build
	$(BUILD)/demos/fracture-sim study --out out/study --figures

clean:
	rm -rf $(BUILD) $(BUILD_SAN) out
