"""Sequences per hour of `synth generate` with 1 and 2 local workers and with Ray (2 workers).

    .venv/bin/python benchmarks/bench_scale.py [--count 6] [--preset fast]
"""
import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine_info  # noqa: E402


def run(out: Path, count: int, preset: str, extra: list[str]) -> float:
    cmd = [sys.executable, "-m", "synth", "generate", "--objects", "builtin", "--count", str(count), "--out", str(out),
           "--preset", preset, "--no-render", "--usd", "none", "--log-format", "json", *extra]
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    return time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=6)
    ap.add_argument("--preset", default="fast")
    args = ap.parse_args()
    print(f"machine: {machine_info()}")
    base = None
    with tempfile.TemporaryDirectory() as d:
        for name, extra in (("1 worker", ["--workers", "1"]), ("2 workers", ["--workers", "2"]),
                            ("ray, 2 workers", ["--workers", "2", "--executor", "ray"])):
            out = Path(d) / name.replace(" ", "_").replace(",", "")
            wall = run(out, args.count, args.preset, extra)
            summary = json.loads((out / "summary.json").read_text())
            rate = summary["done"] / wall * 3600
            base = base or rate
            print(f"{name:<16} {summary['done']} done in {wall:6.1f} s  {rate:7.0f} sequences/hour  "
                  f"scaling {rate / base:.2f}x")


if __name__ == "__main__":
    main()
