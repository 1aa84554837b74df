"""Gather docs/benchmarks/<area>.md into docs/benchmarks.md (one page, every benchmark with its command).

    .venv/bin/python benchmarks/collect.py
"""
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ORDER = ["body", "scenes", "geometry", "mocap", "grasp", "grasp_physics", "wholegrasp", "motionfill", "pipeline", "usd", "render",
         "scale", "report", "naturalness", "main_job"]


def main():
    parts = sorted((ROOT / "docs" / "benchmarks").glob("*.md"),
                   key=lambda p: (ORDER.index(p.stem) if p.stem in ORDER else len(ORDER), p.stem))
    out = ["# Benchmarks", "",
           "Every figure below was measured on this project's development machine (2 cores, 24 GiB, no GPU)",
           "with the command given beside it, on the date each section gives. Several engineers shared those",
           "2 cores while most of these ran, so wall times are pessimistic; where a section says so, CPU time is",
           "given as well. Regenerate this page with `.venv/bin/python benchmarks/collect.py`.", ""]
    for p in parts:
        text = p.read_text().strip()
        out += [f"<!-- from docs/benchmarks/{p.name} -->", text, ""]
    (ROOT / "docs" / "benchmarks.md").write_text("\n".join(out) + "\n")
    print(f"wrote docs/benchmarks.md from {len(parts)} sections")


if __name__ == "__main__":
    main()
