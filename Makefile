# ragruss: `make demo` and `make test` do all set-up on a fresh Debian 12 machine.
BUILD ?= build
JOBS ?= $(shell nproc)
CMAKE_FLAGS ?=
# make demo: ragruss run experiments/demo.yaml; outputs under $(DEMO_RUNS)/demo/, extra `ragruss run`
# arguments in DEMO_ARGS (e.g. DEMO_ARGS="--threads 2 --set params.seed=5 --set name=demo_seed5").
DEMO_RUNS ?= runs
DEMO_ARGS ?=
# make fuzz: a clang build in $(FUZZ_BUILD) (RAGRUSS_FUZZ=ON: libFuzzer, ASan, UBSan) of the fuzz
# targets only, each run for FUZZ_SECONDS (FUZZ_TARGETS="nrrd metaimage" picks some); scripts/fuzz.sh.
FUZZ_BUILD ?= build-fuzz
FUZZ_SECONDS ?= 60
FUZZ_TARGETS ?=
# make test-asan: a gcc build in $(ASAN_BUILD) with ASan + UBSan (RAGRUSS_SANITIZE=ON) of the tests of
# the modules that parse outside data, run with ctest; ASAN_TESTS="core_test volume_test" picks some.
ASAN_BUILD ?= build-asan
# make soak: bench/bundle/soak_serve.py, 100,000 requests through one `ragruss ask --serve` (about 12
# minutes on 2 cores), its bundle made from experiments/mini.yaml in $(BUILD)/soak/; SOAK_ARGS passes
# options (e.g. SOAK_ARGS="--requests 10000 --warmup 2000").
SOAK_ARGS ?=

# make check-format: fails on tracked C++ files that clang-format (.clang-format, 120 columns) would change;
# make format rewrites them. Both install clang-format when missing.

.PHONY: all deps configure build demo test test-fast test-slow test-asan fuzz bench soak check-format format clean

all: build

deps:
	@bash scripts/install-deps.sh

$(BUILD)/CMakeCache.txt: | deps
	cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_COMPILER_LAUNCHER=ccache $(CMAKE_FLAGS)

configure: deps $(BUILD)/CMakeCache.txt

build: configure
	cmake --build $(BUILD) -j $(JOBS)

demo: build
	$(BUILD)/apps/ragruss run experiments/demo.yaml --runs-dir $(DEMO_RUNS) $(DEMO_ARGS)

test: build
	cd $(BUILD) && ctest --output-on-failure -j $(JOBS)

test-fast: build
	cd $(BUILD) && ctest --output-on-failure -j $(JOBS) -L unit

test-slow: build
	cd $(BUILD) && ctest --output-on-failure -j $(JOBS) -L slow

test-asan: | deps
	CMAKE_FLAGS="$(CMAKE_FLAGS)" bash scripts/test-asan.sh $(ASAN_BUILD) $(JOBS)

fuzz:
	@bash scripts/install-deps.sh fuzz
	cmake -S . -B $(FUZZ_BUILD) -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
	  -DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DRAGRUSS_FUZZ=ON -DRAGRUSS_BUILD_BENCHMARKS=OFF $(CMAKE_FLAGS)
	cmake --build $(FUZZ_BUILD) -j $(JOBS) --target fuzz_targets
	bash scripts/fuzz.sh $(FUZZ_BUILD) $(FUZZ_SECONDS) $(FUZZ_TARGETS)

bench: build
	bash scripts/bench.sh $(BUILD)

soak: build
	/usr/bin/python3 bench/bundle/soak_serve.py --binary $(BUILD)/apps/ragruss --work $(BUILD)/soak $(SOAK_ARGS)

check-format:
	@bash scripts/install-deps.sh format
	bash scripts/check-format.sh

format:
	@bash scripts/install-deps.sh format
	bash scripts/check-format.sh --fix

clean:
	rm -rf $(BUILD)
