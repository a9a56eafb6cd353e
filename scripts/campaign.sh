#!/usr/bin/env bash
# The training campaign (issue 13): one run folder beside the checkout, continued with --resume in
# every session; when the folder is gone (a new machine) it starts again from the shipped weights
# (scripts/campaign.json: init_weights, init_matcher). Runs at the lowest priority, so builds and
# tests come first. Usage: scripts/campaign.sh [RUN_DIR]   (default ../campaign/run)
#   MAPGLUE_CAMPAIGN_SECONDS  stop after this much wall time (default: no limit; a checkpoint is
#                             written every config.checkpoint_every steps and on SIGTERM)
set -euo pipefail
cd "$(dirname "$0")/.."
run=${1:-../campaign/run}
synth=../campaign/synth-train
[ -x build/mapglue ] || { echo "campaign: build/mapglue is missing (run scripts/setup.sh)" >&2; exit 1; }
if [ ! -f "$synth/map/s1299.png" ]; then
  ./build/mapglue synth --out "$synth" --count 300 --first-seed 1000
fi
export MAPGLUE_THREADS=${MAPGLUE_THREADS:-2} OMP_WAIT_POLICY=PASSIVE
args=(train --out "$run")
if [ -f "$run/checkpoint.pt" ]; then
  args+=(--resume)
else
  args+=(--config scripts/campaign.json)
fi
if [ -n "${MAPGLUE_CAMPAIGN_SECONDS:-}" ]; then
  # max_seconds lives in the run's config; a resumed run keeps its own, so stop it with a signal.
  exec timeout --signal=TERM "$MAPGLUE_CAMPAIGN_SECONDS" nice -n 19 ./build/mapglue "${args[@]}"
fi
exec nice -n 19 ./build/mapglue "${args[@]}"
