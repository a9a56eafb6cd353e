#!/usr/bin/env bash
# A gallery of real pairs (not run by ctest): registers every pair L{k}.* / R{k}.* of the folders
# given with `mapglue match`'s defaults and writes table.md, table.csv and gallery.png into --out
# (default real-pairs-out). See bench/bench_real_pairs.cc.
#   bench/real_pairs.sh DIR... [--reference FILE] [--out DIR] [--repeats N] [--set NAME=VALUE]...
# The 12 MapGlue asset pairs with their references:
#   a=../shared/data/demo/mapglue-assets
#   bench/real_pairs.sh $a/{map,sar,infrared,depth}-visible $a/day-night --reference $a/reference.json
# Build folder: $BUILD_DIR (default build/ beside bench/). Threads: $MAPGLUE_THREADS (default: the
# cores this process may run on, so `taskset -c 0 bench/real_pairs.sh ...` runs one).
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
build=${BUILD_DIR:-$here/build}
program=$build/bench/bench_real_pairs
if [[ ! -x $program ]]; then
  echo "real_pairs.sh: $program not found; build it: cmake --build $build --target bench_real_pairs" >&2
  exit 1
fi
if [[ $# -eq 0 ]]; then
  echo "usage: bench/real_pairs.sh DIR... [--reference FILE] [--out DIR] [--repeats N] [--set NAME=VALUE]..." >&2
  exit 2
fi
exec "$program" "$@"
