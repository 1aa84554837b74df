"""Import a USD export into Blender (bpy as a Python module) and check what arrives.

Run under the Blender venv, not the project one (needs only bpy + numpy):
    .venv-blender/bin/python tools/blender_check.py --usd scene.usdc --mode skel \
        --expected expected.npz --report report.json

expected.npz holds: frames (n,) int, body (n, V, 3) world vertices at those frames,
object_name (str), object (n, 4, 4) object-to-world, camera_names (C,) str,
camera_c2w (C, n, 4, 4) USD-convention camera-to-world, camera_focal_mm (C,),
camera_shift (C, 2) Blender lens shift (apertureOffset / horizontalAperture).
Exit code 0 when every check passes; the JSON report lists each check and its numbers.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def _world_vertices(bpy, ob) -> np.ndarray:
    dg = bpy.context.evaluated_depsgraph_get()
    ev = ob.evaluated_get(dg)
    me = ev.to_mesh()
    co = np.empty(len(me.vertices) * 3, np.float64)
    me.vertices.foreach_get("co", co)
    ev.to_mesh_clear()
    M = np.array(ev.matrix_world)
    co = co.reshape(-1, 3)
    return co @ M[:3, :3].T + M[:3, 3]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--usd", required=True)
    ap.add_argument("--mode", choices=["skel", "points"], required=True)
    ap.add_argument("--expected", required=True)
    ap.add_argument("--report", required=True)
    ap.add_argument("--tol", type=float, default=1e-3, help="metres")
    a = ap.parse_args(argv)

    import bpy

    exp = np.load(a.expected, allow_pickle=False)
    frames = [int(f) for f in exp["frames"]]
    checks: dict[str, dict] = {}

    def check(key, ok, **info):
        checks[key] = {"ok": bool(ok), **info}

    bpy.ops.wm.read_factory_settings(use_empty=True)
    t0 = time.perf_counter()
    res = bpy.ops.wm.usd_import(filepath=a.usd, import_skeletons=True, set_frame_range=True, import_cameras=True,
                                import_materials=True, read_mesh_colors=True, read_mesh_attributes=True)
    import_s = time.perf_counter() - t0
    check("import", res == {"FINISHED"}, result=sorted(res), seconds=round(import_s, 3))
    scene = bpy.context.scene
    objs = {o.name: o for o in scene.objects}
    check("frame_range", scene.frame_start == 0 and scene.frame_end >= max(frames),
          start=scene.frame_start, end=scene.frame_end, fps=scene.render.fps)

    V = exp["body"].shape[1]
    meshes = [o for o in objs.values() if o.type == "MESH" and len(o.data.vertices) == V]
    body = next((o for o in meshes if o.name.startswith("body")), meshes[0] if meshes else None)
    check("body_mesh", body is not None, name=body.name if body else None, vertices=V)
    if body is None:
        return _finish(a.report, checks)

    mods = [(m.type, getattr(getattr(m, "object", None), "name", None)) for m in body.modifiers]
    if a.mode == "skel":
        arms = [o for o in objs.values() if o.type == "ARMATURE"]
        arm = arms[0] if arms else None
        check("armature", arm is not None, armatures=[o.name for o in arms],
              bones=len(arm.data.bones) if arm else 0)
        skinned = arm is not None and ("ARMATURE", arm.name) in mods
        check("skinned_mesh", skinned and len(body.vertex_groups) > 0, modifiers=mods,
              vertex_groups=len(body.vertex_groups))
        action = arm.animation_data.action if arm and arm.animation_data else None
        nkeys = 0
        if action is not None:
            fcurves = list(action.fcurves) if hasattr(action, "fcurves") and len(action.fcurves) else [
                fc for layer in action.layers for strip in layer.strips
                for bag in strip.channelbags for fc in bag.fcurves]
            nkeys = max((len(fc.keyframe_points) for fc in fcurves), default=0)
        check("animated", action is not None and nkeys >= max(frames) + 1,
              action=action.name if action else None, keyframes=nkeys)
    else:
        check("point_cache", any(t == "MESH_SEQUENCE_CACHE" for t, _ in mods), modifiers=mods)

    errs = []
    for i, f in enumerate(frames):
        scene.frame_set(f)
        got = _world_vertices(bpy, body)
        errs.append(float(np.abs(got - exp["body"][i]).max()) if got.shape == exp["body"][i].shape else float("inf"))
    check("body_vertices", max(errs) < a.tol, frames=frames, max_err_m=errs)
    # the contact heat map reaches the body's shader and the mesh's colour attributes
    heat_nodes = [n.attribute_name for s in body.material_slots if s.material and s.material.use_nodes
                  for n in s.material.node_tree.nodes if n.type == "ATTRIBUTE" and n.outputs["Color"].is_linked]
    check("contact_heat_map", "displayColor" in heat_nodes and "displayColor" in body.data.color_attributes
          and "contact" in body.data.attributes, shader_attributes=heat_nodes,
          attributes=sorted(k for k in body.data.attributes.keys() if not k.startswith(".")))

    oname = str(exp["object_name"])
    obj = objs.get(oname)
    check("object", obj is not None and obj.type == "MESH", name=oname)
    if obj is not None:
        oerr = []
        for i, f in enumerate(frames):
            scene.frame_set(f)
            oerr.append(float(np.abs(np.array(obj.matrix_world) - exp["object"][i]).max()))
        check("object_transform", max(oerr) < 1e-4, max_err=oerr,
              materials=[s.material.name for s in obj.material_slots if s.material],
              has_image=any(n.type == "TEX_IMAGE" and n.image is not None for s in obj.material_slots
                            if s.material and s.material.use_nodes for n in s.material.node_tree.nodes))

    for c, cname in enumerate(exp["camera_names"]):
        cam = objs.get(str(cname))
        ok = cam is not None and cam.type == "CAMERA"
        info = {"name": str(cname)}
        if ok:
            cerr = []
            for i, f in enumerate(frames):
                scene.frame_set(f)
                cerr.append(float(np.abs(np.array(cam.matrix_world) - exp["camera_c2w"][c, i]).max()))
            shift = [cam.data.shift_x, cam.data.shift_y]
            info.update(pose_err=cerr, lens=cam.data.lens, sensor_width=cam.data.sensor_width, shift=shift)
            ok = (max(cerr) < 1e-4 and abs(cam.data.lens - float(exp["camera_focal_mm"][c])) < 1e-3
                  and np.allclose(shift, exp["camera_shift"][c], atol=1e-5))
        check(f"camera:{cname}", ok, **info)
    return _finish(a.report, checks)


def _finish(report: str, checks: dict) -> int:
    ok = all(c["ok"] for c in checks.values())
    with open(report, "w") as fh:
        json.dump({"ok": ok, "checks": checks}, fh, indent=1)
    print(json.dumps({"ok": ok, "failed": [k for k, c in checks.items() if not c["ok"]]}))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
