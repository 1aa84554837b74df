"""Whole-body grasp evaluation in the paper's Table 1 form: inputs, methods, metrics, aggregation.

What is evaluated and how is described in synth.eval_grasp (the command); synth.eval_grasp.tables
writes the results, synth.eval_grasp.figures the Fig. 5 sheet.
"""
from __future__ import annotations

import json
import os
import platform
import sys
import time
import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Optional

import numpy as np

LABELS = {"wholegrasp": "WholeGrasp", "single": "WholeGrasp-single", "grabnet": "GrabNet-style"}
BOOTSTRAP = "Bootstrap synthesizer"
# the paper's Table 1 (GRAB, SMPL-X), for orientation only: (apd, contact, volume, depth)
PAPER_TABLE1 = {
    "GrabNet-SMPLX": (0.33, 0.65, 14.15, 0.78),
    "WholeGrasp-single w/o opt.": (2.94, 0.90, 11.44, 0.78),
    "WholeGrasp-single w/ heuristic opt.": (2.94, 0.81, 0.21, 0.12),
    "WholeGrasp w/o opt.": (2.92, 0.96, 12.20, 0.85),
    "WholeGrasp w/ opt.": (2.92, 0.94, 0.48, 0.16),
}
METRICS = ("apd", "contact_ratio", "volume_cm3", "depth_cm")
PAPER_HEURISTIC_THRESHOLD = 0.7  # C_h cut of E_cont^h (the 2 cm gate: GraspOptConfig.heuristic_radius)


class EvalError(ValueError):
    """Bad input to the evaluation (weights, objects, options): reported without a traceback."""



# --- inputs ---------------------------------------------------------------------------------
def _steps(text: str, n: int, name: str) -> tuple:
    try:
        vals = tuple(int(x) for x in str(text).split(","))
    except ValueError:
        raise EvalError(f"{name}: expected {n} comma-separated integers, got {text!r}") from None
    if len(vals) != n or min(vals) < 0:
        raise EvalError(f"{name}: expected {n} comma-separated non-negative integers, got {text!r}")
    return vals


@dataclass
class LoadedModel:
    label: str
    path: str
    model: Any
    meta: dict
    temperature: float = 1.0  # prior temperature used for sampling


def load_models(spec: Optional[str], device: str = "cpu", temperature: Optional[float] = None) -> list[LoadedModel]:
    """Checkpoints named in `spec` (comma-separated; None: the shipped weights). A sidecar .json
    is checked when present (synth.weights); a missing, corrupt or foreign file is an EvalError.
    temperature: the prior temperature for every model (None: each record's sampling_temperature)."""
    from synth.models import sampling_temperature
    from synth.weights import WeightsError, load_weights, shipped_weights_path, sidecar

    if temperature is not None and not (temperature > 0 and np.isfinite(temperature)):
        raise EvalError(f"--temperature must be a positive number, got {temperature}")

    paths = [Path(s) for s in spec.split(",") if s] if spec else [shipped_weights_path("wholegrasp")]
    if not paths:
        raise EvalError("--weights names no file")
    out, seen = [], {}
    for p in paths:
        if not p.is_file():
            hint = "" if spec else " (no shipped WholeGrasp-VAE weights yet: pass --weights)"
            raise EvalError(f"weights file not found: {p}{hint}")
        try:
            model = load_weights(p, device=device, verify=sidecar(p).is_file())
        except WeightsError as exc:
            raise EvalError(str(exc)) from None
        meta = json.loads(sidecar(p).read_text()) if sidecar(p).is_file() else {}
        label = LABELS[model.config.kind]
        seen[label] = seen.get(label, 0) + 1
        if seen[label] > 1:  # two checkpoints of one kind: tell them apart by file
            label = f"{label} ({p.stem})"
        try:
            tau = float(temperature) if temperature is not None else sampling_temperature(p, meta)
        except ValueError as exc:
            raise EvalError(str(exc)) from None
        out.append(LoadedModel(label, str(p), model.eval(), meta, tau))
    return out


def dataset_split(data: Path) -> tuple[list[str], list[str]]:
    """(train ids, val ids) of a grasp dataset folder (summary.json's split, else the shards')."""
    from saga.grasp.dataset import object_split

    data = Path(data)
    if not data.is_dir():
        raise EvalError(f"grasp dataset folder not found: {data}")
    ids: dict[str, str] = {}
    summ = data / "summary.json"
    if summ.is_file():
        try:
            ids = {str(k): str(v) for k, v in json.loads(summ.read_text()).get("split", {}).items()}
        except ValueError:
            ids = {}
    for d in sorted(p for p in data.iterdir() if p.is_dir()):
        if any(d.glob("*.npz")):  # one folder per object: its split is a function of its id
            ids.setdefault(d.name, object_split(d.name))
    if not ids:
        raise EvalError(f"{data}: no objects (no summary.json split and no <object>/*.npz shards)")
    return sorted(k for k, v in ids.items() if v != "val"), sorted(k for k, v in ids.items() if v == "val")


def hand_contact_prior(data: Optional[Path], train_ids: list[str]) -> Optional[np.ndarray]:
    """(Vh,) C_H: how often each right-hand vertex is within 1 cm of the object's points over the
    training shards' grasps (bodies rebuilt from their parameters), or None without shards."""
    if data is None:
        return None
    import torch

    from saga.body.model import BodyParams, default_body
    from saga.grasp.labels import hand_vertex_contact

    bm = default_body("cpu")
    rates, count = None, 0
    for f in sorted(Path(data).rglob("*.npz")):
        if f.parent.name not in train_ids:
            continue
        try:
            with np.load(f, allow_pickle=False) as z:
                params = BodyParams.from_numpy({k[5:]: z[k] for k in z.files if k.startswith("body/")})
                # shard points and markers are object-centred; the bodies stand in the world
                pts = torch.as_tensor(z["points"] + z["placement"][:, None, :3, 3], dtype=torch.float32)
        except Exception:  # noqa: BLE001 - a shard being written right now, or an old layout: skip it
            continue
        if params.batch_size == 0:  # a shard whose placements all failed the filter
            continue
        hit = hand_vertex_contact(bm, params, pts).sum(0).double().cpu().numpy()
        rates = hit if rates is None else rates + hit
        count += params.batch_size
    return None if count == 0 else rates / count


def heuristic_threshold(prior: np.ndarray) -> float:
    """The paper's C_h > 0.7 cut, lowered to the prior's 90th percentile when fewer vertices pass:
    the bootstrap grasps spread contact more evenly than GRAB (on the 821-grasp set 4 of 1,602
    vertices exceed 0.7), and a handful of vertices would make a weak baseline."""
    return float(min(PAPER_HEURISTIC_THRESHOLD, np.quantile(prior, 0.9)))


def select_objects(libs: str, wanted: Optional[list[str]], val_ids: list[str]) -> list:
    """SceneObjects: `wanted`, else the validation objects found in the libraries + the built-in library."""
    from scenes.objects import ObjectError, load_objects

    pool: dict[str, Any] = {}
    roots = [s for s in libs.split(",") if s]
    if wanted is None and "builtin" not in roots:
        roots.append("builtin")
    builtin_ids: list[str] = []
    for root in roots:
        try:
            found, errors = load_objects(root)
        except ObjectError as exc:
            raise EvalError(str(exc)) from None
        for e in errors:
            print(f"synth eval grasp: skipping {e}", file=sys.stderr)
        for o in found:
            pool.setdefault(o.id, o)
            if root == "builtin":
                builtin_ids.append(o.id)
    if wanted is not None:
        missing = [i for i in wanted if i not in pool]
        if missing:
            raise EvalError(f"object(s) {missing} not in {','.join(roots)} (have: {', '.join(sorted(pool))})")
        return [pool[i] for i in wanted]
    missing = [i for i in val_ids if i not in pool]
    if missing:
        print(f"synth eval grasp: validation objects {missing} are not in {','.join(roots)}; "
              f"add their library to --objects", file=sys.stderr)
    ids = [i for i in val_ids if i in pool] + [i for i in builtin_ids if i not in val_ids]
    return [pool[i] for i in ids]


@dataclass
class Scene:
    """One object at its evaluation placement."""
    obj: Any  # SceneObject
    gobj: Any  # saga.grasp.synthesize.GraspObject
    placement: Any  # scenes.placement.Placement
    phenotypes: np.ndarray  # (n, 6) body shapes for the bootstrap synthesizer
    unseen: bool
    world_vertices: np.ndarray = field(init=False)  # (V, 3) object mesh in the world

    def __post_init__(self):
        T = np.asarray(self.placement.transform)
        self.world_vertices = (np.asarray(self.obj.vertices, np.float64) @ T[:3, :3].T + T[:3, 3])

    @property
    def pose(self) -> np.ndarray:
        return np.asarray(self.placement.transform, np.float32)

    def support_box(self) -> Optional[np.ndarray]:
        s = self.placement.support
        return None if s is None else np.asarray(s.world_mesh().bounds, np.float32)

    def geometry(self, n: int, device="cpu"):
        """GraspPose-Opt's batched view of the object at this placement (n copies)."""
        from saga.objgeom import ObjectGeometry

        box = self.support_box()
        boxes = None if box is None else np.repeat(box[None], n, 0)
        return ObjectGeometry.from_object(self.gobj.points, self.gobj.normals, self.gobj.sdf,
                                          np.repeat(self.pose[None], n, 0), boxes, device=device)


def make_scene(obj, seed: int, n: int, height_range: tuple, unseen: bool) -> Scene:
    from saga.grasp.synthesize import prepare_object
    from scenes.placement import sample_phenotype, sample_placement

    rng = np.random.default_rng([seed, zlib.crc32(obj.id.encode())])  # per object, independent of the list
    placement = sample_placement(rng, obj, height_range=height_range)
    phen = np.stack([sample_phenotype(rng) for _ in range(n)])
    return Scene(obj, prepare_object(obj), placement, phen, unseen)


# --- metrics ---------------------------------------------------------------------------------
def body_metrics(bm, params, scene: Scene, volume: bool = True) -> dict:
    """Per-sample metrics of B bodies against the object mesh, plus the dataset's quality filter.
    -> dict of (B,) lists: contact, hand_contact, depth_cm, volume_cm3, accepted, reason; markers (B, 143, 3)."""
    import torch

    from saga import metrics as M
    from saga.grasp.labels import grasp_labels
    from saga.grasp.parts import grasp_parts

    parts = grasp_parts(bm.device)
    with torch.no_grad():
        out = bm(params, full=True, marker_ids=parts.markers)
    V = out.vertices.cpu().numpy().astype(np.float64)
    faces = bm.faces.cpu().numpy()
    hand = parts.rhand.cpu().numpy()
    res: dict = {"contact": [], "hand_contact": [], "depth_cm": [], "volume_cm3": []}
    for v in V:
        sd = M.body_object_signed_distance(v, scene.world_vertices, scene.obj.faces)
        res["contact"].append(M.in_contact(sd))
        res["hand_contact"].append(M.in_contact(sd[hand]))
        res["depth_cm"].append(M.interpenetration_depth(None, None, None, signed_distance=sd))
        res["volume_cm3"].append(M.interpenetration_volume(v, faces, scene.world_vertices, scene.obj.faces)
                                 if volume else float("nan"))
    lab = grasp_labels(bm, params, scene.geometry(params.batch_size, bm.device))
    res["accepted"] = [bool(a) for a in lab["accepted"]]
    res["reason"] = [str(r) for r in lab["reason"]]
    res["markers"] = out.markers.cpu().numpy()
    return res


def summarize(per: dict, apd_markers: np.ndarray) -> dict:
    """Means over the samples of one object (+ the APD of `apd_markers` (S, 143, 3))."""
    from saga import metrics as M

    vol = np.asarray(per["volume_cm3"], np.float64)
    return {
        "apd": M.apd(apd_markers) if len(apd_markers) >= 2 else float("nan"),
        "contact_ratio": float(np.mean(per["contact"])),
        "hand_contact_ratio": float(np.mean(per["hand_contact"])),
        "volume_cm3": float(vol.mean()) if np.isfinite(vol).all() else float("nan"),
        "depth_cm": float(np.mean(per["depth_cm"])),
        "accepted_rate": float(np.mean(per["accepted"])),
        "per_sample": {k: [round(float(x), 5) if not isinstance(x, (bool, str)) else x for x in per[k]]
                       for k in ("contact", "hand_contact", "depth_cm", "volume_cm3", "accepted", "reason")},
    }


# --- methods ---------------------------------------------------------------------------------
def _opt_config(steps: tuple, contacts: bool):
    from saga.grasp.optimize import GraspOptConfig

    cfg = GraspOptConfig(steps=steps)
    if not contacts:  # the paper's "w/o opt.": E_fit + E_cont^g only
        cfg.w_cont_o = cfg.w_cont_m = cfg.w_colli_o = cfg.w_colli_b = cfg.w_support = cfg.w_colli_body_o = 0.0
    return cfg


def run_model(bm, lm: LoadedModel, scene: Scene, n: int, seed: int, steps: tuple, prior, volume: bool,
              without: bool = True) -> dict:
    """Sample n grasps, recover bodies without and with GraspPose-Opt, measure both."""
    import torch

    from saga.grasp.optimize import grasp_pose_opt
    from saga.grasp.vae import sample_grasps

    model, kind = lm.model, lm.model.config.kind
    R, c = scene.pose[:3, :3], scene.pose[:3, 3]
    t0, c0 = time.perf_counter(), time.process_time()
    # the model sees the object as it stands in the world (gravity and yaw), centred (as saga.pipeline)
    tau = lm.temperature
    s = sample_grasps(model, scene.gobj.points @ R.T, scene.gobj.normals @ R.T, float(scene.placement.height), n, seed,
                      temperature=tau)
    t_sample, c_sample = time.perf_counter() - t0, time.process_time() - c0
    ct = torch.as_tensor(c, dtype=torch.float32)
    markers = s["markers"].detach().cpu() + ct  # (n, 143, 3) world
    init = None
    if "body_params" in s:  # GrabNet-style: decoded parameters, object-centred -> world
        bp = s["body_params"]
        init = bp.replace(transl=bp.transl + ct.to(bp.transl)).detach().to(bm.device)
    P = scene.gobj.points.shape[0]
    cfg_w = _opt_config(steps, True)
    hand_prior = None
    if kind == "wholegrasp":
        mc, oc, contact_src = s["marker_contact"].cpu(), s["object_contact"].cpu(), "predicted"
    else:  # no contact outputs: E_cont^h with the fixed hand pattern (or no contact term at all)
        mc, oc = torch.zeros(n, 143), torch.zeros(n, P)
        contact_src = "none (no --data for the heuristic prior)"
        if prior is not None:
            hand_prior = torch.as_tensor(prior, dtype=torch.float32)
            cfg_w.heuristic_threshold = heuristic_threshold(prior)
            contact_src = f"heuristic (C_h > {cfg_w.heuristic_threshold:.2f})"
    geom = scene.geometry(n, bm.device)
    dev = bm.device
    t1 = time.perf_counter()
    if init is not None:
        p_wo = init  # GrabNet-style has no refinement step: its bodies as decoded
    elif not without:
        p_wo = None
    else:
        p_wo, _ = grasp_pose_opt(bm, geom, markers.to(dev), torch.zeros(n, 143, device=dev),
                                 torch.zeros(n, P, device=dev), None, _opt_config(steps, False))
    t_fit = time.perf_counter() - t1
    t2, c2 = time.perf_counter(), time.process_time()
    p_w, info = grasp_pose_opt(bm, geom, markers.to(dev), mc.to(dev), oc.to(dev), init, cfg_w, hand_prior=hand_prior)
    t_opt, c_opt = time.perf_counter() - t2, time.process_time() - c2
    m_w = body_metrics(bm, p_w, scene, volume)
    out = {"kind": kind, "weights": lm.path, "contact_source": contact_src, "temperature": tau}
    if p_wo is not None:
        m_wo = body_metrics(bm, p_wo, scene, volume)
        out["without"] = summarize(m_wo, markers.cpu().numpy() if init is None else m_wo["markers"])
    out["with"] = summarize(m_w, m_w["markers"])
    return {
        **out,
        "seconds_per_grasp": (t_sample + t_opt) / n,
        "cpu_seconds_per_grasp": (c_sample + c_opt) / n,  # process CPU time: what an idle core would take
        "timings_s": {"sample": t_sample, "fit_only": t_fit, "grasp_pose_opt": t_opt, "batch": n},
        "marker_err_cm": float(info["marker_err"].mean()) * 100,
        "_sheet": {"params": p_w.detach(), "object_contact": oc.cpu().numpy() if kind == "wholegrasp" else None},
    }


def run_bootstrap(bm, scene: Scene, n: int, seed: int, steps: tuple, volume: bool) -> dict:
    """The bootstrap synthesizer for the same object and placement: n candidates, one batch."""
    from saga.grasp.synthesize import SynthConfig, synthesize_batch

    cfg = SynthConfig(ik_steps=steps[0], close_steps=steps[1], device=str(bm.device))
    rng = np.random.default_rng([seed, zlib.crc32(scene.obj.id.encode()), 1])
    box = scene.support_box()
    t0, c0 = time.perf_counter(), time.process_time()
    params, cands, info = synthesize_batch(bm, scene.gobj, np.repeat(scene.pose[None], n, 0),
                                           None if box is None else np.repeat(box[None], n, 0),
                                           scene.phenotypes[:n], rng, cfg)
    t, cpu = time.perf_counter() - t0, time.process_time() - c0
    m = body_metrics(bm, params, scene, volume)
    valid = info["valid"].cpu().numpy()
    m["accepted"] = [bool(a and v) for a, v in zip(m["accepted"], valid)]
    res = {"kind": "bootstrap", "with": summarize(m, m["markers"]), "seconds_per_grasp": t / n,
           "cpu_seconds_per_grasp": cpu / n,
           "timings_s": {"synthesize": t, "batch": n}, "valid_candidates": int(valid.sum())}
    acc = np.nonzero(m["accepted"])[0]
    # the dataset keeps accepted grasps only: their diversity is what the VAE learned from
    res["apd_accepted"] = float(summarize(m, m["markers"][acc])["apd"]) if len(acc) >= 2 else float("nan")
    res["_sheet"] = {"params": params.detach(), "object_contact": None}
    return res



# --- aggregation ---------------------------------------------------------------------------------
def _rows(results: list[dict]) -> list[tuple[str, str]]:
    """(method, variant) rows in table order."""
    rows, seen = [], set()
    for r in results:
        for name, mr in r["methods"].items():
            for var in ("without", "with"):
                if var in mr and (name, var) not in seen:
                    seen.add((name, var))
                    rows.append((name, var))
    return rows


def _mean(xs) -> float:
    """Mean of the finite values (NaN when none: e.g. volumes skipped with --no-volume)."""
    xs = [float(x) for x in xs if x is not None and np.isfinite(x)]
    return float(np.mean(xs)) if xs else float("nan")


def aggregate(results: list[dict], unseen_only: bool) -> dict:
    """Means over objects of each (method, variant): metrics + seconds per grasp."""
    objs = [r for r in results if r["unseen"] or not unseen_only]
    out: dict = {"objects": list(dict.fromkeys(r["object"] for r in objs))}  # ids once, in order
    for name, var in _rows(objs):
        vals = [r["methods"][name] for r in objs if name in r["methods"]]
        row = {k: _mean([v[var][k] for v in vals]) for k in (*METRICS, "hand_contact_ratio", "accepted_rate")}
        row["seconds_per_grasp"] = float(np.mean([v["seconds_per_grasp"] for v in vals]))
        row["cpu_seconds_per_grasp"] = float(np.mean([v["cpu_seconds_per_grasp"] for v in vals]))
        if name == BOOTSTRAP:
            acc = [v["apd_accepted"] for v in vals if np.isfinite(v["apd_accepted"])]
            row["apd_accepted"] = float(np.mean(acc)) if acc else float("nan")
        out.setdefault(name, {})[var] = row
    return out


def compare_on_unseen(results: list[dict]) -> dict:
    """Each model's w/ opt. figures on the unseen objects beside the paper's WholeGrasp w/ opt.
    (Table 1) and, per unseen object, its APD beside the bootstrap synthesizer's (`apd_by_object`)."""
    unseen = [r for r in results if r["unseen"]]
    if not unseen:
        return {"note": "no unseen object evaluated"}
    agg = aggregate(results, True)
    paper = dict(zip(METRICS, PAPER_TABLE1["WholeGrasp w/ opt."]))
    out = {}
    for name, rows in agg.items():
        if name in ("objects", BOOTSTRAP) or "with" not in rows:
            continue
        w = rows["with"]
        out[name] = {"figures": {k: w[k] for k in METRICS + ("seconds_per_grasp", "cpu_seconds_per_grasp")},
                     "paper": paper, "apd_by_object": apd_by_object(unseen, name)}
    return out


def apd_by_object(results: list[dict], name: str) -> dict:
    """Per object: mean w/ opt. APD of model `name` and of the bootstrap synthesizer over the object's
    placements (the records holding both), and how many placements the model matched or beat it at."""
    out: dict = {}
    for r in results:
        if BOOTSTRAP in r["methods"] and name in r["methods"]:
            a, b = r["methods"][name]["with"]["apd"], r["methods"][BOOTSTRAP]["with"]["apd"]
            o = out.setdefault(r["object"], {"model": [], "bootstrap": []})
            o["model"].append(a)
            o["bootstrap"].append(b)
    return {k: {"model": float(np.mean(v["model"])), "bootstrap": float(np.mean(v["bootstrap"])),
                "placements": len(v["model"]), "wins": int(sum(a >= b for a, b in zip(v["model"], v["bootstrap"])))}
            for k, v in out.items()}


# --- one object, all objects ---------------------------------------------------------------------
@dataclass
class EvalConfig:
    n: int
    seed: int
    height_range: tuple
    opt_steps: tuple
    synth_steps: tuple
    volume: bool
    bootstrap: bool
    without: bool = True
    physics: bool = False
    friction: float = 1.0


def evaluate_object(obj, unseen: bool, models: list[LoadedModel], prior, cfg: EvalConfig, on_method=None):
    """All methods on one object at its placement. -> (record, {method: sheet inputs (numpy)})."""
    import torch

    from saga.body.model import default_body

    bm = default_body("cpu")
    scene = make_scene(obj, cfg.seed, cfg.n, cfg.height_range, unseen)
    rec = {"object": obj.id, "seed": cfg.seed, "source": obj.source, "unseen": unseen,
           "placement": scene.placement.to_json(),
           "methods": {}}
    sheets = {}
    for name in [m.label for m in models] + ([BOOTSTRAP] if cfg.bootstrap else []):
        if on_method is not None:
            on_method(f"{obj.id}: {name}")
        torch.manual_seed(cfg.seed)
        if name == BOOTSTRAP:
            r = run_bootstrap(bm, scene, cfg.n, cfg.seed, cfg.synth_steps, cfg.volume)
        else:
            lm = next(m for m in models if m.label == name)
            r = run_model(bm, lm, scene, cfg.n, cfg.seed, cfg.opt_steps, prior, cfg.volume, cfg.without)
        sh = r.pop("_sheet")
        sheets[name] = {"params": sh["params"].numpy(), "object_contact": sh["object_contact"]}
        if cfg.physics:
            r["physics"] = grasp_physics(bm, sh["params"], scene, cfg.friction)
        rec["methods"][name] = r
        if on_method is not None:
            on_method(None)
    return rec, sheets


def grasp_physics(bm, params, scene: Scene, friction: float) -> dict:
    """The physics tests (synth.physics_eval) on the B grasps of one method: rates and displacement
    distributions over the samples, plus each sample's held flags and status."""
    import torch

    from synth.physics_eval import physics_for_bodies, summarize_physics

    with torch.no_grad():
        V = bm(params, full=True).vertices.cpu().numpy()
    dom = bm.skin_weights.argmax(1).cpu().numpy()
    rows = physics_for_bodies(V, dom, bm.bone_labels, scene.world_vertices, scene.obj.faces,
                              np.asarray(scene.placement.transform, np.float64), "R", friction,
                              ids=list(range(len(V))), object_id=scene.obj.id)
    out = summarize_physics(rows)["all"]
    out["friction"] = float(friction)
    out["per_sample"] = {t: [bool(r[t]["held"]) for r in rows] for t in ("static", "squeeze", "lift")}
    out["per_sample"]["status"] = [r["status"] for r in rows]
    return out


_WORKER: dict = {}


def _init_worker(weights, prior, threads: int, temperature=None) -> None:
    import torch

    torch.set_num_threads(threads)
    _WORKER["models"], _WORKER["prior"] = load_models(weights, temperature=temperature), prior


def _worker_job(obj, unseen: bool, cfg: EvalConfig):
    return evaluate_object(obj, unseen, _WORKER["models"], _WORKER["prior"], cfg)


def evaluate(args, progress=None) -> tuple[dict, dict, dict]:
    """-> (results, sheet inputs per (object, method), objects by id). Raises EvalError on bad input."""
    import torch

    from saga.grasp.dataset import object_split

    if args.n < 2:
        raise EvalError(f"--n must be at least 2 (APD needs two samples), got {args.n}")
    if args.workers < 1:
        raise EvalError(f"--workers must be at least 1, got {args.workers}")
    placements = int(getattr(args, "placements", 1))
    if placements < 1:
        raise EvalError(f"--placements must be at least 1, got {placements}")
    opt_steps = (60, 80, 100) if args.fast else _steps(args.opt_steps, 3, "--opt-steps")
    synth_steps = (50, 40) if args.fast else _steps(args.synth_steps, 2, "--synth-steps")
    try:
        hr = tuple(float(x) for x in args.height_range.split(","))
        assert len(hr) == 2 and 0 < hr[0] <= hr[1]
    except (ValueError, AssertionError):
        raise EvalError(f"--height-range: expected LO,HI in metres, got {args.height_range!r}") from None
    models = load_models(args.weights, temperature=args.temperature)
    train_ids, val_ids = dataset_split(args.data) if args.data is not None else ([], [])
    objects = select_objects(args.objects, args.object, val_ids)
    if not objects:
        raise EvalError("no objects to evaluate")
    # unseen: never trained on (a model record's training objects when it has them, else the id split)
    trained = set()
    for lm in models:
        trained |= set(((lm.meta.get("data") or {}).get("train") or {}).get("objects") or [])
    val_set = set(val_ids)

    def unseen(oid: str) -> bool:
        if trained:
            return oid not in trained
        return oid in val_set or (not val_set and object_split(oid) == "val")

    prior = hand_contact_prior(args.data, train_ids) if args.data is not None else None
    cfg = EvalConfig(args.n, args.seed, hr, opt_steps, synth_steps, not args.no_volume, not args.no_bootstrap,
                     not args.no_without, bool(getattr(args, "physics", False)), float(getattr(args, "friction", 1.0)))
    n_methods = len(models) + int(cfg.bootstrap)
    jobs_in = [(o, seed) for o in objects for seed in range(args.seed, args.seed + placements)]
    bar = progress(total=len(jobs_in) * n_methods) if progress else None
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    by_object: dict = {}
    t_all = time.perf_counter()
    if args.workers == 1:
        def on_method(label):
            if bar is None:
                return
            if label is None:
                bar.update(1)
            else:
                bar.set_postfix_str(label)

        for obj, seed in jobs_in:
            by_object[obj.id, seed] = evaluate_object(obj, unseen(obj.id), models, prior, replace(cfg, seed=seed),
                                                      on_method)
    else:  # objects in parallel processes (one torch thread each); rows keep the object order
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        with ctx.Pool(args.workers, initializer=_init_worker,
                      initargs=(args.weights, prior, max(1, int(args.threads)), args.temperature)) as pool:
            jobs = {(o.id, seed): pool.apply_async(_worker_job, (o, unseen(o.id), replace(cfg, seed=seed)))
                    for o, seed in jobs_in}
            pending = dict(jobs)
            while pending:
                for key, job in list(pending.items()):
                    if job.ready():
                        by_object[key] = job.get()  # re-raises a worker's error here
                        del pending[key]
                        if bar is not None:
                            bar.update(n_methods)
                            bar.set_postfix_str(f"done {key[0]} (seed {key[1]})")
                time.sleep(0.5)
    if bar is not None:
        bar.close()
    results = [by_object[o.id, seed][0] for o, seed in jobs_in]
    # the sheet shows the first placement's samples
    sheets = {(oid, name): sh for (oid, seed), (_, shs) in by_object.items() if seed == args.seed
              for name, sh in shs.items()}
    res = {
        "settings": {"n": args.n, "seed": args.seed, "placements": placements, "height_range": list(hr), "opt_steps": list(opt_steps),
                     "synth_steps": list(synth_steps), "volume": cfg.volume, "without": cfg.without,
                     "physics": cfg.physics, "friction": cfg.friction if cfg.physics else None,
                     "threads": torch.get_num_threads(),
                     "workers": args.workers, "weights": [m.path for m in models],
                     "temperatures": [m.temperature for m in models],
                     "data": None if args.data is None else str(args.data),
                     "objects_from": args.objects, "val_objects": val_ids,
                     "heuristic_prior": None if prior is None else {
                         "what": "right-hand vertex contact rates (within 1 cm) over the training shards",
                         "threshold": (cut := heuristic_threshold(prior)),
                         "vertices_above": int((prior > cut).sum()),
                         "max_rate": float(prior.max())},
                     "machine": f"{platform.machine()} {platform.processor() or ''} torch {torch.__version__}".strip(),
                     "load_average": load, "wall_s": time.perf_counter() - t_all},
        "objects": results,
    }
    res["summary"] = {"unseen": aggregate(results, True), "all": aggregate(results, False)}
    res["comparison"] = compare_on_unseen(results)
    return res, sheets, {o.id: o for o in objects}
