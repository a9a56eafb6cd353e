#!/usr/bin/env bash
# Builds a libFuzzer target of fuzz/ with clang (in build-fuzz) and runs it on its seed corpus.
#   scripts/fuzz.sh TARGET SECONDS [libFuzzer flags...]
#   scripts/fuzz.sh all SECONDS      every target in turn, SECONDS each
# Targets: safetensors, torch_checkpoint, dataset, points, config. The seed corpus is
# fuzz/corpus/TARGET (read only); inputs found to add coverage go to build-fuzz/corpus/TARGET,
# and a crashing input to build-fuzz/crashes/TARGET/ (rerun one: build-fuzz/fuzz/fuzz_TARGET FILE).
# Needs clang++ and its libFuzzer runtime (Debian: libclang-rt-N-dev for clang N), installed here
# when missing, as scripts/setup.sh installs the rest.
#   MAPGLUE_FUZZ_BUILD_DIR  build folder (default: build-fuzz)
set -euo pipefail
cd "$(dirname "$0")/.."
all=(safetensors torch_checkpoint dataset points config)
[ $# -ge 2 ] || { echo "usage: scripts/fuzz.sh TARGET|all SECONDS [libFuzzer flags...]" >&2; exit 1; }
target=$1 seconds=$2
shift 2
if [ "$target" = all ]; then targets=("${all[@]}"); else targets=("$target"); fi
for t in "${targets[@]}"; do
  [[ " ${all[*]} " == *" $t "* ]] || { echo "fuzz: unknown target '$t' (known: ${all[*]})" >&2; exit 1; }
done
command -v clang++ >/dev/null || { echo "fuzz: clang++ is not installed" >&2; exit 1; }
version=$(clang++ -dumpversion | cut -d. -f1)
runtime=libclang-rt-$version-dev
if ! echo 'extern "C" int LLVMFuzzerTestOneInput(const char*, unsigned long) { return 0; }' |
  clang++ -x c++ -fsanitize=fuzzer - -o /dev/null 2>/dev/null; then
  echo "fuzz: installing $runtime (libFuzzer's runtime)"
  sudo_cmd=()
  [ "$(id -u)" -eq 0 ] || sudo_cmd=(sudo)
  DEBIAN_FRONTEND=noninteractive "${sudo_cmd[@]}" apt-get install -y -qq --no-install-recommends "$runtime"
fi
build=${MAPGLUE_FUZZ_BUILD_DIR:-build-fuzz}
cmake -S . -B "$build" -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=Release -DMAPGLUE_FUZZ=ON \
  -DMAPGLUE_BUILD_TESTS=OFF -DMAPGLUE_BUILD_BENCH=OFF -DMAPGLUE_BUILD_PYTHON=OFF >/dev/null
cmake --build "$build" -j"$(nproc)" --target "${targets[@]/#/fuzz_}"
# libtorch (not instrumented) keeps its static registries until exit: no leak reports.
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=0}
for t in "${targets[@]}"; do
  mkdir -p "$build/corpus/$t" "$build/crashes/$t"
  echo "fuzz: $t for $seconds s"
  "$build/fuzz/fuzz_$t" "$build/corpus/$t" "fuzz/corpus/$t" -max_total_time="$seconds" -timeout=20 \
    -rss_limit_mb=4096 -max_len=65536 -print_final_stats=1 -artifact_prefix="$build/crashes/$t/" "$@"
done
