#!/usr/bin/env bash
# The speed of a whole `mapglue match` as a user runs it (not run by ctest): SIFT, a plain
# fastmapglue match (no rotation search, no re-match, no refinement) and the defaults, on one pair
# at 640 px and 2,048 keypoints, each run REPEATS times in turn so that a change of load hits all
# alike. Prints the median wall time of each and its ratio to SIFT's, and the CPU named.
#   bench/bench_match.sh [IMAGE0 IMAGE1 [REPEATS [BUILD_DIR]]]
# Default pair: SRIF Optical-Map pair 121 (held out) from ../shared/data, else a generated
# map/aerial pair (`mapglue synth`). Threads: $MAPGLUE_THREADS (default: every core).
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
build=${4:-$here/build}
repeats=${3:-3}
work=$(mktemp -d /tmp/mapglue-bench-match.XXXXXX)
trap 'rm -rf "$work"' EXIT
if [[ -n ${1:-} && -n ${2:-} ]]; then
  image0=$1 image1=$2
elif [[ -f $here/../shared/data/srif/Optical-Map/pair121_2.jpg ]]; then
  image0=$here/../shared/data/srif/Optical-Map/pair121_2.jpg image1=$here/../shared/data/srif/Optical-Map/pair121_1.jpg
else
  "$build/mapglue" synth --out "$work/synth" --count 1 --first-seed 7 --width 640 --height 480 >/dev/null
  image0=$work/synth/map/s7.png image1=$work/synth/aerial/s7.png
fi
common=(--max-side 640 --max-keypoints 2048)
names=(sift fastmapglue-plain fastmapglue default)
args=("--method sift" "--method fastmapglue --rotations 1 --rematch 0 --refine off" "--method fastmapglue" "")
grep -m1 "model name" /proc/cpuinfo | sed 's/^.*: /CPU: /'
echo "threads: ${MAPGLUE_THREADS:-every core}; pair: $image0 -> $image1; $repeats runs each"
declare -A times
for ((r = 0; r < repeats; ++r)); do
  for i in "${!names[@]}"; do
    start=$(date +%s.%N)
    # shellcheck disable=SC2086
    "$build/mapglue" match "$image0" "$image1" --out "$work/${names[$i]}" "${common[@]}" ${args[$i]} >/dev/null
    end=$(date +%s.%N)
    times[${names[$i]}]+="$(echo "$end - $start" | bc) "
  done
done
median() { tr ' ' '\n' | grep -v '^$' | sort -g | awk '{a[NR] = $1} END {print a[int((NR + 1) / 2)]}'; }
base=$(echo "${times[sift]}" | median)
printf '%-20s %10s %8s %s\n' what "median s" "x SIFT" "result"
for name in "${names[@]}"; do
  m=$(echo "${times[$name]}" | median)
  result=$(python3 -c 'import json, sys; j = json.load(open(sys.argv[1])); print("inliers", j["inliers"], "candidates", len(j["rotation"]["candidates"]), "rematch", j.get("rematch"))' "$work/$name/result.json")
  printf '%-20s %10.2f %8.2f %s\n' "$name" "$m" "$(echo "$m / $base" | bc -l)" "$result"
done
