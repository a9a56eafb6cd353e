"""mapglue.register and mapglue.distributed.register_many against `mapglue register` (run by ctest).

The scene: a generated aerial image as REF, georeferenced by a world file, and crops of its map as
the sources; one source is not an image at all.
"""
import csv
import os
import pathlib
import shutil
import subprocess
import tempfile
import threading
import time
import unittest

import mapglue
import mapglue.distributed
from scenes import crops_scene

CLI = os.environ.get("MAPGLUE_CLI", "")
# Fewer keypoints and no rotation search, as the CLI's register tests (the crops are upright).
OPTIONS = {"rotations": 1, "max_keypoints": 1024, "transform": "affine", "threads": 1}
CLI_FLAGS = ["--rotations", "1", "--max-keypoints", "1024", "--transform", "affine"]
CROPS = [(0, 0), (40, 30), (72, 80), (20, 60)]


def make_scene(folder):
    """REF (ref.png + ref.pgw, 0.5 m pixels) and the sources: three crops of the map and a broken file."""
    ref, sources = crops_scene(folder, CLI, (512, 480), CROPS[:3], (440, 400))
    broken = folder / "broken.png"
    broken.write_bytes(b"this is not an image\n")
    sources.insert(2, broken)
    return ref, [str(s) for s in sources]


def cli_register(sources, ref, out):
    env = dict(os.environ, MAPGLUE_THREADS="1")
    return subprocess.run([CLI, "register", *sources, "--ref", str(ref), "--out", str(out), *CLI_FLAGS],
                          capture_output=True, text=True, env=env)


def summary_rows(out):
    """summary.csv's rows, `out` made relative and the timing left out (it differs run to run)."""
    with open(pathlib.Path(out) / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r["out"] = os.path.relpath(r["out"], out)
        r.pop("seconds")
        r["rms_px"] = round(float(r["rms_px"]), 3)
    return rows


def gcp_numbers(path):
    with open(path) as f:
        return [[round(float(v), 3) for v in line.split(",")[:4]] for line in f if line[:1].isdigit() or line[:1] == "-"]


class Scene:
    """The scene and the CLI's serial batch over it, made once for every test here."""
    dir = ref = sources = serial = cli = None


def setUpModule():
    if not CLI:
        return
    Scene.dir = pathlib.Path(tempfile.mkdtemp(prefix="mapglue-py-register-"))
    Scene.ref, Scene.sources = make_scene(Scene.dir)
    Scene.serial = Scene.dir / "serial"
    Scene.cli = cli_register(Scene.sources, Scene.ref, Scene.serial)  # exit 1: the broken source


def tearDownModule():
    if Scene.dir:
        shutil.rmtree(Scene.dir, ignore_errors=True)


class SceneTest(unittest.TestCase):
    def setUp(self):
        self.dir, self.ref, self.sources, self.serial, self.cli = (Scene.dir, Scene.ref, Scene.sources, Scene.serial,
                                                                   Scene.cli)


@unittest.skipUnless(CLI, "MAPGLUE_CLI (the mapglue program) not set")
class RegisterTest(SceneTest):

    def test_one_source_gives_the_clis_control_points_and_raster(self):
        self.assertEqual(self.cli.returncode, 1, self.cli.stderr)
        src = self.sources[0]
        report = mapglue.register(src, self.ref, self.dir / "one", **OPTIONS)
        self.assertIsInstance(report, mapglue.Report)
        self.assertTrue(report.success, report.to_json())
        self.assertEqual(report.src, src)
        self.assertGreater(report.num_inliers, 20)
        self.assertIn('"success": true', report.to_json())
        cli_dir = self.serial / "map0"
        self.assertEqual(gcp_numbers(self.dir / "one" / "gcps.points"), gcp_numbers(cli_dir / "gcps.points"))
        ours = mapglue.load_image(self.dir / "one" / "georef.tif")
        theirs = mapglue.load_image(cli_dir / "georef.tif")
        self.assertEqual(ours.shape, theirs.shape)
        self.assertLessEqual(int(abs(ours.astype(int) - theirs.astype(int)).max()), 1)
        # Run again: registered before, skipped.
        again = mapglue.register(src, self.ref, self.dir / "one", **OPTIONS)
        self.assertTrue(again.skipped)
        self.assertEqual(again.num_inliers, report.num_inliers)

    def test_a_batch_writes_the_clis_summary_and_reports_the_broken_source(self):
        reports = mapglue.register(self.sources, self.ref, self.dir / "batch", **OPTIONS)
        self.assertEqual([r.success for r in reports], [True, True, False, True])
        self.assertIn("broken.png", reports[2].failure)
        self.assertEqual(summary_rows(self.dir / "batch"), summary_rows(self.serial))

    def test_bad_input_raises_the_clis_message(self):
        with self.assertRaisesRegex(mapglue.Error, "nothere.tif: no such file"):
            mapglue.register(self.sources[0], self.dir / "nothere.tif", self.dir / "bad", **OPTIONS)
        with self.assertRaisesRegex(TypeError, "unknown option 'tiles'"):
            mapglue.register(self.sources[0], self.ref, self.dir / "bad", tiles=3)
        with self.assertRaisesRegex(mapglue.Error, "transform"):
            mapglue.register(self.sources[0], self.ref, self.dir / "bad", transform="spline")


def have_distributed():
    try:
        import distributed  # noqa: F401
        return True
    except ImportError:
        return False


@unittest.skipUnless(CLI, "MAPGLUE_CLI (the mapglue program) not set")
@unittest.skipUnless(have_distributed(), "dask.distributed not installed (Debian: python3-distributed)")
class RegisterManyTest(SceneTest):

    def cluster(self):
        import distributed
        cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                           dashboard_address=None)
        return cluster, distributed.Client(cluster)

    def check_outputs(self, out):
        for k in (0, 1, 3):
            folder = out / pathlib.Path(self.sources[k]).stem
            for name in ("georef.tif", "gcps.vrt", "gcps.points", "overlay.png", "matches.png", "report.json"):
                self.assertTrue((folder / name).is_file(), folder / name)
        leftovers = [p for p in out.rglob("*") if ".tmp" in p.name]
        self.assertEqual(leftovers, [], "temporary files left behind")

    def test_two_workers_give_the_serial_batchs_summary(self):
        cluster, client = self.cluster()
        try:
            out = self.dir / "dask"
            summary = mapglue.distributed.register_many(self.sources, self.ref, out, client=client, progress=False,
                                                        **OPTIONS)
        finally:
            client.close()
            cluster.close()
        self.assertEqual(list(summary["success"]), [True, True, False, True])
        self.assertIn("broken.png", summary["reason"][2])
        self.assertEqual(summary_rows(out), summary_rows(self.serial))
        self.check_outputs(out)
        # A rerun on a fresh cluster skips what is registered and retries only the broken one.
        summary = mapglue.distributed.register_many(self.sources, self.ref, out, progress=False, **OPTIONS)
        self.assertEqual(list(summary["skipped"]), [True, True, False, True])

    def test_a_worker_killed_mid_batch_loses_nothing(self):
        import signal
        cluster, client = self.cluster()
        out = self.dir / "killed"
        pids = list(client.run(os.getpid).values())
        self.assertEqual(len(pids), 2)

        def kill_one():
            # Once the first report is written a task is running on every worker: kill one of them.
            deadline = time.time() + 120
            while time.time() < deadline and not list(out.rglob("report.json")):
                time.sleep(0.2)
            os.kill(pids[0], signal.SIGKILL)

        killer = threading.Thread(target=kill_one)
        killer.start()
        try:
            summary = mapglue.distributed.register_many(self.sources, self.ref, out, client=client, progress=False,
                                                        retries=2, **OPTIONS)
        finally:
            killer.join()
            client.close()
            cluster.close()
        self.assertEqual(list(summary["success"]), [True, True, False, True])
        self.assertEqual(summary_rows(out), summary_rows(self.serial))
        self.check_outputs(out)


if __name__ == "__main__":
    unittest.main()
