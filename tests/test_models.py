"""Model selection: shipped weights when present, the stand-ins otherwise, and a clear error on request."""
import pytest

import json

from synth.models import auto_gate, resolve_sources, sampling_temperature, _weights_dir


def test_auto_gate_reads_the_weights_record(tmp_path):
    w = tmp_path / "m.pt"
    assert auto_gate(w) is None  # no record: nothing to say
    (tmp_path / "m.json").write_text(json.dumps({"sha256": "x", "auto_default": False, "auto_reason": "too weak"}))
    assert auto_gate(w) == "too weak"
    (tmp_path / "m.json").write_text(json.dumps({"sha256": "x"}))
    assert auto_gate(w) is None


def test_sampling_temperature_reads_the_weights_record(tmp_path):
    w = tmp_path / "m.pt"
    assert sampling_temperature(w) == 1.0  # no record: the paper's N(0, I)
    (tmp_path / "m.json").write_text(json.dumps({"sha256": "x", "sampling_temperature": 2}))
    assert sampling_temperature(w) == 2.0
    for bad in (0, -1, "2", None, True):
        (tmp_path / "m.json").write_text(json.dumps({"sha256": "x", "sampling_temperature": bad}))
        with pytest.raises(ValueError, match="m.json"):
            sampling_temperature(w)
    assert sampling_temperature(_weights_dir() / "wholegrasp.pt") > 0  # the shipped record parses


def test_auto_falls_back_and_explicit_request_fails(capsys):
    have_grasp = (_weights_dir() / "wholegrasp.pt").exists()
    gated = auto_gate(_weights_dir() / "wholegrasp.pt")
    gm, mm, prior, src = resolve_sources("auto", "linear")
    assert src["motion"] == "linear" and mm is None
    if have_grasp and gated:
        # shipped but below default-run quality: auto keeps the synthesizer, --grasp vae loads it
        assert src["grasp"] == "bootstrap" and gm is None
        assert "not used by --grasp auto" in capsys.readouterr().err
        gm, _, _, src = resolve_sources("vae", "linear")
        assert src["grasp"] == "vae" and gm is not None
    elif have_grasp:
        assert src["grasp"] == "vae" and gm is not None
    else:
        assert src["grasp"] == "bootstrap" and gm is None
        assert "using the bootstrap grasp synthesizer" in capsys.readouterr().err
        with pytest.raises(Exception, match="wholegrasp"):
            resolve_sources("vae", "linear")


def test_shipped_motionfill_is_used_by_auto():
    if not (_weights_dir() / "motionfill.pt").exists():
        pytest.skip("no shipped MotionFill-VAE weights")
    _, mm, _, src = resolve_sources("bootstrap", "auto")
    assert src == {"grasp": "bootstrap", "motion": "vae"} and mm is not None
