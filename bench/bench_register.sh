#!/usr/bin/env bash
# The large-image benchmark of `mapglue register`: time and peak memory (not run by ctest).
#   bench/bench_register.sh [REF_SIDE [SRC_SIDE [BUILD_DIR [WORK_DIR [KIND]]]]]
# Defaults: the target, a 20000 x 20000 REF and a 5000 x 5000 SRC (KIND pan: SRC is the
# scene's aerial rendering in gray; map: its map). Makes the data once
# (bench_register make: tiled GeoTIFFs, REF with overviews, SRC with a rough world file), runs
# `mapglue register` under /usr/bin/time -v and prints the wall time, the peak resident set and the
# corner error against the truth. Extra arguments for register go in $REGISTER_ARGS.
set -euo pipefail
ref_side=${1:-20000}
src_side=${2:-5000}
build=${3:-build}
kind=${5:-pan}
work=${4:-/tmp/mapglue-bench-register-${ref_side}-${src_side}-${kind}}
mkdir -p "$work"
if [[ ! -f "$work/truth.txt" ]]; then
  "$build/bench/bench_register" make "$work" "$ref_side" "$src_side" 4 "$kind"
fi
rm -rf "$work/out"
set +e
/usr/bin/time -v "$build/mapglue" register "$work/src.tif" --ref "$work/ref.tif" --out "$work/out" \
  ${REGISTER_ARGS:-} >"$work/register.log" 2>"$work/time.log"
status=$?
set -e
tail -n 3 "$work/register.log"
wall=$(grep "Elapsed (wall clock)" "$work/time.log" | awk '{print $NF}')
rss_kb=$(grep "Maximum resident set size" "$work/time.log" | awk '{print $NF}')
echo "REF ${ref_side} x ${ref_side}, SRC ${src_side} x ${src_side}: exit ${status}, wall ${wall}, peak RSS $((rss_kb / 1024)) MiB"
"$build/bench/bench_register" check "$work" "$work/out/report.json"
exit $status
