#!/usr/bin/env bash
# Starts or resumes a training run of the shipped model's stages (docs/training.md): one run
# folder beside the checkout, continued with --resume when it holds a checkpoint, started from
# CONFIG (whose init_weights is the shipped file) when it does not, e.g. on a new machine.
# scripts/campaign.json fine-tunes the shipped model with its detector head frozen (no detector
# loss): the encoder, the descriptor head and the matcher learn the matching, raw-descriptor and
# dense losses around the shipped keypoints, so the ground-truth correspondences per pair stay
# where the shipped lattice puts them (docs/training.md, the recipe's stage 3).
# Runs at the lowest priority, so builds and tests come first: nice 19, started by setsid
# with its scheduler autogroup niced too (with autogroups on, a plain nice only ranks a process
# against the others of its autogroup). To keep it off one core: taskset -c 1 scripts/campaign.sh ...
# Usage: scripts/campaign.sh [RUN_DIR [CONFIG]]   (default ../campaign/ft-sim, scripts/campaign.json;
#   CONFIG starts RUN_DIR when it holds no checkpoint yet: scripts/fine-stage.json for the fine
#   matching head, in ../campaign/fine; scripts/fine-centred-stage.json for its centred
#   successor, in ../campaign/fine-centred; scripts/joint-stage.json for the joint stage
#   (backbone, matcher and fine head together), in ../campaign/joint; scripts/repeatable-stage.json
#   for a model trained from random weights with a cross-view detector target, in
#   ../campaign/repeatable)
#   MAPGLUE_CAMPAIGN_SECONDS  stop after this much wall time (default: no limit; a checkpoint is
#                             written every config.checkpoint_every steps and on SIGTERM)
set -euo pipefail
cd "$(dirname "$0")/.."
run=${1:-../campaign/ft-sim}
config=${2:-scripts/campaign.json}
[ -f "$config" ] || { echo "campaign: no configuration $config" >&2; exit 1; }
synth=../campaign/synth-train
[ -x build/mapglue ] || { echo "campaign: build/mapglue is missing (run scripts/setup.sh)" >&2; exit 1; }
if [ ! -f "$synth/map/s1299.png" ]; then
  ./build/mapglue synth --out "$synth" --count 300 --first-seed 1000
fi
export MAPGLUE_THREADS=${MAPGLUE_THREADS:-2} OMP_WAIT_POLICY=PASSIVE
deadline=
[ -n "${MAPGLUE_CAMPAIGN_SECONDS:-}" ] && deadline=$((SECONDS + MAPGLUE_CAMPAIGN_SECONDS))

# lowest COMMAND...: runs COMMAND at nice 19 under setsid, its new autogroup niced as well.
lowest() {
  setsid --wait bash -c 'echo 19 > /proc/self/autogroup 2>/dev/null || true; exec nice -n 19 "$@"' lowest "$@"
}

# train DIR CONFIG: starts or resumes the run in DIR; returns when it stops (steps, deadline, signal).
train() {
  local dir=$1 config=$2 args
  args=(train --out "$dir")
  if [ -f "$dir/checkpoint.pt" ]; then args+=(--resume); else args+=(--config "$config"); fi
  if [ -n "$deadline" ]; then
    local left=$((deadline - SECONDS))
    ((left > 0)) || return 0
    lowest timeout --signal=TERM "$left" ./build/mapglue "${args[@]}"
  else
    lowest ./build/mapglue "${args[@]}"
  fi
}

mkdir -p "$(dirname "$run")"
echo "campaign: $run ($config)"
train "$run" "$config"
