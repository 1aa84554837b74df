"""Find and read every clip in a folder tree of ASF/AMC, BVH and AMP npz files.

ASF lookup for an AMC file: the ASF files in the AMC's own folder, then in an `asf/`
folder beside it or beside any folder above it (up to the tree's root), whose file
name (without extension) is a prefix of the AMC's name; the longest such prefix wins
(CMU `02/02.asf` for `02/02_01.amc`; HDM05 `asf/HDM_bd.asf` for
`grabHighR/HDM_bd_grabHighR_001_120.amc`). When no name matches and the AMC's own
folder holds exactly one ASF, that one is used.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Optional

from saga.data.clip import Clip


@dataclass
class ClipFile:
    clip_id: str  # path under the root without extension, '/'-separated
    path: Path
    kind: str  # 'amc' | 'bvh' | 'amp'
    source: str  # 'cmu_asf' | 'hdm05' | 'cmu_bvh' | 'amp' | 'asf' | 'bvh'
    asf: Optional[Path] = None

    def load(self) -> Clip:
        if self.kind == "amc":
            from saga.data.asf_amc import load_asf_amc

            return load_asf_amc(self.path, self.asf, name=self.clip_id, source=self.source)
        if self.kind == "bvh":
            from saga.data.bvh import read_bvh

            c = read_bvh(self.path, name=self.clip_id)
            c.source = self.source
            return c
        from saga.data.amp_npz import read_amp_npz

        return read_amp_npz(self.path, name=self.clip_id)


def find_asf(amc: Path, root: Path) -> Path:
    stem = amc.stem
    here = sorted(amc.parent.glob("*.asf")) + sorted(amc.parent.glob("*.ASF"))
    cands = list(here)
    d = amc.parent
    root = root.resolve()
    while True:
        a = d / "asf"
        if a.is_dir():
            cands += sorted(a.glob("*.asf")) + sorted(a.glob("*.ASF"))
        if d.resolve() == root or d.parent == d:
            break
        d = d.parent
    match = [c for c in cands if stem.startswith(c.stem)]
    if match:
        return max(match, key=lambda c: len(c.stem))
    if len(here) == 1:
        return here[0]
    raise FileNotFoundError(f"{amc}: no ASF skeleton found (looked for a name prefix of {stem!r} in "
                            f"{amc.parent} and in asf/ folders up to {root})")


def _source_label(rel: str, kind: str) -> str:
    low = rel.lower()
    if kind == "amc":
        return "hdm05" if "hdm" in low else ("cmu_asf" if "cmu" in low else "asf")
    if kind == "bvh":
        return "cmu_bvh" if "cmu" in low else "bvh"
    return "amp"


def find_clips(root: str | Path, amp_names: tuple[str, ...] = ("walk",)) -> Iterator[ClipFile]:
    """Every AMC (with its ASF), BVH and AMP npz motion under `root`, in sorted path order.

    amp_names: substrings an AMP npz file name must contain (the t-pose files never qualify).
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: not a folder")
    for p in sorted(root.rglob("*")):
        if not p.is_file():
            continue
        ext = p.suffix.lower()
        rel = p.relative_to(root).with_suffix("").as_posix()
        if ext == ".amc":
            yield ClipFile(rel, p, "amc", _source_label(rel, "amc"), find_asf(p, root))
        elif ext == ".bvh":
            yield ClipFile(rel, p, "bvh", _source_label(rel, "bvh"))
        elif ext == ".npz" and "tpose" not in p.stem and any(n in p.stem for n in amp_names):
            yield ClipFile(rel, p, "amp", "amp")
