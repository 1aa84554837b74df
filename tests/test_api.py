"""synth.api: generate_sequence against `synth generate`, Sequence files, the render and USD wrappers,
the PyTorch dataset and its batching, errors, and the examples of docs/api.md (run as written)."""
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from scenes.objects import ObjectError
from scenes.scene import SEGMENT_IDS
from synth.api import (Sequence, TorchGraspDataset, collate, export_usd, generate_sequence, place_object,
                       render_sequence)

REPO = Path(__file__).resolve().parents[1]
FAST = {"preset": "fast", "frames": 16}
W, H = 64, 48


def _env():
    return {**os.environ, "OMP_NUM_THREADS": "1"}


@pytest.fixture(scope="module")
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def cli_seq_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "run"
    r = subprocess.run([sys.executable, "-m", "synth", "generate", "--objects", "builtin:mug", "--count", "1",
                        "--seed", "3", "--preset", "fast", "--frames", "16", "--no-render", "--usd", "none",
                        "--out", str(out), "--log-format", "json"],
                       capture_output=True, text=True, cwd=REPO, env=_env(), timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return out / "sequences" / "seq_00000"


@pytest.fixture(scope="module")
def seq(one_thread):
    return generate_sequence("mug", seed=3, config=FAST)


@pytest.fixture(scope="module")
def rendered(seq, tmp_path_factory):
    run = tmp_path_factory.mktemp("rendered") / "run"
    out = render_sequence(seq, run / "sequences" / "mug", resolution=(W, H), spp=2, frames=[0, 15],
                          contact_view=False)
    return run, out


def _same_arrays(a: dict, b: dict):
    assert sorted(a) == sorted(b)
    for k in a:
        assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
        assert np.array_equal(a[k], b[k]), k


def _meta_without_timings(m: dict) -> dict:
    return {k: v for k, v in m.items() if k != "timings"}


def test_generate_sequence_matches_cli(cli_seq_dir, seq):
    cli = Sequence.load(cli_seq_dir)
    _same_arrays(seq.arrays, cli.arrays)
    assert _meta_without_timings(seq.meta) == _meta_without_timings(cli.meta)
    assert set(seq.meta["timings"]) == set(cli.meta["timings"])
    assert seq.num_frames == 16 and seq.body_vertices.shape == (16, 13718, 3)
    assert seq.meta["object"] == "mug" and seq.object.id == "mug"
    assert seq.params["phenotype"].shape == (16, 6)


def test_save_load_round_trip(seq, tmp_path):
    d = seq.save(tmp_path / "a")
    assert sorted(p.name for p in d.iterdir()) == ["meta.json", "motion.npz"]
    back = Sequence.load(d)
    _same_arrays(seq.arrays, back.arrays)
    assert back.meta == seq.meta == json.loads((d / "meta.json").read_text())
    back.save(tmp_path / "b")
    _same_arrays(Sequence.load(tmp_path / "b").arrays, seq.arrays)
    assert (tmp_path / "b" / "meta.json").read_text() == (d / "meta.json").read_text()
    # the placement rebuilt from the files is the one generated
    p, q = seq.placement, back.placement
    np.testing.assert_array_equal(p.transform, q.transform)
    assert (p.height, p.yaw, p.distance, p.support.kind) == pytest.approx((q.height, q.yaw, q.distance, q.support.kind))
    np.testing.assert_array_equal(p.support.world_mesh().bounds.astype(np.float32),
                                  q.support.world_mesh().bounds.astype(np.float32))


def test_given_placement_reproduces_the_sequence(seq, tmp_path):
    """A loaded sequence's placement, given back, gives the same sequence (nothing redrawn)."""
    loaded = Sequence.load(seq.save(tmp_path / "s"))
    again = generate_sequence("mug", placement=loaded, seed=3, config=FAST)
    _same_arrays(again.arrays, seq.arrays)
    assert _meta_without_timings(again.meta) == _meta_without_timings(seq.meta)


def test_place_object():
    p = place_object("mug", position=(0.3, -0.6, 1.0), yaw_deg=90)
    assert p.transform[:3, 3] == pytest.approx([0.3, -0.6, 1.0])
    assert p.distance == pytest.approx(np.hypot(0.3, 0.6)) and p.height == 1.0
    assert np.degrees(p.bearing) == pytest.approx(np.degrees(np.arctan2(0.3, 0.6)))  # to the left of -y
    assert p.support.top_z < 1.0 and p.support.kind == "pedestal"
    assert place_object("mug", (0, -0.5, 1.0), support=None).support is None


def test_torch_dataset_items(rendered):
    run, out = rendered
    ds = TorchGraspDataset(run)
    assert len(ds) == 4  # 2 cameras x 2 frames
    assert ds.items == [("mug", "first", 0), ("mug", "first", 15), ("mug", "third", 0), ("mug", "third", 15)]
    item = ds[3]
    expect = {"rgb": ((3, H, W), torch.float32), "depth": ((H, W), torch.float32),
              "normal": ((3, H, W), torch.float32), "segmentation": ((H, W), torch.int64),
              "contact_object": ((H, W), torch.float32), "contact_body": ((H, W), torch.float32),
              "K": ((3, 3), torch.float32), "world_to_cam": ((4, 4), torch.float32),
              "object_pose": ((4, 4), torch.float32), "keypoints_2d": ((247, 2), torch.float32),
              "keypoints_3d": ((247, 3), torch.float32), "visibility": ((247,), torch.bool)}
    for k, (shape, dtype) in expect.items():
        assert tuple(item[k].shape) == shape and item[k].dtype == dtype, (k, item[k].shape, item[k].dtype)
    assert (item["sequence"], item["camera"], item["frame"]) == ("mug", "third", 15)
    assert len(item["keypoint_names"]) == 247 and item["keypoint_names"][0] == "joints/root"
    assert 0.0 <= float(item["rgb"].min()) and float(item["rgb"].max()) <= 1.0
    assert set(item["segmentation"].unique().tolist()) <= set(SEGMENT_IDS.values())
    assert (item["segmentation"] == SEGMENT_IDS["body"]).any()
    ann = json.loads((out / "annotations.json").read_text())
    np.testing.assert_allclose(item["K"].numpy(), ann["cameras"]["third"]["K"], rtol=1e-6)
    np.testing.assert_allclose(item["world_to_cam"].numpy(), ann["cameras"]["third"]["world_to_cam"][1], atol=1e-6)
    # the object pose is the sequence's, the 3D keypoints its joints then markers at that frame
    np.testing.assert_allclose(item["object_pose"].numpy(), Sequence.load(out).object_pose, atol=1e-6)
    np.testing.assert_allclose(item["keypoints_3d"][:104].numpy(), Sequence.load(out).joints[15], atol=1e-4)
    uv = item["keypoints_2d"][item["visibility"]]
    assert len(uv) and ((uv >= 0) & (uv < torch.tensor([W, H]))).all()


def test_dataloader_batches(rendered):
    run, _ = rendered
    ds = TorchGraspDataset(run)
    batches = list(torch.utils.data.DataLoader(ds, batch_size=3, collate_fn=collate))
    assert [len(b["sequence"]) for b in batches] == [3, 1]
    b = batches[0]
    assert b["rgb"].shape == (3, 3, H, W) and b["depth"].shape == (3, H, W)
    assert b["segmentation"].shape == (3, H, W) and b["segmentation"].dtype == torch.int64
    assert b["contact_body"].shape == b["contact_object"].shape == (3, H, W)
    assert b["K"].shape == (3, 3, 3) and b["world_to_cam"].shape == b["object_pose"].shape == (3, 4, 4)
    assert b["frame"].tolist() == [0, 15, 0] and b["frame"].dtype == torch.int64
    assert isinstance(b["keypoints_2d"], list) and len(b["keypoints_2d"]) == 3
    assert b["keypoints_2d"][0].shape == (247, 2) and b["visibility"][2].shape == (247,)
    assert b["camera"] == ["first", "first", "third"]


def test_collate_names_the_field_it_cannot_stack():
    a = {"rgb": torch.zeros(3, 4, 4), "keypoints_2d": torch.zeros(2, 2), "frame": 0}
    b = {"rgb": torch.zeros(3, 8, 8), "keypoints_2d": torch.zeros(5, 2), "frame": 1}
    with pytest.raises(ValueError, match="'rgb'"):
        collate([a, b])
    out = collate([a, dict(a)])
    assert out["rgb"].shape == (2, 3, 4, 4) and [k.shape[0] for k in out["keypoints_2d"]] == [2, 2]


def test_render_from_folder_and_export_usd(rendered, tmp_path):
    from pxr import Usd

    run, out = rendered
    assert sorted(p.name for p in (out / "rgb" / "third").iterdir()) == ["0000.png", "0015.png"]
    assert (out / "frames" / "first" / "0015.exr").is_file()
    # a sequence folder renders into itself (only the cameras asked for)
    render_sequence(out, cameras=["third"], resolution="32x24", spp=1, frames=[5], contact_view=False)
    assert (out / "rgb" / "third" / "0005.png").is_file() and not (out / "rgb" / "first" / "0005.png").exists()
    usd = export_usd(out, tmp_path / "scene.usdc")
    st = Usd.Stage.Open(str(usd))
    assert st.GetEndTimeCode() == 15
    assert any(p.GetTypeName() == "SkelRoot" for p in st.Traverse())
    assert export_usd(out) == out / "scene.usdc"  # default: the sequence folder


def test_errors_name_the_path_and_reason(seq, tmp_path):
    missing = tmp_path / "no" / "mesh.obj"
    with pytest.raises(ObjectError) as e:
        generate_sequence(missing, config=FAST)
    assert str(missing) in str(e.value) and "no such mesh file" in str(e.value)
    (tmp_path / "notes.txt").write_text("not a mesh")
    with pytest.raises(ObjectError, match=re.escape(f"{tmp_path / 'notes.txt'}: not a mesh file")):
        generate_sequence(tmp_path / "notes.txt", config=FAST)
    # a run folder whose sequences were never rendered
    seq.save(tmp_path / "run" / "sequences" / "seq_00000")
    with pytest.raises(FileNotFoundError) as e:
        TorchGraspDataset(tmp_path / "run")
    assert str(tmp_path / "run") in str(e.value) and "no annotations.json" in str(e.value)
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="empty: no rendered sequences"):
        TorchGraspDataset(tmp_path / "empty")
    # no motion.npz
    with pytest.raises(FileNotFoundError, match=re.escape(str(tmp_path / "empty" / "motion.npz"))):
        render_sequence(tmp_path / "empty")
    with pytest.raises(ValueError, match="out_dir"):
        render_sequence(Sequence(seq.arrays, seq.meta))  # in memory, never saved
    with pytest.raises(ValueError, match="preset 'best': expected one of default, fast"):
        generate_sequence("mug", config={"preset": "best"})
    with pytest.raises(ValueError, match="config: key 'quality' is now preset"):
        generate_sequence("mug", config={"quality": "fast"})
    with pytest.raises(ValueError, match=r"config: unknown key 'render\.sp' \(\[render\] has enabled"):
        generate_sequence("mug", config={"render": {"sp": 2}})
    with pytest.raises(ValueError, match="config: frames 1: must be >= 2"):
        generate_sequence("mug", config={"frames": 1})


def test_cli_help_does_not_load_the_api():
    code = ("import sys, synth, synth.cli; synth.cli.build_parser(); "
            "assert 'synth.api' not in sys.modules and 'torch' not in sys.modules, 'eager import'; "
            "from synth import generate_sequence, TorchGraspDataset; print(generate_sequence.__module__)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, env=_env(), timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "synth.api"


def _doc_examples() -> str:
    text = (REPO / "docs" / "api.md").read_text()
    blocks = re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)
    assert len(blocks) >= 6, "docs/api.md lost its examples"
    return "\n\n".join(blocks)


def test_docs_examples_run(tmp_path):
    """Every ```python block of docs/api.md, in order, as one script in an empty folder."""
    script = tmp_path / "examples.py"
    script.write_text(_doc_examples())
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, cwd=tmp_path, env=_env(),
                       timeout=600)
    assert r.returncode == 0, f"docs/api.md examples failed:\n{r.stdout[-3000:]}\n{r.stderr[-5000:]}"
    assert "Sequence('seq_00000', object='mug', frames=16" in r.stdout
    assert "['0000.png', '0015.png']" in r.stdout
    assert "no such mesh file" in r.stdout and "no annotations.json" in r.stdout
