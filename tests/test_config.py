"""The configuration tree of `synth generate`: presets, TOML in and out, key checks, the defaults."""
import argparse
import dataclasses

import pytest

from saga.grasp.optimize import GraspOptConfig
from saga.grasp.synthesize import SynthConfig
from saga.motion_opt import MotionOptConfig
from saga.pipeline import PipelineConfig
from synth.config import GenerateConfig, RenderConfig, preset
from synth.config_io import (ConfigError, apply, config_diff, from_dict, load_toml, result_dict, to_dict,
                             to_toml)


def _cli(*argv):
    from synth.commands import generate

    p = argparse.ArgumentParser()
    generate.add_arguments(p)
    return generate.config_from_args(p.parse_args(list(argv)))


def test_defaults_are_the_former_constants():
    """The tree's defaults are the values that were hard-coded before it: the same runs come out."""
    d = preset()
    assert d.preset == "default" and d.placement_attempts == 3
    pl = d.placement
    assert (pl.height_range, pl.distance_range, pl.max_bearing_deg) == ((0.5, 1.7), (0.3, 1.1), 60.0)
    assert (pl.support, pl.support_gap, pl.body_radius, pl.clear_margin, pl.max_draws) == \
        ("furniture", 0.002, 0.25, 0.02, 50)
    assert d.pipeline == PipelineConfig()
    assert (d.pipeline.infill_seed_stride, d.pipeline.retry_seed_stride) == (7919, 104729)
    assert d.pipeline.grasp_opt == GraspOptConfig() and d.pipeline.grasp_synth == SynthConfig()
    assert d.pipeline.motion_opt == MotionOptConfig()
    c = d.cameras
    assert (c.names, c.first_person_preset, c.first_person_pitch_deg, c.third_person_seed_offset) == \
        (["first", "third"], "aria", 25.0, 7)
    assert (d.appearance.style, d.appearance.ground_size_m) == ("varied", 400.0)
    assert d.render == RenderConfig(enabled=True, resolution=(640, 480), spp=2, denoise=True)


def test_fast_preset_is_the_former_fast_quality():
    f = preset("fast").pipeline
    assert f.motion_opt == MotionOptConfig.fast()
    assert f.grasp_opt == GraspOptConfig(steps=(60, 80, 100)) and f.grasp_synth == SynthConfig(ik_steps=50,
                                                                                                 close_steps=40)
    assert f.grasp_candidates == 1 and f.require_accepted_grasp is False
    # only the pipeline differs from the default tree
    diff = config_diff(to_dict(preset()), to_dict(preset("fast")))
    assert diff and all(k.startswith(("preset:", "pipeline.")) for k in diff), diff


def test_preset_selection_order(tmp_path):
    toml = tmp_path / "c.toml"
    toml.write_text('preset = "fast"\n[pipeline.motion_opt]\nsteps2 = 44\n')
    cfg = _cli("--config", str(toml))
    assert cfg.preset == "fast" and cfg.pipeline.motion_opt.steps2 == 44 and cfg.pipeline.motion_opt.steps1 == 20
    # --preset replaces the file's preset; the file's keys still apply over it
    cfg = _cli("--config", str(toml), "--preset", "default")
    assert cfg.preset == "default" and cfg.pipeline.motion_opt.steps2 == 44
    assert cfg.pipeline.motion_opt.steps1 == MotionOptConfig().steps1 and cfg.pipeline.grasp_candidates == 6
    # flags win over the file
    toml.write_text('seed = 4\n[render]\nspp = 8\nresolution = [320, 240]\n')
    cfg = _cli("--config", str(toml), "--spp", "16", "--no-render")
    assert (cfg.seed, cfg.render.spp, cfg.render.resolution, cfg.render.enabled) == (4, 16, (320, 240), False)
    with pytest.raises(ValueError, match="preset 'best': expected one of default, fast"):
        from_dict({"preset": "best"})


def test_toml_round_trip(tmp_path):
    cfg = from_dict({"preset": "fast", "seed": 3, "shard": "1/4", "placement": {"support": "none",
                                                                               "height_range": [0.8, 1.2]},
                     "pipeline": {"grasp_opt": {"patience": 40}, "motion_opt": {"w_skate": 123.5}},
                     "cameras": {"names": ["third"]}, "render": {"resolution": [160, 120]}})
    assert cfg.placement.support == "none" and cfg.placement.height_range == (0.8, 1.2)
    path = tmp_path / "run.toml"
    path.write_text(to_toml(cfg))
    back = load_toml(path)
    assert back == cfg
    assert to_dict(back) == to_dict(cfg)
    # and the defaults of both presets (keys without a value become comments)
    for name in ("default", "fast"):
        path.write_text(to_toml(preset(name)))
        assert load_toml(path) == preset(name)
    # a [generate] table holds the same
    path.write_text("[generate]\n" + 'seed = 2\n[generate.render]\nspp = 4\n')
    assert (load_toml(path).seed, load_toml(path).render.spp) == (2, 4)


def test_print_config_reads_back(tmp_path, capsys):
    from synth.commands import generate

    p = argparse.ArgumentParser()
    generate.add_arguments(p)
    args = p.parse_args(["--preset", "fast", "--spp", "4", "--cameras", "first", "--print-config"])
    assert generate.run(args) == 0
    path = tmp_path / "printed.toml"
    path.write_text(capsys.readouterr().out)
    assert load_toml(path) == _cli("--preset", "fast", "--spp", "4", "--cameras", "first")


@pytest.mark.parametrize("text,message", [
    ("nonsense = 1\n", "unknown key 'nonsense' (the top level has preset, objects"),
    ("[render]\nsp = 3\n", "unknown key 'render.sp' ([render] has enabled, resolution, spp, denoise)"),
    ("[pipeline.motion_opt]\nstep2 = 3\n", "unknown key 'pipeline.motion_opt.step2' ([pipeline.motion_opt] has"),
    ('[render]\nspp = "3"\n', "render.spp = '3': expected an integer"),
    ("[render]\nresolution = [320]\n", "render.resolution = [320]: expected a list of 2 values"),
    ("[render]\nspp = 0\n", "render spp 0: must be >= 1"),
    ("render = false\n", "key 'render' is now [render] enabled"),
    ('quality = "fast"\n', "key 'quality' is now preset"),
    ("spp = 4\n", "key 'spp' is now [render] spp"),
    ("[pipeline]\nframes = 30\n", "key 'pipeline.frames' is set by the run (the top-level frames)"),
    ('[pipeline.grasp_synth]\ndevice = "cuda"\n', "key 'pipeline.grasp_synth.device' is set by the run"),
    ('[placement]\nsupport = "box"\n', "placement support 'box': expected 'furniture', 'table', 'pedestal' or none"),
    ('[cameras]\nnames = ["side"]\n', "cameras names ['side']: expected some of first, third"),
    ('grasp_source = "magic"\n', "grasp_source 'magic': expected one of auto, vae, bootstrap"),
    ("count = 1\n[render\n", "not valid TOML"),
])
def test_bad_keys_name_the_file_and_key(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_toml(path)
    assert str(e.value).startswith(f"config file {path}: ") and message in str(e.value), str(e.value)
    with pytest.raises(SystemExit) as e:
        _cli("--config", str(path))
    assert message in str(e.value)


def test_the_former_quality_flag_names_its_replacement():
    with pytest.raises(SystemExit, match="--quality is now --preset"):
        _cli("--quality", "fast")


def test_missing_file():
    with pytest.raises(SystemExit, match="config file /no/such.toml: not found"):
        _cli("--config", "/no/such.toml")


def test_result_keys_and_diff():
    a = preset()
    b = apply(a, {"workers": 7, "count": 9, "out": "elsewhere", "render": {"denoise": False}}, "test")
    assert "workers" not in result_dict(a) and "count" not in result_dict(a) and "render" in result_dict(a)
    assert config_diff(result_dict(a), result_dict(b)) == ["render.denoise: True -> False"]
    # the keys the run sets per group are not in the tree
    assert "frames" not in to_dict(a)["pipeline"] and "device" not in to_dict(a)["pipeline"]["grasp_synth"]


def test_pipeline_config_of_a_run():
    from synth.job import pipeline_config

    cfg = from_dict({"preset": "fast", "frames": 12, "fps": 24.0, "pipeline": {"motion_candidates": 3}})
    pc = pipeline_config(cfg, "walking", {"grasp": "bootstrap", "motion": "linear"})
    assert (pc.frames, pc.fps, pc.start_pose, pc.grasp_source, pc.motion_source) == \
        (12, 24.0, "walking", "bootstrap", "linear")
    assert pc.motion_candidates == 3 and pc.grasp_temperature == 1.0
    assert dataclasses.replace(pc, frames=61, fps=30.0, start_pose="relaxed", grasp_source="vae",
                               motion_source="vae", motion_candidates=8) == PipelineConfig.fast()


def test_direct_construction_is_checked():
    with pytest.raises(ValueError, match="frames 1: must be >= 2"):
        GenerateConfig(frames=1)
    with pytest.raises(ValueError, match="--shard '3/2'"):
        dataclasses.replace(preset(), shard="3/2")
