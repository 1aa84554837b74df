"""Model selection: shipped weights when present, the stand-ins otherwise, and a clear error on request."""
import pytest

from synth.models import resolve_sources, _weights_dir


def test_auto_falls_back_and_explicit_request_fails(capsys):
    have_grasp = (_weights_dir() / "wholegrasp.pt").exists()
    gm, mm, prior, src = resolve_sources("auto", "linear")
    assert src["motion"] == "linear" and mm is None
    if have_grasp:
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
