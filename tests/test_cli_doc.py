"""docs/cli.md is the `--help` of every command: it must not drift from the code."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "cli.md"


def _sections() -> list[tuple[str, str]]:
    """(command, its help block): the first fenced block under each "## `synth ...`" heading."""
    out = []
    for part in DOC.read_text().split("\n## `")[1:]:
        m = re.match(r"(synth[^`]*)`.*?\n```\n(.*?)\n```", part, flags=re.S)
        if m:
            out.append((m.group(1), m.group(2)))
    return out


def test_every_command_is_documented():
    from synth.cli import COMMANDS

    documented = {cmd for cmd, _ in _sections()}
    top = {f"synth {name}" for name in COMMANDS}
    assert top <= documented, sorted(top - documented)


@pytest.mark.parametrize("cmd,expected", _sections(), ids=[c for c, _ in _sections()])
def test_cli_doc_matches_help(cmd, expected, capsys, monkeypatch):
    from synth.cli import main

    monkeypatch.setenv("COLUMNS", "80")
    with pytest.raises(SystemExit) as e:
        main(cmd.split()[1:] + ["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out.rstrip()
    assert out == expected.rstrip(), f"docs/cli.md is stale for `{cmd}`: run docs/regen_cli.py"
