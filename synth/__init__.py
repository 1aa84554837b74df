"""`synth`: command line and orchestration (the only package that touches run directories).

The Python API (docs/api.md) is in synth.api; its names are also importable from here
(`from synth import generate_sequence`), loaded on first use so `synth --help` stays fast.
"""
__version__ = "0.1.0"

_API = ("generate_sequence", "Sequence", "render_sequence", "export_usd", "place_object", "load_object",
        "TorchGraspDataset", "GraspDataset", "collate", "GenerateConfig", "preset")


def __getattr__(name):
    if name in _API:
        from synth import api

        return getattr(api, name)
    raise AttributeError(f"module 'synth' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_API))
