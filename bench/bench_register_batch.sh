#!/usr/bin/env bash
# The batch benchmark of `mapglue register`: the speed-up of REF's feature reuse (not run by ctest).
#   bench/bench_register_batch.sh [N [REF_SIDE [SRC_SIDE [BUILD_DIR [WORK_DIR]]]]]
# Defaults: 3 sources of 1800 px against a 4000 x 4000 REF. Makes the data once (bench_register
# make and sources: SRC_K are REF's own pixels, gray, turned and shifted, with rough world files),
# then registers (1) each source alone, one process each, (2) all of them in one batch with
# --cache DIR into an empty folder (REF's features reused within the batch, and written), (3) the
# batch once more, reading that folder. Prints wall
# times, peak RSS, REF feature counts and each source's corner error. Extra register arguments
# go in $REGISTER_ARGS.
set -euo pipefail
n=${1:-3}
ref_side=${2:-4000}
src_side=${3:-1800}
build=${4:-build}
work=${5:-/tmp/mapglue-bench-register-batch-${ref_side}-${src_side}}
mkdir -p "$work"
if [[ ! -f "$work/truth.txt" ]]; then
  "$build/bench/bench_register" make "$work" "$ref_side" "$src_side" 4 pan
fi
if [[ ! -f "$work/truth_${n}.txt" ]]; then
  "$build/bench/bench_register" sources "$work" "$n" "$src_side"
fi
sources=()
for k in $(seq 1 "$n"); do sources+=("$work/src_${k}.tif"); done

# run NAME ARGS...: register under /usr/bin/time -v; prints wall seconds and peak RSS.
run() {
  local name=$1
  shift
  rm -rf "$work/$name"
  local start end
  start=$(date +%s.%N)
  set +e
  /usr/bin/time -v "$build/mapglue" register "$@" --ref "$work/ref.tif" --out "$work/$name" ${REGISTER_ARGS:-} \
    >"$work/$name.log" 2>"$work/$name.time"
  local status=$?
  set -e
  end=$(date +%s.%N)
  local rss_kb
  rss_kb=$(grep "Maximum resident set size" "$work/$name.time" | awk '{print $NF}')
  echo "$name: exit $status, $(echo "$end - $start" | bc) s, peak RSS $((rss_kb / 1024)) MiB; $(grep 'REF features' "$work/$name.log")"
}

total_alone=0
for k in $(seq 1 "$n"); do
  line=$(run "alone_${k}" "$work/src_${k}.tif")
  echo "$line"
  secs=$(echo "$line" | sed -E 's/.*exit [0-9]+, ([0-9.]+) s.*/\1/')
  total_alone=$(echo "$total_alone + $secs" | bc)
  "$build/bench/bench_register" check "$work" "$work/alone_${k}/report.json" "$work/truth_${k}.txt"
done
echo "each alone: $total_alone s in all"
rm -rf "$work/cache"
for mode in batch cache_read; do
  line=$(run "$mode" "${sources[@]}" --cache "$work/cache")
  echo "$line"
  secs=$(echo "$line" | sed -E 's/.*exit [0-9]+, ([0-9.]+) s.*/\1/')
  echo "$mode: speed-up against each alone $(echo "scale=2; $total_alone / $secs" | bc)x"
  for k in $(seq 1 "$n"); do
    "$build/bench/bench_register" check "$work" "$work/$mode/src_${k}/report.json" "$work/truth_${k}.txt"
  done
done
