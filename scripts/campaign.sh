#!/usr/bin/env bash
# The training campaign (issue 13), in stages, each a run folder beside the checkout that is
# continued with --resume in every session:
#   1. detector  (scripts/detector-stage.json): the detector head alone learns ALIKE-t's keypoints,
#                starting from the shipped weights; everything else frozen.
#   2. run       (scripts/campaign.json): the detector and the encoder frozen at stage 1's, the
#                descriptor head and the matcher learn the matching losses around the new
#                keypoints. Its init_weights is stage 1's model, whatever the file says.
# A stage is done when its log.csv reaches its config's steps; a folder that is gone (a new machine)
# starts its stage again. Runs at the lowest priority, so builds and tests come first.
# Usage: scripts/campaign.sh [RUN_DIR]   (default ../campaign/run; stage 1 lies beside it, "detector")
#   MAPGLUE_CAMPAIGN_SECONDS  stop after this much wall time (default: no limit; a checkpoint is
#                             written every config.checkpoint_every steps and on SIGTERM)
set -euo pipefail
cd "$(dirname "$0")/.."
run=${1:-../campaign/run}
detector=$(dirname "$run")/detector
synth=../campaign/synth-train
[ -x build/mapglue ] || { echo "campaign: build/mapglue is missing (run scripts/setup.sh)" >&2; exit 1; }
if [ ! -f "$synth/map/s1299.png" ]; then
  ./build/mapglue synth --out "$synth" --count 300 --first-seed 1000
fi
export MAPGLUE_THREADS=${MAPGLUE_THREADS:-2} OMP_WAIT_POLICY=PASSIVE
deadline=
[ -n "${MAPGLUE_CAMPAIGN_SECONDS:-}" ] && deadline=$((SECONDS + MAPGLUE_CAMPAIGN_SECONDS))

# The last step in a run folder's log (0 when it has none).
last_step() { [ -f "$1/log.csv" ] && tail -n 1 "$1/log.csv" | cut -d, -f1 | grep -E '^[0-9]+$' || echo 0; }
config_steps() { python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["steps"])' "$1"; }

# train DIR CONFIG: starts or resumes the stage in DIR; returns when it stops (steps, deadline, signal).
train() {
  local dir=$1 config=$2 args
  args=(train --out "$dir")
  if [ -f "$dir/checkpoint.pt" ]; then args+=(--resume); else args+=(--config "$config"); fi
  if [ -n "$deadline" ]; then
    local left=$((deadline - SECONDS))
    ((left > 0)) || return 0
    timeout --signal=TERM "$left" nice -n 19 ./build/mapglue "${args[@]}"
  else
    nice -n 19 ./build/mapglue "${args[@]}"
  fi
}

mkdir -p "$(dirname "$run")"
if (($(last_step "$detector") < $(config_steps scripts/detector-stage.json))); then
  echo "campaign: stage 1 (detector) in $detector"
  train "$detector" scripts/detector-stage.json
  (($(last_step "$detector") >= $(config_steps scripts/detector-stage.json))) || exit 0
fi
stage2=$(dirname "$run")/campaign-stage2.json
python3 - scripts/campaign.json "$detector/model.safetensors" "$stage2" <<'EOF'
import json, sys
config = json.load(open(sys.argv[1]))
config["init_weights"] = sys.argv[2]
json.dump(config, open(sys.argv[3], "w"), indent=2)
EOF
echo "campaign: stage 2 (descriptors and matcher) in $run, from $detector/model.safetensors"
train "$run" "$stage2"
