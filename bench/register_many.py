#!/usr/bin/env python3
"""Speed of a batch of `register` (not run by ctest): the same 8-source batch serially in one
process and on a dask.distributed LocalCluster of 2 worker processes with 1 thread each, in one
run, as a ratio. The scene: a generated aerial image as REF (world file) and crops of its map.

    PYTHONPATH=build/python MAPGLUE_CLI=build/mapglue python3 bench/register_many.py [SOURCES]
"""
import os
import pathlib
import sys
import tempfile
import time

import mapglue
import mapglue.distributed

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "python" / "tests"))
from scenes import crops_scene  # noqa: E402

CLI = os.environ.get("MAPGLUE_CLI", str(pathlib.Path(__file__).resolve().parents[1] / "build" / "mapglue"))
OPTIONS = {"rotations": 1, "max_keypoints": 1024, "transform": "affine"}


def scene(folder, count):
    """REF, a 640 x 560 generated aerial image, and `count` 480 x 440 crops of its map."""
    ref, sources = crops_scene(folder, CLI, (640, 560), [(16 * k, 12 * (k % 5)) for k in range(count)], (480, 440))
    return ref, [str(s) for s in sources]


def main():
    count = int(sys.argv[1]) if len(sys.argv) > 1 else 8
    import distributed
    with tempfile.TemporaryDirectory(prefix="mapglue-bench-dask-") as tmp:
        folder = pathlib.Path(tmp)
        ref, sources = scene(folder, count)
        times = {}
        for threads in (1, 2):
            start = time.perf_counter()
            reports = mapglue.register(sources, ref, folder / f"serial{threads}", threads=threads, **OPTIONS)
            times[f"serial, 1 process, {threads} thread(s)"] = time.perf_counter() - start
            ok = sum(r.success for r in reports)
        cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
        client = distributed.Client(cluster)
        client.run(lambda: None)  # workers up before the clock starts
        start = time.perf_counter()
        summary = mapglue.distributed.register_many(sources, ref, folder / "dask", client=client, progress=False,
                                                    **OPTIONS)
        times["dask, 2 workers x 1 thread"] = time.perf_counter() - start
        client.close()
        cluster.close()
        base = times["serial, 1 process, 1 thread(s)"]
        print(f"{count} sources, {ok} registered serially, {int(summary['success'].sum())} on dask; "
              f"CPU: {open('/proc/cpuinfo').read().split('model name')[1].split(':')[1].splitlines()[0].strip()}")
        for name, t in times.items():
            print(f"  {name:32s} {t:7.1f} s   {base / t:4.2f}x the 1-thread serial batch")


if __name__ == "__main__":
    main()
