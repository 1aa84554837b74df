"""Scene-side costs per sequence: object loading, placement sampling, cameras, build_scene.

    .venv/bin/python benchmarks/bench_scenes.py
"""
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine_info  # noqa: E402

from scenes.build import build_scene  # noqa: E402
from scenes.cameras import first_person_camera, third_person_camera  # noqa: E402
from scenes.objects import load_objects  # noqa: E402
from scenes.placement import sample_placement  # noqa: E402

YCB = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "objects" / "ycb"


def timed(fn, repeat=1):
    t = time.perf_counter()
    for _ in range(repeat):
        out = fn()
    return (time.perf_counter() - t) / repeat, out


def main():
    print(machine_info())
    dt, (objs, _) = timed(lambda: load_objects("builtin"), 3)
    print(f"load_objects('builtin'): {len(objs)} objects in {dt * 1e3:.0f} ms ({dt / len(objs) * 1e3:.1f} ms/object)")
    if YCB.is_dir():
        dt, (ycb, _) = timed(lambda: load_objects(YCB))
        print(f"load_objects(shared ycb): {len(ycb)} objects (~8k vertices each) in {dt:.2f} s ({dt / len(ycb) * 1e3:.0f} ms/object)")
    mug = next(o for o in objs if o.id == "mug")
    rng = np.random.default_rng(0)
    n = 2000
    dt, _ = timed(lambda: [sample_placement(rng, mug, support=None) for _ in range(n)])
    print(f"sample_placement (no support): {dt / n * 1e6:.0f} us/draw")
    dt, pl = timed(lambda: [sample_placement(rng, mug) for _ in range(200)])
    print(f"sample_placement (pedestal): {dt / 200 * 1e6:.0f} us/draw")
    pl = pl[0]
    T, V = 61, 13718  # SAGA: 61 frames; Anny: 13718 vertices
    body = rng.normal(size=(T, V, 3)).astype(np.float32) * 0.3 + [0, 0, 0.9]
    faces = rng.integers(0, V, size=(27420, 3)).astype(np.int32)
    dt, cam = timed(lambda: third_person_camera(rng, body[:, ::10], 640, 480, orbit=True), 10)
    print(f"third_person_camera (T={T}, {V // 10} target points/frame): {dt * 1e3:.1f} ms")
    head = body[:, 0]
    dt, fp = timed(lambda: first_person_camera(head, np.tile([0, -1.0, 0], (T, 1)), np.tile([0, 0, 1.0], (T, 1))), 10)
    print(f"first_person_camera (T={T}): {dt * 1e3:.2f} ms")
    lab = rng.random(2048).astype(np.float32)
    dt, _ = timed(lambda: build_scene(body, faces, mug, pl.transform, pl.support, 30.0, cameras=[cam, fp],
                                      body_labels={"contact": rng.random((T, V)).astype(np.float32)},
                                      object_labels={"contact": lab}), 5)
    print(f"build_scene (T={T}, V={V}, object labels on 2048 points): {dt * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
