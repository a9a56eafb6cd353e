"""Tests of the `mapglue` Python module (run by ctest: PYTHONPATH=build/python).

Real pairs come from ../shared/data (MAPGLUE_SHARED_DIR); the tests that need them skip without it.
"""
import json
import os
import pathlib
import subprocess
import tempfile
import threading
import unittest

import numpy as np

import mapglue

SHARED = pathlib.Path(os.environ.get("MAPGLUE_SHARED_DIR", pathlib.Path(__file__).resolve().parents[2] / ".." / "shared"))
SRIF_MAP = SHARED / "data" / "srif" / "Optical-Map"
CLI = os.environ.get("MAPGLUE_CLI", "")


def textured(height, width, seed=0):
    """A gray image with blobs and edges SIFT finds keypoints in."""
    rng = np.random.default_rng(seed)
    image = np.zeros((height, width), np.float32)
    for _ in range(60):
        y, x = rng.integers(0, height), rng.integers(0, width)
        r = rng.integers(4, 20)
        yy, xx = np.ogrid[:height, :width]
        image[(yy - y) ** 2 + (xx - x) ** 2 <= r * r] = rng.uniform(0.2, 1.0)
    return image


def assert_same_json(test, a, b, path="result"):
    """Equal JSON values, numbers to 1e-9 relative (the refinement's sums vary in the last bits)."""
    if isinstance(a, dict) and isinstance(b, dict):
        test.assertEqual(sorted(a), sorted(b), path)
        for k in a:
            assert_same_json(test, a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list) and isinstance(b, list):
        test.assertEqual(len(a), len(b), path)
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same_json(test, x, y, f"{path}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        test.assertAlmostEqual(a, b, delta=1e-9 * max(1.0, abs(a)), msg=path)
    else:
        test.assertEqual(a, b, path)


def need_pair():
    pair = (SRIF_MAP / "pair1_1.jpg", SRIF_MAP / "pair1_2.jpg")
    if not all(p.exists() for p in pair):
        raise unittest.SkipTest(f"no shared data at {SRIF_MAP}")
    return pair


class ModuleTest(unittest.TestCase):
    def test_names(self):
        self.assertIn("fastmapglue", mapglue.methods())
        self.assertIn("sift", mapglue.methods())
        self.assertTrue(issubclass(mapglue.Error, Exception))
        self.assertIsInstance(mapglue.__version__, str)

    def test_matcher_defaults_are_the_cli_defaults(self):
        options = mapglue.Matcher(method="sift").options
        self.assertEqual(options["max_keypoints"], 2048)
        self.assertEqual(options["max_side"], 1024)
        self.assertEqual(options["refine"], True)
        self.assertEqual(options["refine_points"], True)
        self.assertEqual(options["refine_max_side"], 4096)
        self.assertEqual(options["ransac"]["threshold"], 5.0)
        self.assertEqual(options["ransac"]["model"], "affine")
        self.assertEqual(options["device"], "cpu")
        self.assertEqual(options["stop_nfa"], -300.0)
        self.assertEqual(mapglue.Matcher(method="sift", stop_nfa=0).options["stop_nfa"], 0.0)
        self.assertEqual(options["verify"]["min_score"], 0.05)
        self.assertEqual(options["verify"]["sure_score"], 0.1)
        self.assertEqual(mapglue.Matcher(method="sift", sure_verification=-1).options["verify"]["sure_score"], -1.0)


class ArrayTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.matcher = mapglue.Matcher(method="sift")
        base = textured(240, 320)
        cls.base = base
        cls.shifted = np.roll(base, (7, 11), axis=(0, 1))

    def check_result(self, r):
        self.assertEqual(r.H.shape, (3, 3))
        self.assertEqual(r.H.dtype, np.float64)
        m = len(r.scores)
        self.assertEqual(r.points0.shape, (m, 2))
        self.assertEqual(r.points0.dtype, np.float32)
        self.assertEqual(r.points1.shape, (m, 2))
        self.assertEqual(r.scores.dtype, np.float32)
        self.assertEqual(r.inliers.shape, (m,))
        self.assertEqual(r.inliers.dtype, np.bool_)
        self.assertEqual(int(r.inliers.sum()), r.num_inliers)
        self.assertIn("total", r.seconds)
        self.assertIsInstance(r.success, bool)
        self.assertEqual(json.loads(r.to_json())["success"], r.success)

    def test_dtypes_and_layouts(self):
        gray8 = (self.base * 255).astype(np.uint8)
        shifted8 = (self.shifted * 255).astype(np.uint8)
        cases = {
            "uint8 HxW": (gray8, shifted8),
            "uint8 HxWx1": (gray8[..., None], shifted8[..., None]),
            "uint8 HxWx3": (np.dstack([gray8] * 3), np.dstack([shifted8] * 3)),
            "uint8 HxWx4": (np.dstack([gray8] * 3 + [np.full_like(gray8, 255)]), np.dstack([shifted8] * 4)),
            "uint16 HxW": ((self.base * 4000).astype(np.uint16), (self.shifted * 4000).astype(np.uint16)),
            "float32 HxW": (self.base, self.shifted),
            "non-contiguous": (np.asfortranarray(np.dstack([gray8] * 3)), np.dstack([shifted8] * 3)[:, :, ::-1]),
        }
        for name, (a, b) in cases.items():
            with self.subTest(name):
                r = self.matcher.match(a, b)
                self.check_result(r)
                self.assertTrue(r.success, r.failure)
                # The shift by (dx, dy) = (11, 7) is what H finds.
                np.testing.assert_allclose(r.H @ [100, 100, 1] / (r.H @ [100, 100, 1])[2], [111, 107, 1], atol=0.5)

    def test_results_in_input_pixels(self):
        # Matched at a quarter of the size, reported in the inputs' pixels.
        big = np.kron(self.base, np.ones((2, 2), np.float32))
        big_shifted = np.roll(big, (14, 22), axis=(0, 1))
        matcher = mapglue.Matcher(method="sift", max_side=320, refine=False)
        r = matcher.match(big, big_shifted)
        self.assertTrue(r.success, r.failure)
        p = r.H @ [200, 200, 1]
        np.testing.assert_allclose(p[:2] / p[2], [222, 214], atol=1.0)
        inl = r.inliers
        # An inlier is within the RANSAC threshold at half size: twice that here, plus H's own error.
        tolerance = 2 * matcher.options["ransac"]["threshold"] + 1
        np.testing.assert_allclose(r.points1[inl] - r.points0[inl], np.tile([22, 14], (inl.sum(), 1)), atol=tolerance)
        self.assertLess(r.points0[:, 0].max(), 640)
        self.assertGreater(r.points0[:, 0].max(), 320)

    def test_wrong_inputs_are_clear_errors(self):
        good = (self.base * 255).astype(np.uint8)
        bad = {
            "int64": (np.zeros((50, 50), np.int64), TypeError, "dtype"),
            "float64": (np.zeros((50, 50)), TypeError, "float32"),
            "1-d": (np.zeros(50, np.uint8), ValueError, "dimensions"),
            "4-d": (np.zeros((2, 5, 5, 3), np.uint8), ValueError, "dimensions"),
            "5 channels": (np.zeros((50, 50, 5), np.uint8), ValueError, "channels"),
            "empty": (np.zeros((0, 50), np.uint8), ValueError, "empty"),
            "list": ([[1, 2], [3, 4]], TypeError, "NumPy array"),
        }
        for name, (image, kind, words) in bad.items():
            with self.subTest(name):
                with self.assertRaisesRegex(kind, words):
                    self.matcher.match(image, good)

    def test_library_errors_raise_mapglue_error(self):
        with self.assertRaisesRegex(mapglue.Error, "no-such-file.png"):
            self.matcher.match("no-such-file.png", "other.png")
        with self.assertRaisesRegex(mapglue.Error, "bogus"):
            mapglue.Matcher(method="bogus")
        with self.assertRaisesRegex(mapglue.Error, "device"):
            mapglue.Matcher(method="sift", device="tpu")
        with self.assertRaisesRegex(mapglue.Error, "rotations"):
            mapglue.Matcher(method="sift", rotations=3)
        with self.assertRaisesRegex(mapglue.Error, "early stop"):
            mapglue.Matcher(method="sift", stop_nfa=1)
        with self.assertRaisesRegex(mapglue.Error, "re-match"):
            mapglue.Matcher(method="sift", rematch=-1)
        with self.assertRaisesRegex(mapglue.Error, "no-model.safetensors"):
            mapglue.Matcher(model="no-model.safetensors")
        with self.assertRaises(mapglue.Error):
            mapglue.load_image(__file__)  # not an image

    def test_extract(self):
        f = mapglue.extract((self.base * 255).astype(np.uint8), method="sift", max_keypoints=100)
        n = f["keypoints"].shape[0]
        self.assertGreater(n, 10)
        self.assertLessEqual(n, 100)
        self.assertEqual(f["keypoints"].dtype, np.float32)
        self.assertEqual(f["scores"].shape, (n,))
        self.assertEqual(f["descriptors"].shape, (n, 128))
        self.assertEqual(f["image_size"], (320, 240))
        self.assertTrue((f["keypoints"] >= 0).all() and (f["keypoints"][:, 0] < 320).all())
        again = self.matcher.extract(np.dstack([(self.base * 255).astype(np.uint8)] * 3))
        self.assertEqual(again["descriptors"].dtype, np.float32)

    def test_load_image(self):
        with tempfile.TemporaryDirectory() as d:
            # A 16-bit PNG written by the library's own loader path is awkward; write raw PGM.
            path = pathlib.Path(d) / "gray.pgm"
            gray = (self.base * 255).astype(np.uint8)
            path.write_bytes(b"P5 320 240 255\n" + gray.tobytes())
            image = mapglue.load_image(path)
            self.assertEqual(image.shape, (240, 320, 3))
            self.assertEqual(image.dtype, np.uint8)
            np.testing.assert_array_equal(image[..., 0], gray)
            self.assertEqual(mapglue.load_image(str(path), max_side=160).shape, (120, 160, 3))
            r = self.matcher.match(path, image)  # a path and an array
            self.assertTrue(r.success)
            np.testing.assert_allclose(r.H, np.eye(3), atol=1e-3)

    def test_gil_released_while_matching(self):
        big = np.kron(self.base, np.ones((4, 4), np.float32))
        matcher = mapglue.Matcher(method="sift", max_side=0, max_keypoints=8000)
        ticks = []
        done = threading.Event()

        def tick():
            while not done.is_set():
                ticks.append(1)
                done.wait(0.001)

        t = threading.Thread(target=tick)
        t.start()
        before = len(ticks)
        matcher.match(big, big)
        during = len(ticks) - before
        done.set()
        t.join()
        self.assertGreater(during, 3)


class RealPairTest(unittest.TestCase):
    def test_default_matches_the_cli(self):
        """Matcher()'s defaults are `mapglue match`'s: the same images give the same homography."""
        path0, path1 = need_pair()
        if not CLI:
            self.skipTest("MAPGLUE_CLI is not set")
        try:
            matcher = mapglue.Matcher()
        except mapglue.Error as e:
            self.skipTest(f"no default model: {e}")
        r = matcher.match(str(path0), str(path1))
        self.assertTrue(r.success, r.failure)
        self.assertGreater(r.num_inliers, 50)
        with tempfile.TemporaryDirectory() as out:
            subprocess.run([CLI, "match", str(path0), str(path1), "--out", out], check=True, capture_output=True)
            cli = json.loads((pathlib.Path(out) / "result.json").read_text())
            csv = np.loadtxt(pathlib.Path(out) / "matches.csv", delimiter=",", skiprows=1, ndmin=2)
        np.testing.assert_allclose(r.H, np.array(cli["H_1_from_0"]), rtol=1e-7, atol=1e-9)
        mine = json.loads(r.to_json())
        for j in (mine, cli):
            del j["seconds"]
            if j["refinement"]:
                del j["refinement"]["seconds"]
            for c in (j.get("ensemble") or {}).get("candidates", []):
                del c["seconds"]
        assert_same_json(self, mine, cli)
        np.testing.assert_allclose(r.points0, csv[:, 0:2], atol=1e-3)
        np.testing.assert_allclose(r.points1, csv[:, 2:4], atol=1e-3)
        np.testing.assert_array_equal(r.inliers, csv[:, 5] == 1)

    def test_arrays_and_paths_agree(self):
        path0, path1 = need_pair()
        matcher = mapglue.Matcher(method="sift")
        a = matcher.match(path0, path1)
        b = matcher.match(mapglue.load_image(path0), mapglue.load_image(path1))
        np.testing.assert_allclose(a.H, b.H, atol=1e-9)
        self.assertEqual(a.num_inliers, b.num_inliers)

    def test_evaluate(self):
        need_pair()
        report = mapglue.evaluate(f"srif:{SRIF_MAP}", "sift", difficulties="easy", repeats=1, pairs="1")
        self.assertEqual(report["method"], "sift")
        self.assertEqual(len(report["pairs"]), 1)
        self.assertIn("easy", report["summary"])
        self.assertEqual(report["options"]["method_options"]["extractor"], "sift")
        with self.assertRaisesRegex(mapglue.Error, "no-such"):
            mapglue.evaluate("srif:/no-such-folder", "sift")


if __name__ == "__main__":
    unittest.main()
