"""Videos from rendered frames and the `synth render` / `synth video` commands."""
import json

import numpy as np
import pytest

from render.video import count_frames, grid_video, side_by_side, tile, write_video
from synth.cli import main
from tests.toy_scene import toy_scene

W, H = 64, 48
T = 3


def test_write_video_frame_count(tmp_path):
    frames = [np.full((H + 1, W + 1, 3), i * 40, np.uint8) for i in range(5)]  # odd sizes get padded
    assert write_video(frames, tmp_path / "a.mp4", fps=30) == 5
    assert count_frames(tmp_path / "a.mp4") == 5
    assert side_by_side(frames[0], frames[1]).shape == (H + 1, 2 * (W + 1) + 4, 3)
    assert tile(frames[:3], cols=2).shape == (2 * (H + 1) + 4, 2 * (W + 1) + 4, 3)


@pytest.fixture(scope="module")
def rendered_run(tmp_path_factory):
    """A run directory with two sequences of one group, rendered through `synth render` with a stand-in
    synth.sequence_io.load_scene (the real one builds scenes from motion.npz)."""
    out = tmp_path_factory.mktemp("run")
    for sid in ("s0", "s1"):
        d = out / "sequences" / sid
        d.mkdir(parents=True)
        (d / "motion.npz").write_bytes(b"placeholder")  # only its presence is checked here
        (d / "meta.json").write_text(json.dumps({"group": "ball/placement0"}))
    import synth.sequence_io

    mp = pytest.MonkeyPatch()
    mp.setattr(synth.sequence_io, "load_scene", lambda seq_dir, **kw: toy_scene(num_frames=T, width=W, height=H))
    try:
        rc = main(["render", str(out), "--resolution", f"{W}x{H}", "--spp", "2", "--no-contact-view"])
    finally:
        mp.undo()
    assert rc == 0
    return out


def test_render_cli_and_sequence_videos(rendered_run):
    seq = rendered_run / "sequences" / "s0"
    assert len(list((seq / "frames" / "first").glob("*.exr"))) == T
    for name in ("first", "third", "user_study"):
        assert count_frames(seq / "videos" / f"{name}.mp4") == T
    import av

    with av.open(str(seq / "videos" / "user_study.mp4")) as c:
        s = c.streams.video[0]
        assert s.codec_context.name == "h264"
        assert (s.width, s.height) == (2 * W + 4, H)  # first | gap | third


def test_video_cli_grid(rendered_run):
    assert main(["video", str(rendered_run), "--grid"]) == 0
    grid = rendered_run / "videos" / "grid_ball_placement0.mp4"
    assert count_frames(grid) == T
    import av

    with av.open(str(grid)) as c:
        assert c.streams.video[0].width == 2 * W + 4


def test_grid_video_pads_shorter_sequences(rendered_run, tmp_path):
    import shutil

    short = tmp_path / "short"
    shutil.copytree(rendered_run / "sequences" / "s1", short)
    (short / "rgb" / "third" / "0002.png").unlink()
    n = grid_video([rendered_run / "sequences" / "s0", short], tmp_path / "g.mp4", labels=["a", "b"])
    assert n == T and count_frames(tmp_path / "g.mp4") == T


def test_render_cli_errors(tmp_path, capsys):
    assert main(["render", str(tmp_path), "--resolution", "64x48"]) == 2
    assert "motion.npz" in capsys.readouterr().err
    (tmp_path / "motion.npz").write_bytes(b"x")
    assert main(["render", str(tmp_path), "--resolution", "64by48"]) == 2
    assert "WxH" in capsys.readouterr().err
    assert main(["video", str(tmp_path)]) == 2
