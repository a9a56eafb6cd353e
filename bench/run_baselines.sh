#!/usr/bin/env bash
# The baseline table of the benchmark: SIFT, ORB and AKAZE on SRIF's five groups and on
# NIR-VIS-RS, Easy/Normal/Hard, 5 repeats, on the held-out split every trained model reports on
# (SRIF pairs 121-150 of each group, the last 20 % of NIR-VIS-RS: positions 58-72).
# Writes one JSON per dataset into OUT (default bench-results/) and prints the tables.
#   Usage: bench/run_baselines.sh [OUT]      SRIF_PAIRS=1-150 NIRVIS_PAIRS=1-72 for every pair;
#   MAPGLUE_BIN=path runs another build of mapglue, METHODS=a,b other methods, REPEATS=n fewer
#   repeats, MODEL=file the model file of a learned method, TAG=name the prefix of the JSON files,
#   EXTRA="--rotations 4 ..." more eval options (the registration stages).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-bench-results}
data=${MAPGLUE_SHARED:-../shared}/data
methods=${METHODS:-sift,orb,akaze}
mkdir -p "$out"
run() {
  local spec=$1 pairs=$2 name
  name=$(basename "${spec#*:}")
  echo "== $spec (pairs $pairs)"
  "${MAPGLUE_BIN:-./build/mapglue}" eval --dataset "$spec" --method "$methods" --repeats "${REPEATS:-5}" \
      --pairs "$pairs" --quiet ${MODEL:+--model "$MODEL"} ${EXTRA:-} --out "$out/${TAG:-baselines}-$name.json"
}
for group in Optical-Map Optical-Optical Optical-Infrared Optical-Depth Nighttime; do
  run "srif:$data/srif/$group" "${SRIF_PAIRS:-121-150}"
done
run "nirvis:$data/nir-vis-rs" "${NIRVIS_PAIRS:-58-72}"
