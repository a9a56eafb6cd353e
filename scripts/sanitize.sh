#!/usr/bin/env bash
# Builds the test suite (and the CLI it runs) with GCC's AddressSanitizer and
# UndefinedBehaviorSanitizer in build-asan, then runs it with ctest.
#   scripts/sanitize.sh [REGEX]   only the tests whose name matches REGEX (ctest -R); default: all
#   MAPGLUE_ASAN_BUILD_DIR        build folder (default: build-asan)
#   MAPGLUE_JOBS                  parallel compile and test jobs (default: every core)
# Any sanitizer report fails the test it happens in (halt_on_error, no recovery from UB).
# LeakSanitizer is off: libtorch (not instrumented) keeps allocations of its static registries
# until exit, which it reports by the hundred; set ASAN_OPTIONS yourself to look at leaks anyway.
# The Python module is not built (an ASan build would need the runtime preloaded into python3).
set -euo pipefail
cd "$(dirname "$0")/.."
build=${MAPGLUE_ASAN_BUILD_DIR:-build-asan}
jobs=${MAPGLUE_JOBS:-$(nproc)}
# -O1 (the build type "Sanitize" adds no flags of its own): quicker to build, and assertions on.
flags="-O1 -g1 -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer"
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Sanitize -DMAPGLUE_BUILD_PYTHON=OFF -DMAPGLUE_BUILD_BENCH=OFF \
  -DCMAKE_CXX_FLAGS="$flags" -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined" >/dev/null
cmake --build "$build" --target mapglue_tests mapglue_cli -j"$jobs"
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=0:halt_on_error=1:abort_on_error=0:detect_stack_use_after_return=0}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
args=(--test-dir "$build" --output-on-failure -j"$jobs" -E '^install\.')
[ $# -ge 1 ] && args+=(-R "$1")
ctest "${args[@]}"
