"""Shipped model weights: saving with a sha256 sidecar, verified loading.

A weights file `X.pt` comes with `X.json` holding at least {"sha256": ..., "bytes": ...}
plus the model config, data summary, epochs and metrics. Loading checks the digest
first, so a missing, truncated or corrupt file fails with an error naming it.
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Optional

from saga.checksum import sha256_file


class WeightsError(RuntimeError):
    """A weights file is missing, corrupt or not what its checksum record says."""


def shipped_weights_path(name: str = "wholegrasp") -> Path:
    """The weights shipped inside the installed `saga` package (saga/weights/<name>.pt)."""
    from importlib.resources import files

    return Path(str(files("saga") / "weights" / f"{name}.pt"))


def sidecar(path) -> Path:
    return Path(path).with_suffix(".json")


def _atomic_write(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def save_weights(model, path, meta: Optional[dict] = None) -> dict:
    """Write model.checkpoint() to `path` and its checksum record to `path.json`. -> the record."""
    import torch

    path = Path(path)
    _atomic_write(path, lambda tmp: torch.save(model.checkpoint(), tmp))
    rec = {"file": path.name, "sha256": sha256_file(path), "bytes": path.stat().st_size,
           "config": model.config.to_dict(), "parameters": model.num_parameters()}
    rec.update(meta or {})
    _atomic_write(sidecar(path), lambda tmp: Path(tmp).write_text(json.dumps(rec, indent=2) + "\n"))
    return rec


def verify_weights(path) -> dict:
    """Check `path` against its sidecar record. -> the record. Raises WeightsError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"weights file not found: {path}")
    js = sidecar(path)
    if not js.is_file():
        raise WeightsError(f"checksum record {js} for weights file {path} is missing")
    try:
        rec = json.loads(js.read_text())
        expected = rec["sha256"]
    except (ValueError, KeyError) as exc:
        raise WeightsError(f"checksum record {js} for {path} is unreadable ({exc})") from None
    actual = sha256_file(path)
    if actual != expected:
        raise WeightsError(f"weights file {path} is corrupt: sha256 {actual} does not match {expected} in {js.name}"
                           f" ({path.stat().st_size} bytes, expected {rec.get('bytes', '?')})")
    return rec


def load_weights(path, device="cpu", verify: bool = True):
    """Load a WholeGrasp-VAE checkpoint (checksum-verified unless verify=False)."""
    from saga.grasp.vae import WholeGraspVAE

    path = Path(path)
    if verify:
        verify_weights(path)
    elif not path.is_file():
        raise WeightsError(f"weights file not found: {path}")
    try:
        return WholeGraspVAE.load(path, device=device)
    except (ValueError, FileNotFoundError) as exc:
        raise WeightsError(str(exc)) from exc


def load_wholegrasp(path=None, device="cpu"):
    """The default WholeGrasp-VAE: `path` or the shipped saga/weights/wholegrasp.pt, checksum-verified."""
    p = Path(path) if path is not None else shipped_weights_path("wholegrasp")
    if path is None and not p.is_file():
        raise WeightsError(f"shipped WholeGrasp-VAE weights not found: {p} (train them with "
                           f"`synth train grasp --data DIR --out DIR` and copy best.pt/.json there)")
    return load_weights(p, device=device)


__all__ = ["WeightsError", "sha256_file", "shipped_weights_path", "save_weights", "verify_weights", "load_weights",
           "load_wholegrasp"]
