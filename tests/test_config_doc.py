"""docs/config.md lists every key of the configuration tree with its default: it must not drift."""
from __future__ import annotations

import importlib.util
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1] / "docs"


def _regen():
    spec = importlib.util.spec_from_file_location("regen_config", DOCS / "regen_config.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_config_doc_matches_the_dataclasses():
    regen = _regen()
    text = (DOCS / "config.md").read_text()
    assert regen.MARKER in text
    assert text.split(regen.MARKER, 1)[1] == "\n" + regen.generated(), \
        "docs/config.md is stale: run docs/regen_config.py"


def test_every_key_is_documented():
    from synth.config import preset
    from synth.config_io import flatten, to_dict

    text = (DOCS / "config.md").read_text()
    for key in flatten(to_dict(preset())):
        *section, name = key.split(".")
        heading = f"### `[{'.'.join(section)}]`" if section else "### Top level"
        part = text.split(heading, 1)[1].split("\n### ", 1)[0]
        assert f"| `{name}` |" in part, key


def test_field_comments():
    from dataclasses import dataclass

    regen = _regen()

    @dataclass
    class Example:
        a: int = 1  # on its line
        # above b, first line
        # above b, second line
        b: int = 2
        c: float = 3.0  # stops in the middle of a
        # sentence, which goes on here
        d: str = "x"  # its own
        e: bool = True

    assert regen.field_comments(Example) == {
        "a": "on its line", "b": "above b, first line above b, second line",
        "c": "stops in the middle of a sentence, which goes on here", "d": "its own", "e": ""}
