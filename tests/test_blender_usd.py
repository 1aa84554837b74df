"""Integration: Blender 4.5 (bpy as a Python module, own venv) imports our USD exports.

Skipped unless the Blender venv exists (it is ~1 GB, not part of the default install):
    python3.11 -m venv .venv-blender && .venv-blender/bin/pip install bpy==4.5.17
The check itself is tools/blender_check.py, run under that venv.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
BLENDER_PY = Path(os.environ.get("SAGA_BLENDER_PYTHON", ROOT / ".venv-blender" / "bin" / "python"))
FRAMES = (0, 30, 60)

pytestmark = pytest.mark.skipif(not BLENDER_PY.exists(), reason=f"no Blender venv at {BLENDER_PY}")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    sys.path.insert(0, str(Path(__file__).parent))
    from test_usd import anny_scene, write_texture

    from scenes.usd_export import export_usd

    d = tmp_path_factory.mktemp("blender")
    scene = anny_scene(T=61, texture=write_texture(d / "mug.png"))
    body, obj = scene.mesh("body"), scene.mesh("mug 01")
    c2w_usd = np.stack([c.cam_to_world[list(FRAMES)] @ np.diag([1.0, -1, -1, 1]) for c in scene.cameras])
    from scenes.usd_export import usd_camera_intrinsics
    intr = [usd_camera_intrinsics(c.K, c.width, c.height) for c in scene.cameras]
    np.savez(d / "expected.npz", frames=np.array(FRAMES), body=body.vertices[list(FRAMES)],
             object_name="mug_01", object=obj.transforms[list(FRAMES)],
             camera_names=np.array([c.name for c in scene.cameras]), camera_c2w=c2w_usd,
             camera_focal_mm=np.array([100 * i["focalLength"] for i in intr]),
             camera_shift=np.array([[i["horizontalApertureOffset"] / i["horizontalAperture"],
                                     i["verticalApertureOffset"] / i["horizontalAperture"]] for i in intr]))
    return d, {m: export_usd(scene, d / f"anny_{m}.usdc", mode=m) for m in ("skel", "points")}


@pytest.mark.parametrize("mode", ["skel", "points"])
def test_blender_imports(exported, mode):
    d, files = exported
    report = d / f"report_{mode}.json"
    proc = subprocess.run([str(BLENDER_PY), str(ROOT / "tools" / "blender_check.py"), "--usd", str(files[mode]),
                           "--mode", mode, "--expected", str(d / "expected.npz"), "--report", str(report)],
                          capture_output=True, text=True, timeout=600)
    assert report.exists(), f"blender_check wrote no report:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    rep = json.loads(report.read_text())
    failed = {k: c for k, c in rep["checks"].items() if not c["ok"]}
    assert not failed, json.dumps(failed, indent=1)
    assert proc.returncode == 0
    if mode == "skel":
        assert {"armature", "skinned_mesh", "animated"} <= set(rep["checks"])
    assert max(rep["checks"]["body_vertices"]["max_err_m"]) < 1e-3
    print(json.dumps(rep["checks"]["body_vertices"]), json.dumps(rep["checks"]["import"]))
