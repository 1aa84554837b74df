"""Rewrite the help blocks of docs/cli.md from the code: `.venv/bin/python docs/regen_cli.py`.

Each "## `synth ...`" section keeps its prose; its first fenced block becomes that command's
`--help` at 80 columns (tests/test_cli_doc.py checks they agree)."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

DOC = Path(__file__).resolve().parent / "cli.md"


def main() -> int:
    parts = DOC.read_text().split("\n## `")
    env = dict(os.environ, COLUMNS="80")
    synth = Path(sys.executable).with_name("synth")
    for i in range(1, len(parts)):
        m = re.match(r"(synth[^`]*)`(.*?\n```\n)(.*?)(\n```)", parts[i], flags=re.S)
        if not m:
            continue
        out = subprocess.run([str(synth), *m.group(1).split()[1:], "--help"], capture_output=True, text=True,
                             env=env, check=True).stdout.rstrip()
        parts[i] = parts[i][:m.start(3)] + out + parts[i][m.end(3):]
    DOC.write_text("\n## `".join(parts))
    print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
