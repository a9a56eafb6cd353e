#!/usr/bin/env python3
"""Markdown rows of AUC@3/5/10 per level from `mapglue eval --out` JSON files.

usage: bench/auc_table.py FILE.json [FILE.json ...]
One row per (file, method): dataset, method, the tag (the file name before the first '-'),
easy / normal / hard AUC@3 / @5 / @10, matches per cell and seconds per cell.
"""
import json
import os
import sys


def runs(path):
    with open(path) as f:
        data = json.load(f)
    return data["runs"] if "runs" in data else [data]


def main(paths):
    print("| dataset | method | setting | easy @3 / @5 / @10 | normal @3 / @5 / @10 | hard @3 / @5 / @10 | s/cell |")
    print("|---|---|---|---|---|---|---|")
    for path in paths:
        tag = os.path.basename(path).split("-")[0]
        for run in runs(path):
            summary = run["summary"]
            cells = []
            for level in ("easy", "normal", "hard"):
                s = summary.get(level)
                cells.append(" / ".join(f"{s[k]:.1f}" for k in ("auc@3", "auc@5", "auc@10")) if s else "-")
            seconds = sum(s["seconds"] for s in summary.values()) / max(1, len(summary))
            dataset = run["dataset"].split(":", 1)[-1].rstrip("/").split("/")[-1]
            print(f"| {dataset} | {run['method']} | {tag} | {' | '.join(cells)} | {seconds:.2f} |")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
