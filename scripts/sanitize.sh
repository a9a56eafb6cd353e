#!/usr/bin/env bash
# Builds the test suite (and the CLI it runs) with GCC's AddressSanitizer and
# UndefinedBehaviorSanitizer in build-asan, then runs it with ctest.
#   scripts/sanitize.sh [REGEX]   only the tests whose name matches REGEX (ctest -R); default: all
#   MAPGLUE_ASAN_BUILD_DIR        build folder (default: build-asan)
#   MAPGLUE_JOBS                  parallel compile and test jobs (default: every core)
#   MAPGLUE_ASAN_EXCLUDE          a regex of tests not to run (ctest -E, besides install.find_package)
# Any sanitizer report fails the run: reports go to files in BUILD/sanitizer-reports (the CLI tests
# run the instrumented binary and often expect a non-zero exit, so the exit code alone would hide
# a report there); the script prints them and exits 1. No recovery from UB (halt_on_error).
# LeakSanitizer is off: libtorch (not instrumented) keeps allocations of its static registries
# until exit, which it reports by the hundred; set ASAN_OPTIONS yourself to look at leaks anyway.
# Not run: install.find_package (it installs the build and compiles examples/ against it, which
# checks the install rules, not memory). The Python module is not built (an ASan build would need
# the runtime preloaded into python3).
# Under ASan the suite is several times slower than a normal build's; on a small machine run it in
# parts: REGEX and MAPGLUE_ASAN_EXCLUDE select them (e.g. MAPGLUE_ASAN_EXCLUDE='^Cli' for all but the
# CLI tests, then scripts/sanitize.sh '^Cli' for those).
set -euo pipefail
cd "$(dirname "$0")/.."
build=${MAPGLUE_ASAN_BUILD_DIR:-build-asan}
jobs=${MAPGLUE_JOBS:-$(nproc)}
# -O1 (the build type "Sanitize" adds no flags of its own): quicker to build, and assertions on.
flags="-O1 -g1 -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer"
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Sanitize -DMAPGLUE_BUILD_PYTHON=OFF -DMAPGLUE_BUILD_BENCH=OFF \
  -DCMAKE_CXX_FLAGS="$flags" -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined" >/dev/null
cmake --build "$build" --target mapglue_tests mapglue_cli -j"$jobs"
reports=$PWD/$build/sanitizer-reports
rm -rf "$reports"
mkdir -p "$reports"
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=0:halt_on_error=1:abort_on_error=0:detect_stack_use_after_return=0:log_path=$reports/asan}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1:log_path=$reports/ubsan}
exclude='^install\.'
[ -n "${MAPGLUE_ASAN_EXCLUDE:-}" ] && exclude+="|$MAPGLUE_ASAN_EXCLUDE"
args=(--test-dir "$build" --output-on-failure -j"$jobs" -E "$exclude")
[ $# -ge 1 ] && args+=(-R "$1")
rc=0
ctest "${args[@]}" || rc=$?
if [ -n "$(ls -A "$reports")" ]; then
  for f in "$reports"/*; do
    echo "=== sanitizer report $f"
    cat "$f"
  done
  echo "sanitize: $(ls "$reports" | wc -l) sanitizer report(s), in $reports" >&2
  exit 1
fi
exit "$rc"
