"""Mitsuba 3 renderer, label passes, image and video writers. Consumes scenes; knows nothing of SAGA.

Entry points: render.sequence.render_sequence(scene, out_dir, ...) (frames/, rgb/, contact/,
annotations.json), render.mitsuba_renderer.Renderer (per-frame rgb() and labels()),
render.video.sequence_videos(seq_dir) / grid_video(...), render.exr.read_frame_exr(path).
"""
