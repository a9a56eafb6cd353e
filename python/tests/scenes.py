"""Generated georeferenced scenes for the register tests and benchmarks.

`crops_scene` writes REF, a generated aerial image with a world file (0.5 m pixels), and
sources cut from the same scene's map, so every source has a known place on REF.
"""
import pathlib
import subprocess

WORLD_FILE = "0.5\n0\n0\n-0.5\n300000.25\n4499999.75\n"


def crops_scene(folder, cli, size, crops, crop_size):
    """REF (folder/ref.png + ref.pgw) and one map crop per (x, y) of `crops`, each crop_size (w, h).

    `cli` is the mapglue program (its `synth` draws the scene, seed 12, `size` = (w, h)); returns
    REF's path and the sources' paths, folder/map0.png, map1.png, ...
    """
    import mapglue

    folder = pathlib.Path(folder)
    subprocess.run([cli, "synth", "--out", str(folder / "synth"), "--count", "1", "--first-seed", "12",
                    "--width", str(size[0]), "--height", str(size[1])], check=True, capture_output=True)
    aerial = mapglue.load_image(next((folder / "synth" / "aerial").iterdir()))
    themap = mapglue.load_image(next((folder / "synth" / "map").iterdir()))
    ref = folder / "ref.png"
    mapglue.save_image(ref, aerial)
    ref.with_suffix(".pgw").write_text(WORLD_FILE)
    sources = []
    w, h = crop_size
    for k, (x, y) in enumerate(crops):
        sources.append(folder / f"map{k}.png")
        mapglue.save_image(sources[-1], themap[y:y + h, x:x + w].copy())
    return ref, sources
