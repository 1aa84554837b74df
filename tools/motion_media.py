"""Pictures of generated motions to judge by eye: a contact sheet and a video beside real motion.

    python -m tools.motion_media runs/nat_ycb runs/nat_builtin --out docs/media

- motion_sheet_third.png / motion_sheet_first.png: N sequences (rows), every 5th frame (columns),
  third-person and egocentric (head-mounted) camera, the studio look;
- approach_vs_real.mp4 (+ a still of every 10th frame): a generated approach beside a real mocap
  window retargeted onto Anny (the validation split's clips that `synth eval --mocap-reference` uses),
  both from the same third-person camera rig. The real window gets a tennis ball where its right hand
  ends, so the two scenes are built the same way.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np


def _render(seq_dir: Path, out: Path, frames, size, spp: int) -> Path:
    from synth.api import render_sequence

    if out.exists():
        shutil.rmtree(out)
    return render_sequence(seq_dir, out, cameras=("first", "third"), resolution=size, spp=spp, frames=list(frames),
                           contact_view=False, appearance="studio")


def _frame(seq_out: Path, camera: str, t: int) -> np.ndarray:
    from render.video import read_png

    return read_png(seq_out / "rgb" / camera / f"{t:04d}.png")


def real_sequence(template: Path, reference: Path, out: Path, clip_key: str = "03_03") -> Path:
    """A sequence folder holding one real reference window on Anny, written from a generated
    sequence's files (faces, skinning, vertex sets) with the body and object arrays replaced."""
    import torch

    from saga.body.model import BodyParams, default_body
    from saga.data.dataset import MocapWindows
    from synth.naturalness_eval import reference_dataset
    from synth.sequence_io import Sequence

    ds = MocapWindows(reference_dataset(reference), split="val")
    idx = [i for i in range(len(ds)) if clip_key in ds.clip_id(i) and not int(ds.data["padded"][i])]
    if not idx:
        raise SystemExit(f"{reference}: no unpadded validation window of a {clip_key} clip")
    i = idx[len(idx) // 2]
    D = ds.data
    T = D["transl"].shape[1]
    f = lambda k, *s: torch.as_tensor(np.asarray(D[k][i], np.float32).reshape(T, *s))  # noqa: E731
    p = BodyParams(transl=f("transl", 3), global_orient=f("global_orient", 6),
                   body_pose=f("body_pose", len(D["body_pose"][0][0]), 3), left_hand=f("left_hand", 19, 3),
                   right_hand=f("right_hand", 19, 3), eyes=torch.zeros(T, 2, 3),
                   phenotype=torch.as_tensor(np.repeat(np.asarray(D["phenotype"][i], np.float32)[None], T, 0)))
    bm = default_body()
    with torch.no_grad():
        o = bm(p, full=True)
    seq = Sequence.load(template)
    a = dict(seq.arrays)
    v = o.vertices.cpu().numpy().astype(np.float32)
    a.update(body_vertices=v, joints=o.joints.cpu().numpy(), bone_poses=o.bone_poses.cpu().numpy(),
             body_contact=np.zeros(v.shape[:2], np.float16), markers=o.vertices[:, :0].cpu().numpy())
    a.pop("support_vertices", None)
    a.pop("support_faces", None)
    for k, val in p.numpy().items():
        a[f"param_{k}"] = val
    hand = v[-1, np.asarray(a["right_hand_ids"])].mean(0)
    pose = np.eye(4, dtype=np.float32)
    pose[:3, 3] = hand + np.array([0, 0, -0.05], np.float32)
    from scenes.procedural import make_builtin

    ball = make_builtin("tennis_ball")
    a["object_vertices"] = (np.asarray(ball.vertices, np.float32) + pose[:3, 3]).astype(np.float32)
    a["object_faces"] = np.asarray(ball.faces)
    a["object_vertex_contact"] = np.zeros(len(ball.vertices), np.float32)
    a["object_pose"] = pose
    meta = dict(seq.meta)
    meta.update(id=f"real_{ds.clip_id(i).split('/')[-1]}", object="tennis_ball", object_source="builtin:tennis_ball",
                real_clip=ds.clip_id(i), marker_names=[])
    meta["placement"] = dict(meta.get("placement", {}), support=None)
    for k in [k for k in a if k.startswith("object_") and k not in ("object_vertices", "object_faces", "object_pose",
                                                                      "object_vertex_contact")]:
        a.pop(k)
    return Sequence(a, meta).save(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, default=Path("docs/media"))
    ap.add_argument("--n", type=int, default=8, help="sequences on the sheet (spread over the runs)")
    ap.add_argument("--size", default="160x120")
    ap.add_argument("--spp", type=int, default=8)
    ap.add_argument("--work", type=Path, default=Path("runs/media_work"))
    ap.add_argument("--reference", type=Path, default=Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "motion")
    a = ap.parse_args(argv)
    from render.video import label, tile, write_video, side_by_side

    W, H = (int(x) for x in a.size.split("x"))
    per_run = -(-a.n // len(a.runs))
    seqs = []
    for run in a.runs:
        ds = sorted(d for d in (run / "sequences").iterdir() if (d / "motion.npz").is_file())
        seqs += [ds[int(k)] for k in np.linspace(0, len(ds) - 1, min(per_run, len(ds))).round().astype(int)]
    seqs = seqs[: a.n]
    frames = list(range(0, 61, 5))
    a.out.mkdir(parents=True, exist_ok=True)
    rows = {"third": [], "first": []}
    for d in seqs:
        o = _render(d, a.work / f"{d.parent.parent.name}_{d.name}", frames, (W, H), a.spp)
        obj = json.loads((d / "meta.json").read_text())["object"]
        for cam in rows:
            ims = [_frame(o, cam, t) for t in frames]
            ims[0] = label(ims[0], f"{obj[:16]}")
            rows[cam].append(ims)
        print(f"rendered {d}", flush=True)
    for cam, r in rows.items():
        sheet = tile([im for row in r for im in row], cols=len(frames), gap=2)
        from PIL import Image

        Image.fromarray(sheet).save(a.out / f"motion_sheet_{cam}.png", optimize=True)
        print(f"wrote {a.out / f'motion_sheet_{cam}.png'} ({len(r)} sequences x {len(frames)} frames)")
    # generated beside real
    gen = seqs[0]
    real = real_sequence(gen, a.reference, a.work / "real_window")
    all_f = list(range(61))
    go = _render(gen, a.work / "video_generated", all_f, (2 * W, 2 * H), a.spp)
    ro = _render(real, a.work / "video_real", all_f, (2 * W, 2 * H), a.spp)
    clip = json.loads((real / "meta.json").read_text())["real_clip"]
    vid = [side_by_side(label(_frame(go, "third", t), f"generated {t:02d}"), label(_frame(ro, "third", t), f"real {clip.split('/')[-1][:22]}"))
           for t in all_f]
    write_video(vid, a.out / "approach_vs_real.mp4", fps=30.0)
    from PIL import Image

    Image.fromarray(tile([vid[t] for t in range(0, 61, 10)], cols=2, gap=2)).save(a.out / "approach_vs_real.png", optimize=True)
    print(f"wrote {a.out / 'approach_vs_real.mp4'} and .png ({gen.name} beside {clip})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
