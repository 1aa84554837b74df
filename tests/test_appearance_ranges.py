"""[appearance.ranges] (synth.config.AppearanceRanges -> scenes.appearance.sample_appearance): the
default tree draws the looks the module constants drew, and a changed range or weight changes the
drawn value accordingly, through the TOML tree and a run's config.json."""
import hashlib
import json

import pytest

from scenes.appearance import DEFAULT_RANGES, look_for, recorded_settings, sample_appearance
from synth.config import AppearanceRanges
from synth.config_io import ConfigError, config_json, from_dict
from tests.test_distractors import LOOKS_BEFORE

SEEDS = range(40)


def _digest(look: dict) -> str:
    return hashlib.sha1(json.dumps(look, sort_keys=True).encode()).hexdigest()


def _looks(**ranges):
    return [sample_appearance("varied", s, distractors=(0, 0), ranges=ranges or None) for s in SEEDS]


def test_default_tree_draws_todays_looks():
    for seed, digest in LOOKS_BEFORE.items():
        assert _digest(sample_appearance("varied", seed, distractors=(0, 0), ranges=AppearanceRanges())) == digest
        assert _digest(sample_appearance("varied", seed, distractors=(0, 0))) == digest
    cfg = from_dict({"appearance": {"distractors": [0, 0]}})
    assert json.loads(json.dumps(cfg.appearance.look_settings()["ranges"])) == \
        {k: list(v) for k, v in DEFAULT_RANGES.items()}
    meta = {"sample_seed": 123, "index": 4}
    assert look_for(meta, "varied", **cfg.appearance.look_settings()) == look_for(meta, "varied", distractors=(0, 0))


def test_a_shifted_range_shifts_the_drawn_value_and_nothing_else():
    base, up = _looks(), _looks(room_height_m=(3.5, 4.4), turbidity=(3.0, 7.0))
    rooms = 0
    for a, b in zip(base, up):
        if "room" in a:
            rooms += 1
            assert b["room"]["size_m"][2] == pytest.approx(a["room"]["size_m"][2] + 1.0, abs=1e-9)
            assert b["room"]["size_m"][:2] == a["room"]["size_m"][:2]
        if "sun" in a["lighting"]:
            assert b["lighting"]["sun"]["turbidity"] == pytest.approx(a["lighting"]["sun"]["turbidity"] + 1.0, abs=0.011)
        assert b["body"] == a["body"] and b["object"] == a["object"] and b["furniture"] == a["furniture"]
    assert rooms > 10


def test_fixed_ranges_and_weights_are_drawn():
    looks = _looks(skin_tone=(4.0, 4.0), room_size_m=(5.0, 5.0), camera_fov_x_deg=(50.0, 50.0),
                   lighting_weights=(0.0, 1.0, 0.0), floor_weights=(0.0, 0.0, 1.0, 0.0),
                   furniture_top_weights=(0.0, 0.0, 0.0, 1.0), object_material_weights=(0.0, 0.0, 0.0, 1.0),
                   window_sun_elevation_deg=(30.0, 30.0))
    for look in looks:
        assert look["body"]["skin_tone_mst"] == 5.0
        assert look["lighting"]["kind"] == "window" and look["lighting"]["sun"]["elevation_deg"] == 30.0
        assert look["room"]["size_m"][:2] == [5.0, 5.0] and look["room"]["floor"]["kind"] == "carpet"
        assert tuple(look["camera"]["third"]["fov_x_deg"]) == (50.0, 50.0)
        assert look["furniture"]["top"]["kind"] == "stone" and look["object"]["kind"] == "metal"
    outdoor = _looks(lighting_weights=(0, 0, 1), outdoor_ground_weights=(0, 1, 0, 0))
    assert all(lk["lighting"]["kind"] == "outdoor" and lk["ground"]["kind"] == "asphalt" for lk in outdoor)


def test_ranges_through_the_tree_and_config_json(tmp_path):
    from synth.jsonio import write_json

    cfg = from_dict({"appearance": {"ranges": {"skin_tone": [8, 9], "lighting_weights": [1, 0, 0]}}})
    assert cfg.appearance.ranges.skin_tone == (8.0, 9.0)
    seq = tmp_path / "run" / "sequences" / "seq_00000"
    seq.mkdir(parents=True)
    write_json(tmp_path / "run" / "config.json", config_json(cfg))
    settings = recorded_settings(seq)
    assert settings["ranges"]["skin_tone"] == [8.0, 9.0]
    meta = {"sample_seed": 5, "index": 0}
    look = look_for(meta, "varied", **settings)
    assert look == look_for(meta, "varied", **cfg.appearance.look_settings())
    assert 9.0 <= look["body"]["skin_tone_mst"] <= 10.0 and look["lighting"]["kind"] == "ceiling"


@pytest.mark.parametrize("ranges,match", [({"room_size_m": [6, 5]}, "low <= high"),
                                          ({"skin_tone": [-1, 3]}, "Monk scale"),
                                          ({"wall_weights": [0, 0, 0, 0]}, "not all 0"),
                                          ({"floor_weights": [1, 1]}, "4 values")])
def test_bad_ranges_are_refused(ranges, match):
    with pytest.raises(ConfigError, match=match):
        from_dict({"appearance": {"ranges": ranges}})
    with pytest.raises(ValueError):
        sample_appearance("varied", 0, ranges={"nope": (0, 1)})
