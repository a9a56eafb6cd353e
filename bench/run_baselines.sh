#!/usr/bin/env bash
# The baseline table of the benchmark: SIFT, ORB and AKAZE on SRIF's five groups and on
# NIR-VIS-RS, Easy/Normal/Hard, 5 repeats. Writes one JSON per dataset into OUT (default
# bench-results/) and prints the tables.  Usage: bench/run_baselines.sh [OUT] [extra eval args]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-bench-results}
shift || true
data=${MAPGLUE_SHARED:-../shared}/data
mkdir -p "$out"
specs=()
for group in Optical-Map Optical-Optical Optical-Infrared Optical-Depth Nighttime; do
  specs+=("srif:$data/srif/$group")
done
specs+=("nirvis:$data/nir-vis-rs")
for spec in "${specs[@]}"; do
  name=$(basename "${spec#*:}")
  echo "== $spec"
  ./build/mapglue eval --dataset "$spec" --method sift,orb,akaze --repeats 5 --quiet \
      --out "$out/baselines-$name.json" "$@"
done
