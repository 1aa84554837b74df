"""The Fig. 5 sheet of `synth eval grasp --sheet`: random samples for one unseen object, drawn
with matplotlib (front and top views, hand close-up, object contact map)."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np

from synth.eval_grasp.evaluation import EvalError, make_scene


def _unit(v) -> np.ndarray:
    v = np.asarray(v, np.float64)
    return v / max(np.linalg.norm(v), 1e-12)


def _rotz(v: np.ndarray, deg: float) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])


def draw_meshes(ax, meshes: list, direction, up=(0.0, 0.0, 1.0), bounds=None) -> None:
    """Orthographic flat-shaded drawing (painter's algorithm) of meshes [(V (n, 3), F (m, 3), rgb (3,) or (m, 3))]
    seen along `direction` (from the eye into the scene). bounds: (2, 3) world box to frame (default: all)."""
    from matplotlib.collections import PolyCollection

    d = _unit(direction)
    r = np.cross(d, up)
    if np.linalg.norm(r) < 1e-6:
        r = np.cross(d, (0.0, 1.0, 0.0))
    r = _unit(r)
    u = np.cross(r, d)
    light = _unit(-d + 0.5 * u - 0.3 * r)
    polys, cols, depth = [], [], []
    for V, F, rgb in meshes:
        V, F = np.asarray(V, np.float64), np.asarray(F, np.int64)
        if len(F) == 0:
            continue
        tri = V[F]  # (m, 3, 3)
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        shade = 0.35 + 0.65 * np.abs(n @ light)
        base = np.broadcast_to(np.asarray(rgb, np.float64), (len(F), 3))
        cols.append(np.clip(base * shade[:, None], 0, 1))
        polys.append(np.stack([tri @ r, tri @ u], -1))
        depth.append(tri.mean(1) @ d)
    if not polys:
        return
    polys, cols, depth = np.concatenate(polys), np.concatenate(cols), np.concatenate(depth)
    order = np.argsort(-depth)  # farthest first
    ax.add_collection(PolyCollection(polys[order], facecolors=cols[order], edgecolors=cols[order], linewidths=0.15))
    if bounds is None:
        lo, hi = polys.reshape(-1, 2).min(0), polys.reshape(-1, 2).max(0)
    else:
        b = np.asarray(bounds, np.float64)
        corners = np.array([[b[i, 0], b[j, 1], b[k, 2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        uv = np.stack([corners @ r, corners @ u], -1)
        lo, hi = uv.min(0), uv.max(0)
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo).max() * 1.05
    ax.set_xlim(c[0] - h, c[0] + h)
    ax.set_ylim(c[1] - h, c[1] + h)
    ax.set_aspect("equal")
    ax.axis("off")


BODY_RGB, SUPPORT_RGB = (0.86, 0.80, 0.74), (0.55, 0.50, 0.45)


def write_sheet(path: Path, res: dict, sheets: dict, objects: dict, object_id: Optional[str]) -> dict:
    """Five random samples (rows) x [front view, top view, hand close-up, object contact map] as the paper's Fig. 5."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch
    from matplotlib import colormaps

    from saga.body.model import BodyParams, default_body
    from saga.body.rotations import rot6d_to_matrix
    from saga.grasp.parts import grasp_parts

    objs = res["objects"]
    if object_id is None:
        pick = next((r for r in objs if r["unseen"]), objs[0])
    else:
        pick = next((r for r in objs if r["object"] == object_id), None)
        if pick is None:
            raise EvalError(f"--sheet-object {object_id!r} was not evaluated (have: {[r['object'] for r in objs]})")
    names = list(pick["methods"])
    method = next((k for k in names if pick["methods"][k]["kind"] == "wholegrasp"), names[0])
    st = res["settings"]
    src = sheets[(pick["object"], method)]
    scene = make_scene(objects[pick["object"]], st["seed"], st["n"], tuple(st["height_range"]), pick["unseen"])
    params = BodyParams.from_numpy(src["params"])
    seed = st["seed"]
    n = params.batch_size
    idx = np.sort(np.random.default_rng(seed).choice(n, size=min(5, n), replace=False))
    bm = default_body("cpu")
    parts = grasp_parts("cpu")
    with torch.no_grad():
        V = bm(params.index(torch.as_tensor(idx)), full=True).vertices.cpu().numpy()
    F = bm.faces.cpu().numpy()
    in_hand = np.zeros(V.shape[1], bool)
    in_hand[parts.rhand.cpu().numpy()] = True
    hand_faces = F[in_hand[F].all(1)]
    OV, OF = scene.world_vertices, np.asarray(scene.obj.faces)
    orgb = np.asarray(scene.obj.color, np.float64) ** (1 / 2.2)  # linear albedo -> display
    sup = scene.placement.support
    sup_mesh = [] if sup is None else [(sup.world_mesh().vertices, sup.world_mesh().faces, SUPPORT_RGB)]
    oc = src["object_contact"]
    if oc is not None:
        contact, contact_label = oc[idx], "predicted object contact"
    else:  # no contact output: show where the optimized body touches (object points within 5 mm)
        pts = scene.gobj.points @ scene.pose[:3, :3].T + scene.pose[:3, 3]
        contact = np.stack([(np.linalg.norm(pts[:, None] - V[k][None, ::2], axis=-1).min(1) < 0.005).astype(float)
                            for k in range(len(idx))])
        contact_label = "measured contact (<= 5 mm)"
    # object-vertex colours from the nearest of the 2048 labelled points
    pts_w = scene.gobj.points @ scene.pose[:3, :3].T + scene.pose[:3, 3]
    nn = np.argmin(((OV[:, None] - pts_w[None]) ** 2).sum(-1), axis=1) if len(OV) * len(pts_w) < 4e7 else \
        np.array([int(np.argmin(((pts_w - v) ** 2).sum(-1))) for v in OV])
    cmap = colormaps["jet"]
    rows = len(idx)
    fig, axes = plt.subplots(rows, 4, figsize=(12, 3 * rows), squeeze=False, layout="constrained")
    ocentre = OV.mean(0)
    for row, k in enumerate(idx):
        v = V[row]
        Rg = rot6d_to_matrix(params.global_orient[k:k + 1].detach())[0].cpu().numpy()
        facing = Rg @ np.array([0.0, -1.0, 0.0])
        facing = _unit([facing[0], facing[1], 0.0])
        scene_meshes = [(v, F, BODY_RGB), (OV, OF, orgb), *sup_mesh]
        front = _unit(_rotz(-facing, 35.0) + np.array([0.0, 0.0, -0.25]))
        draw_meshes(axes[row, 0], scene_meshes, front)
        draw_meshes(axes[row, 1], scene_meshes, (0.0, 0.0, -1.0), up=tuple(facing))
        hc = v[in_hand].mean(0)
        side = _unit(ocentre - hc)
        box = np.stack([v[in_hand].min(0), v[in_hand].max(0)])
        box = np.stack([np.minimum(box[0], ocentre - 0.02), np.maximum(box[1], ocentre + 0.02)])
        draw_meshes(axes[row, 2], [(v, hand_faces, BODY_RGB), (OV, OF, orgb)], _rotz(side, 50.0), bounds=box)
        vc = contact[row][nn]
        fc = cmap(np.clip(vc[OF].mean(1), 0, 1))[:, :3]
        draw_meshes(axes[row, 3], [(OV, OF, fc)], side)
        a = pick["methods"][method]["with"]["per_sample"]
        axes[row, 0].set_title(f"sample {k}: contact {'yes' if a['contact'][k] else 'no'}, "
                               f"depth {a['depth_cm'][k]:.2f} cm", fontsize=8)
        axes[row, 1].set_title("top view", fontsize=8)
        axes[row, 2].set_title("hand close-up", fontsize=8)
        axes[row, 3].set_title(contact_label, fontsize=8)
    fig.suptitle(f"{method} w/ GraspPose-Opt: {len(idx)} random samples for "
                 f"{'unseen ' if pick['unseen'] else ''}object {pick['object']} (one placement, height "
                 f"{scene.placement.height:.2f} m)", fontsize=10)
    from matplotlib.cm import ScalarMappable

    fig.colorbar(ScalarMappable(cmap=cmap), ax=axes[:, 3].tolist(), fraction=0.05, label="contact probability")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return {"file": str(path), "object": pick["object"], "method": method, "samples": [int(i) for i in idx],
            "contact_map": contact_label}
