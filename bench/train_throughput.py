#!/usr/bin/env python3
"""Training throughput of a stage configuration under a few settings (not run by ctest).

Runs `mapglue train` for a few steps per variant of CONFIG (default the repeatable stage,
scripts/repeatable-stage.json) in fresh run folders under a temporary directory, and reports per
variant the median seconds per step (the first two steps left out: start-up and first
allocations), pair samples per hour and ground-truth positives per pair (the correspondences a
sample gives the matching loss). Learning per sample (AUC per sample) needs runs long enough to
reach a non-zero AUC and is not measured here.

    MAPGLUE_THREADS=1 taskset -c 0 python3 bench/train_throughput.py [CONFIG] [STEPS]
"""
import copy
import csv
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
CLI = os.environ.get("MAPGLUE_CLI", str(ROOT / "build" / "mapglue"))

# (name, changes to the configuration: top-level keys, "data.size" for data keys)
VARIANTS = [
    ("as configured", {}),
    ("2,048 keypoints", {"keypoints": 2048}),
    ("320 px views", {"data.size": 320}),
    ("batch 2 as 2 micro-batches of 1", {"micro_batch": 1}),
    ("batch 4 as 2 micro-batches of 2", {"batch_size": 4, "micro_batch": 2}),
]


def variant_config(base, changes, steps):
    c = copy.deepcopy(base)
    for key, value in changes.items():
        if key.startswith("data."):
            c["data"][key[5:]] = value
        else:
            c[key] = value
    c["steps"] = steps
    c["checkpoint_every"] = steps
    c["val_every"] = 0
    return c


def main():
    config_path = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else ROOT / "scripts" / "repeatable-stage.json")
    steps = int(sys.argv[2]) if len(sys.argv) > 2 else 10
    base = json.loads(config_path.read_text())
    rows = []
    with tempfile.TemporaryDirectory(prefix="mapglue-train-throughput-") as tmp:
        for name, changes in VARIANTS:
            run = pathlib.Path(tmp) / f"run{len(rows)}"
            cfg = pathlib.Path(tmp) / f"config{len(rows)}.json"
            cfg.write_text(json.dumps(variant_config(base, changes, steps)))
            done = subprocess.run([CLI, "train", "--config", str(cfg), "--out", str(run)], cwd=ROOT,
                                  capture_output=True, text=True)
            if done.returncode != 0:
                sys.exit(f"train_throughput: {name}: mapglue train failed:\n{done.stderr[-2000:]}")
            with open(run / "log.csv") as f:
                log = list(csv.DictReader(f))
            timed = log[2:] if len(log) > 3 else log
            seconds = statistics.median(float(r["seconds"]) for r in timed)
            positives = statistics.mean(float(r["positives"]) for r in log)
            batch = variant_config(base, changes, steps)["batch_size"]
            rows.append((name, seconds, batch * 3600 / seconds, positives))
            print(f"{name:34s} {seconds:6.2f} s/step  {batch * 3600 / seconds:6.0f} pair samples/h  "
                  f"{positives:5.1f} positives/pair", flush=True)
    base_rate = rows[0][2]
    print(f"\n| setting | s/step | pair samples per hour | vs configured | positives per pair |")
    print("|---|---|---|---|---|")
    for name, seconds, rate, positives in rows:
        print(f"| {name} | {seconds:.2f} | {rate:.0f} | {rate / base_rate:.2f}x | {positives:.1f} |")


if __name__ == "__main__":
    main()
