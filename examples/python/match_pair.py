"""Registers two images with mapglue's default method and prints the homography.

    PYTHONPATH=build/python python3 examples/python/match_pair.py IMAGE0 IMAGE1 [METHOD]
"""
import sys

import mapglue


def main(argv):
    if len(argv) < 3:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    matcher = mapglue.Matcher(method=argv[3] if len(argv) > 3 else "fastmapglue")
    result = matcher.match(argv[1], argv[2])  # NumPy arrays work too (H x W x 3, RGB)
    print(result)
    if not result.success:
        print("no homography:", result.failure, file=sys.stderr)
        return 3
    print("H_1_from_0 =\n", result.H)
    print(f"{result.inliers.sum()} inliers of {len(result.scores)} matches, {result.seconds['total']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
