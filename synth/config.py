"""`synth generate`'s configuration tree, its presets, and the checks of its command-line values.

    GenerateConfig                 the run: objects, count, seed, frames, sources, output (top level)
      .placement  PlacementConfig  how objects are placed (scenes.placement)
      .pipeline   PipelineConfig   grasp and motion stages (saga.pipeline), nesting the optimizers:
                  .motion_opt      GraspMotion-Opt (saga.motion_opt.MotionOptConfig)
                  .grasp_opt       GraspPose-Opt (saga.grasp.optimize.GraspOptConfig)
                  .grasp_synth     the bootstrap grasp synthesizer (saga.grasp.synthesize.SynthConfig)
      .cameras    CameraConfig     the rendered cameras and the egocentric mount
      .appearance AppearanceConfig the renders' look (scenes.appearance)
                  .ranges          the varied look's random ranges and weights (AppearanceRanges)
      .render     RenderConfig     rendering (render.sequence)

A preset names a whole tree (`preset(name)`); a TOML file, the Python API's dict and the command
line change single keys of it (synth.config_io). The tree is written to OUT/config.json; a resumed
run compares every key but the orchestration ones and refuses to continue when one differs.
"""
from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Optional

from render.sequence import DEFAULT_DENOISE, DEFAULT_RESOLUTION, DEFAULT_SPP
from scenes.appearance import DEFAULT_APPEARANCE, DEFAULT_RANGES as _R, check_style, resolve_ranges
from synth.sequence_io import FIRST_PERSON_PITCH_DEG, FIRST_PERSON_PRESET, GROUND_SIZE_M, THIRD_PERSON_SEED_OFFSET

if TYPE_CHECKING:  # torch and trimesh load with the first GenerateConfig(), not with `import synth.config`
    from saga.pipeline import PipelineConfig
    from scenes.placement import PlacementConfig


def cpu_cores() -> int:
    """Cores this process may run on: its CPU affinity where the OS has one (a container or a job
    slot may hold fewer than the machine), else os.cpu_count()."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def check_device(device: str) -> str:
    """`device` when this machine can run torch on it; else ValueError saying why, in one line."""
    import torch

    try:
        d = torch.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(f"--device {device!r}: not a torch device (cpu, cuda, cuda:N)") from None
    if d.type == "cuda":
        if not torch.cuda.is_available():
            build = "a CPU-only torch build" if torch.version.cuda is None else "no CUDA GPU or driver found"
            raise ValueError(f"--device {device}: CUDA is not available on this machine ({build}); use --device cpu")
        if d.index is not None and d.index >= torch.cuda.device_count():
            raise ValueError(f"--device {device}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    elif d.type != "cpu":
        raise ValueError(f"--device {device}: only cpu and cuda[:N] are supported")
    return device


BODY_CLEARANCE = 0.25  # m, body radius: the paper's 5 cm minimum is a gap from the body's surface
# m, start position -> object centre. The paper's "5 cm - 1.1 m from the start point": its upper bound
# as written, its lower one from the body's surface (from the centre, an object 5 cm away would stand
# inside the body). The radius is not added to the upper bound: at 1.35 m the farthest placements
# need 1.7-2.4 m of hand travel in 2 s, over 5 cm per frame.
PLACEMENT_DISTANCE = (BODY_CLEARANCE + 0.05, 1.1)
CAMERAS = ("first", "third")


def _placement() -> "PlacementConfig":
    from scenes.placement import PlacementConfig

    return PlacementConfig(distance_range=PLACEMENT_DISTANCE)


def _pipeline() -> "PipelineConfig":
    from saga.pipeline import PipelineConfig

    return PipelineConfig()


@dataclass
class CameraConfig:
    """The cameras of every sequence; the mount is recorded in meta.json for later renders and USD."""
    names: list[str] = field(default_factory=lambda: list(CAMERAS))  # rendered: first (egocentric), third
    first_person_preset: str = FIRST_PERSON_PRESET  # scenes.cameras.FIRST_PERSON_PRESETS: aria or hololens2
    first_person_pitch_deg: float = FIRST_PERSON_PITCH_DEG  # egocentric axis below the head's gaze direction
    # egocentric lens: pinhole, or fisheye (equidistant, r = f theta, its image circle spanning the image width)
    first_person_lens: str = "pinhole"
    # egocentric horizontal field of view in degrees (a fisheye's: across its image circle); unset: the
    # preset's for a pinhole (aria 110, hololens2 66), 150 for a fisheye
    first_person_fov_deg: Optional[float] = None
    # studio look: the third-person viewpoint's generator is seeded by the sequence seed + this (the
    # varied look draws its viewpoint from the appearance seed)
    third_person_seed_offset: int = THIRD_PERSON_SEED_OFFSET

    def __post_init__(self):
        from scenes.cameras import FIRST_PERSON_PRESETS, LENSES

        bad = [c for c in self.names if c not in CAMERAS]
        if bad or not self.names:
            raise ValueError(f"cameras names {self.names}: expected some of {', '.join(CAMERAS)}")
        if self.first_person_preset not in FIRST_PERSON_PRESETS:
            raise ValueError(f"cameras first_person_preset {self.first_person_preset!r}: expected one of "
                             f"{', '.join(sorted(FIRST_PERSON_PRESETS))}")
        if self.first_person_lens not in LENSES:
            raise ValueError(f"cameras first_person_lens {self.first_person_lens!r}: expected one of {', '.join(LENSES)}")
        fov = self.first_person_fov_deg
        if fov is not None:
            hi = 180.0 if self.first_person_lens == "fisheye" else 170.0
            if not 1.0 <= float(fov) < hi:
                raise ValueError(f"cameras first_person_fov_deg {fov}: expected [1, {hi:g}) for a "
                                 f"{self.first_person_lens} lens")


@dataclass
class AppearanceRanges:
    """The varied look's random draws (scenes.appearance): each [low, high] is drawn uniformly, each
    weights list gives its choices' relative probabilities in the order its meaning names. The
    studio look draws none of them."""
    lighting_weights: tuple[float, float, float] = _R["lighting_weights"]  # ceiling panels, window (sun and sky through it), outdoors
    room_size_m: tuple[float, float] = _R["room_size_m"]  # each side of the room's floor, grown where the action and the camera need more
    room_height_m: tuple[float, float] = _R["room_height_m"]  # the room's height, grown likewise
    ceiling_cct_k: tuple[float, float] = _R["ceiling_cct_k"]  # colour temperature of the ceiling panels, kelvin
    window_sun_elevation_deg: tuple[float, float] = _R["window_sun_elevation_deg"]  # the sun above the horizon, seen through a window
    outdoor_sun_elevation_deg: tuple[float, float] = _R["outdoor_sun_elevation_deg"]  # the sun above the horizon outdoors
    turbidity: tuple[float, float] = _R["turbidity"]  # the sky's haze (Mitsuba sunsky)
    skin_tone: tuple[float, float] = _R["skin_tone"]  # along the Monk Skin Tone scale: 0 = MST 1 (lightest) .. 9 = MST 10
    camera_fov_x_deg: tuple[float, float] = _R["camera_fov_x_deg"]  # third-person horizontal field of view
    camera_distance_scale: tuple[float, float] = _R["camera_distance_scale"]  # x the distance at which the action fills the frame
    camera_elevation_deg: tuple[float, float] = _R["camera_elevation_deg"]  # third-person camera above the horizontal
    camera_azimuth_deg: tuple[float, float] = _R["camera_azimuth_deg"]  # third-person camera around the action
    camera_eye_height_m: tuple[float, float] = _R["camera_eye_height_m"]  # third-person camera centre above the floor
    floor_weights: tuple[float, float, float, float] = _R["floor_weights"]  # wood, tiles, carpet, concrete
    wall_weights: tuple[float, float, float, float] = _R["wall_weights"]  # plaster, tiles, panels, concrete
    outdoor_ground_weights: tuple[float, float, float, float] = _R["outdoor_ground_weights"]  # grass, asphalt, paving, concrete
    object_material_weights: tuple[float, float, float, float] = _R["object_material_weights"]  # plastic, painted metal, ceramic, metal (objects without a texture, distractors)
    furniture_top_weights: tuple[float, float, float, float] = _R["furniture_top_weights"]  # wood, laminate, painted, stone
    furniture_body_weights: tuple[float, float, float] = _R["furniture_body_weights"]  # the top's material, painted, laminate
    furniture_leg_weights: tuple[float, float, float] = _R["furniture_leg_weights"]  # metal, painted, the top's material

    def __post_init__(self):
        try:
            resolve_ranges(self)
        except ValueError as e:
            raise ValueError(f"appearance ranges: {e}") from None


@dataclass
class AppearanceConfig:
    """How the renders look, never what they show (docs/appearance.md)."""
    style: str = DEFAULT_APPEARANCE  # varied (domain-randomized, for training data) or studio (neutral grey)
    ground_size_m: float = GROUND_SIZE_M  # side of the studio ground square (the varied look has its own)
    # [low, high]: distractor objects (built-in objects) on the furniture top beside the grasped one, their
    # number drawn in this range per sequence and fewer where they do not fit (scenes/distractors.py).
    # Unset: none in the studio look; 0-3 in the varied look, so a quarter of the tops stay bare and a
    # table or counter top, kept free 12 cm around the object and along the body's side, still holds them
    distractors: Optional[tuple[int, int]] = None
    ranges: AppearanceRanges = field(default_factory=AppearanceRanges)

    def __post_init__(self):
        from scenes.distractors import check_count

        check_style(self.style)
        if self.ground_size_m <= 0:
            raise ValueError(f"appearance ground_size_m {self.ground_size_m}: must be positive")
        self.distractors = check_count(self.distractors)

    def look_settings(self) -> dict:
        """scenes.appearance.look_for's keyword settings (the keys beside the style)."""
        return {"distractors": self.distractors, "ranges": dataclasses.asdict(self.ranges)}


@dataclass
class RenderConfig:
    """Mitsuba renders of every sequence (render.sequence)."""
    enabled: bool = True  # render each sequence as it is written
    resolution: tuple[int, int] = DEFAULT_RESOLUTION  # width, height in pixels
    spp: int = DEFAULT_SPP  # samples per pixel
    denoise: bool = DEFAULT_DENOISE  # Open Image Denoise on the RGB frames (labels are never denoised)

    def __post_init__(self):
        w, h = self.resolution
        if w <= 0 or h <= 0:
            raise ValueError(f"render resolution {w}x{h}: sizes must be positive")
        if self.spp < 1:
            raise ValueError(f"render spp {self.spp}: must be >= 1")


CHOICES = {"grasp_source": ("auto", "vae", "bootstrap"), "motion_source": ("auto", "vae", "linear"),
           "usd": ("skel", "points", "none"), "executor": ("local", "ray"), "log_format": ("text", "json"),
           "hand": ("right", "left", "auto")}


@dataclass
class GenerateConfig:
    """Everything `synth generate` does. Build one with preset(name, ...) or synth.config_io; the
    `preset` field records which preset the tree started from. The keys from `out` on say how the
    run is carried out, not what it makes (ORCHESTRATION_FIELDS, with `count`): a resumed run may
    change them."""
    preset: str = "default"  # the named tree the other keys change: default (the paper's steps) or fast
    objects: str = "builtin"  # object folder (HO3D, YCB or flat layout), a mesh file, builtin or builtin:ID,...
    count: int = 50  # number of sequences
    seed: int = 0  # global seed: sequence i's draws derive from (seed, i // samples_per_placement)
    samples_per_placement: int = 1  # K sequences share one object, placement and start pose
    frames: int = 61  # frames per sequence (61 = 2 s at 30 fps)
    fps: float = 30.0  # frames per second
    device: str = "cpu"  # torch device of the optimizers: cpu or cuda[:N]
    grasp_source: str = "auto"  # vae (WholeGrasp-VAE + GraspPose-Opt), bootstrap, or auto (its weights record says)
    motion_source: str = "auto"  # vae (MotionFill-VAE), linear, or auto (vae when its weights are shipped)
    hand: str = "right"  # the grasping hand: right, left, or auto (the hand on the object's side of the start facing)
    placement_attempts: int = 3  # placements drawn for a group before its samples are recorded as failed
    usd: str = "skel"  # USD export of each sequence: skel (UsdSkel rig), points (point cache) or none
    placement: PlacementConfig = field(default_factory=_placement)
    pipeline: PipelineConfig = field(default_factory=_pipeline)
    cameras: CameraConfig = field(default_factory=CameraConfig)
    appearance: AppearanceConfig = field(default_factory=AppearanceConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    out: str = "runs/out"  # run directory
    workers: int = field(default_factory=cpu_cores)  # local worker processes: one per available core
    shard: Optional[str] = None  # I/N: this machine's share of a job array (whole placement groups)
    executor: str = "local"  # local processes or ray
    ray_address: Optional[str] = None  # the Ray cluster to join (default: a local one)
    retries: int = 0  # retries per failed sequence
    resume: bool = False  # skip finished sequences, redo partial ones
    only: list[str] = field(default_factory=list)  # regenerate only these sequence ids
    log_format: str = "text"  # text (a progress bar) or json (one event per line)
    fail_on: list[str] = field(default_factory=list)  # testing hook: sequence ids forced to fail

    def __post_init__(self):
        if self.preset not in PRESETS:
            raise ValueError(f"preset {self.preset!r}: expected one of {', '.join(PRESETS)}")
        for k, allowed in CHOICES.items():
            if getattr(self, k) not in allowed:
                raise ValueError(f"{k} {getattr(self, k)!r}: expected one of {', '.join(allowed)}")
        for k, low in (("count", 1), ("frames", 2), ("samples_per_placement", 1), ("workers", 1),
                       ("placement_attempts", 1), ("retries", 0)):
            if getattr(self, k) < low:
                raise ValueError(f"{k} {getattr(self, k)}: must be >= {low}")
        if self.fps <= 0:
            raise ValueError(f"fps {self.fps}: must be positive")
        parse_shard(self.shard)


# GenerateConfig keys that say how a run is carried out, not what it makes: a resumed run may change them
ORCHESTRATION_FIELDS = ("count", "out", "workers", "shard", "executor", "ray_address", "retries", "resume", "only",
                        "log_format", "fail_on")
# PipelineConfig keys the run sets for each placement group: not part of the tree
PIPELINE_RUN_KEYS = {"frames": "the top-level frames", "fps": "the top-level fps",
                     "grasp_source": "the top-level grasp_source", "motion_source": "the top-level motion_source",
                     "start_pose": "drawn per placement group", "grasp_temperature": "the WholeGrasp-VAE weights record",
                     "grasp_synth.device": "the top-level device"}


def _fast(cfg: GenerateConfig) -> GenerateConfig:
    from saga.pipeline import PipelineConfig

    return dataclasses.replace(cfg, pipeline=PipelineConfig.fast())


# name -> what it changes in the default tree
PRESETS = {
    "default": lambda cfg: cfg,  # the paper's optimizer step counts, the grasp quality filter enforced
    "fast": _fast,  # reduced optimizer steps, one grasp candidate kept whatever the filter says (tests, previews)
}


def preset(name: str = "default", **overrides) -> GenerateConfig:
    """The tree of preset `name` (PRESETS); overrides: top-level GenerateConfig fields (a section as
    a whole, e.g. render=RenderConfig(spp=16); synth.config_io.apply changes single keys)."""
    if name not in PRESETS:
        raise ValueError(f"preset {name!r}: expected one of {', '.join(PRESETS)}")
    return dataclasses.replace(PRESETS[name](GenerateConfig()), preset=name, **overrides)


def parse_shard(s: Optional[str]) -> tuple[int, int]:
    if not s:
        return 0, 1
    try:
        i, n = (int(x) for x in s.split("/"))
    except ValueError:
        raise ValueError(f"--shard {s!r}: expected I/N, e.g. 0/4") from None
    if not (n >= 1 and 0 <= i < n):
        raise ValueError(f"--shard {s!r}: need 0 <= I < N")
    return i, n


def parse_resolution(s: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in s.lower().split("x"))
    except ValueError:
        raise ValueError(f"--resolution {s!r}: expected WxH, e.g. 320x240") from None
    if w <= 0 or h <= 0:
        raise ValueError(f"--resolution {s!r}: sizes must be positive")
    return w, h
