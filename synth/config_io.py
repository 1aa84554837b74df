"""The configuration tree (synth.config) in and out: TOML files, dicts, config.json, differences.

A TOML file or dict holds any part of the tree: the top-level GenerateConfig keys, and a table per
section ([render], [placement], [pipeline], [pipeline.motion_opt], ...), e.g.

    preset = "fast"
    objects = "builtin"
    [render]
    resolution = [320, 240]
    [pipeline.motion_opt]
    steps2 = 50

Every key is checked against the dataclass it sets: an unknown key, a value of the wrong type or
one the dataclass refuses is an error naming the source, the key and the reason.
"""
from __future__ import annotations

import dataclasses
import json
import sys
import typing
from pathlib import Path
from typing import Any, Optional

from synth.config import ORCHESTRATION_FIELDS, PIPELINE_RUN_KEYS, GenerateConfig, preset

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

CONFIG_VERSION = 2  # config.json's layout: 2 = the configuration tree (1: one flat table)
# top-level keys of the flat configuration that the tree moved
MOVED = {"quality": "preset", "resolution": "[render] resolution", "spp": "[render] spp",
         "denoise": "[render] denoise", "render": "[render] enabled", "cameras": "[cameras] names",
         "appearance": "[appearance] style"}


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names its source and key."""


def read_toml(path) -> dict:
    """The table of a TOML configuration file: its [generate] table, else its top level."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file {p}: not found")
    try:
        data = tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"config file {p}: not valid TOML ({e})") from e
    return data["generate"] if isinstance(data.get("generate"), dict) else data


def from_dict(data: dict, source: str = "config") -> GenerateConfig:
    """The tree of data's "preset" (default "default") with data's other keys set."""
    data = dict(data)
    name = data.pop("preset", "default")
    try:
        base = preset(name)
    except ValueError as e:
        raise ConfigError(f"{source}: {e}") from None
    return apply(base, data, source)


def load_toml(path) -> GenerateConfig:
    return from_dict(read_toml(path), f"config file {path}")


def apply(cfg: GenerateConfig, data: dict, source: str) -> GenerateConfig:
    """cfg with the keys of data (nested dicts for the sections) set; `preset` may not change here."""
    if "preset" in data and data["preset"] != cfg.preset:
        raise ConfigError(f"{source}: preset {data['preset']!r} cannot be applied over preset {cfg.preset!r} "
                          f"(start from synth.config.preset or from_dict)")
    for k, new in MOVED.items():
        if k in data and not isinstance(data[k], dict):
            raise ConfigError(f"{source}: key {k!r} is now {new} (docs/config.md)")
    return _apply(cfg, {k: v for k, v in data.items() if k != "preset"}, "", source)


def _apply(obj, data: dict, path: str, source: str):
    fields = {f.name: f for f in dataclasses.fields(obj)}
    changes = {}
    for k, v in data.items():
        key = path + k
        if key.startswith("pipeline.") and key[len("pipeline."):] in PIPELINE_RUN_KEYS:
            raise ConfigError(f"{source}: key {key!r} is set by the run ({PIPELINE_RUN_KEYS[key[len('pipeline.'):]]})")
        if k not in fields:
            where = f"[{path[:-1]}]" if path else "the top level"
            raise ConfigError(f"{source}: unknown key {key!r} ({where} has {', '.join(_keys(obj, path))})")
        cur = getattr(obj, k)
        if dataclasses.is_dataclass(cur):
            if not isinstance(v, dict):
                raise ConfigError(f"{source}: {key} is a table ([{key}]), got {v!r}")
            changes[k] = _apply(cur, v, key + ".", source)
        else:
            changes[k] = _coerce(v, cur, _hint(type(obj), k), key, source)
    try:
        return dataclasses.replace(obj, **changes)
    except (ValueError, TypeError) as e:
        raise ConfigError(f"{source}: {e}") from None


def _keys(obj, path: str) -> list[str]:
    return [f.name for f in dataclasses.fields(obj)
            if not (path.startswith("pipeline") and (path[len("pipeline."):] + f.name) in PIPELINE_RUN_KEYS)]


def _hint(cls, name: str):
    """The annotated type of a field (None where it cannot be resolved)."""
    from saga.pipeline import PipelineConfig
    from scenes.placement import PlacementConfig

    try:
        return typing.get_type_hints(cls, localns={"PipelineConfig": PipelineConfig,
                                                   "PlacementConfig": PlacementConfig}).get(name)
    except Exception:
        return None


_NAMES = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


def _scalar(v, typ, key: str, source: str):
    if typ is bool or typ is str:
        ok = isinstance(v, typ)
    elif typ is int:
        ok = isinstance(v, int) and not isinstance(v, bool)
    elif typ is float:
        ok = isinstance(v, (int, float)) and not isinstance(v, bool)
    else:
        return v
    if not ok:
        raise ConfigError(f"{source}: {key} = {v!r}: expected {_NAMES[typ]}")
    return typ(v)


def _coerce(v, cur, hint, key: str, source: str):
    """v as the type of the field's current value `cur` (or of its annotation where cur is None)."""
    optional = cur is None or (typing.get_origin(hint) is typing.Union and type(None) in typing.get_args(hint))
    if v is None:
        if optional:
            return None
        raise ConfigError(f"{source}: {key} may not be empty")
    if isinstance(cur, tuple):
        if not isinstance(v, (list, tuple)) or len(v) != len(cur):
            raise ConfigError(f"{source}: {key} = {v!r}: expected a list of {len(cur)} values")
        return tuple(_scalar(x, type(c), key, source) for x, c in zip(v, cur))
    if isinstance(cur, list):
        if not isinstance(v, (list, tuple)):
            raise ConfigError(f"{source}: {key} = {v!r}: expected a list")
        args = typing.get_args(hint)
        return [_scalar(x, args[0] if args else type(x), key, source) for x in v]
    if cur is None:
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return _scalar(v, args[0] if len(args) == 1 else type(v), key, source)
    return _scalar(v, type(cur), key, source)


# ----------------------------------------------------------------------------------- out
def to_dict(cfg: GenerateConfig) -> dict:
    """The tree as JSON values (lists for tuples), without the keys the run sets."""
    d = json.loads(json.dumps(dataclasses.asdict(cfg)))
    for key in PIPELINE_RUN_KEYS:
        *parents, last = key.split(".")
        node = d["pipeline"]
        for p in parents:
            node = node[p]
        node.pop(last, None)
    return d


def result_dict(cfg: GenerateConfig) -> dict:
    """The keys that determine what a run makes (all but ORCHESTRATION_FIELDS): checked on resume."""
    return {k: v for k, v in to_dict(cfg).items() if k not in ORCHESTRATION_FIELDS}


def config_json(cfg: GenerateConfig) -> dict:
    """OUT/config.json's content."""
    return {"version": CONFIG_VERSION, "result": result_dict(cfg), "resolved": to_dict(cfg)}


def flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    """{"render": {"spp": 2}} -> {"render.spp": 2}."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def config_diff(old: dict, new: dict) -> list[str]:
    """'key: old -> new' for every dotted key whose value differs between two trees."""
    a, b = flatten(old), flatten(new)
    return [f"{k}: {a.get(k)!r} -> {b.get(k)!r}" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


def to_toml(cfg: GenerateConfig, orchestration: bool = True) -> str:
    """The tree as a TOML file that from_dict / `synth generate --config` reads back to the same tree
    (keys without a value, which TOML cannot hold, as comments)."""
    d = to_dict(cfg)
    d.pop("fail_on", None)
    if not orchestration:
        d = {k: v for k, v in d.items() if k not in ORCHESTRATION_FIELDS}
    lines: list[str] = []
    _table(d, "", lines)
    return "\n".join(lines).strip() + "\n"


def _table(d: dict, name: str, lines: list[str]) -> None:
    if name:
        lines += ["", f"[{name}]"]
    for k, v in d.items():
        if isinstance(v, dict):
            continue
        lines.append(f"# {k} = (unset)" if v is None else f"{k} = {toml_value(v)}")
    for k, v in d.items():
        if isinstance(v, dict):
            _table(v, f"{name}.{k}" if name else k, lines)


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        r = repr(v)
        return r if any(c in r for c in ".ein") else r + ".0"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {v!r}")


def read_config_json(path) -> Optional[dict]:
    """OUT/config.json as written by config_json, None when there is none; a ConfigError for one
    of another layout (an older synth's)."""
    p = Path(path)
    if not p.exists():
        return None
    try:
        d = json.loads(p.read_text())
    except ValueError as e:
        raise ConfigError(f"{p}: not valid JSON ({e})") from None
    if d.get("version") != CONFIG_VERSION:
        raise ConfigError(f"{p}: written by an older synth (no configuration tree, version "
                          f"{d.get('version', 1)}); its run cannot be resumed by this one")
    return d
