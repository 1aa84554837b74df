"""SAGA end to end: object + placement + start pose -> diverse whole-body grasping motions.

    stage 1  grasp:      WholeGrasp-VAE samples (markers, marker and object contacts)
                         -> GraspPose-Opt -> end pose; or the bootstrap synthesizer
    stage 2  infill:     MotionFill-VAE from the start to the end markers (or linear infill)
             motion_opt: GraspMotion-Opt over all frames at once

Pure torch/numpy: models arrive loaded, objects arrive as arrays; nothing here
reads or writes files.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any, Optional, Sequence

import numpy as np
import torch

from saga.body.model import BodyModel, BodyParams
from saga.body.poses import facing_yaw, start_pose
from saga.grasp.optimize import GraspOptConfig
from saga.grasp.synthesize import SynthConfig
from saga.motion.lift import LiftConfig
from saga.motion_opt import GraspMotionOpt, MotionOptConfig, MotionOptInputs
from saga.objgeom import ObjectGeometry, aabb_sdf


HOLD_SCORE = 12.0  # per physics test held: three outrank the near side (20), nothing outranks acceptance


def _pick_candidates(lab: dict, valid: np.ndarray, n: int, c: int,
                     near: Optional[np.ndarray] = None, drawn: Optional[np.ndarray] = None,
                     holds: Optional[np.ndarray] = None) -> tuple[np.ndarray, dict]:
    """Sample i owns candidate rows i*c..i*c+c-1: keep the accepted one with the least
    interpenetration (depth cm + volume cm^3), else the least bad (in contact, then the least
    interpenetration). near (m,) bool, optional: the candidate's stance is on the start's side of
    the object; among accepted candidates these come first (see `_near_side`).
    drawn (m,) bool, optional (default `valid`): candidates that exist but are not valid (the
    synthesizer's IK left their wrist off the planned grasp) are kept when accepted and no valid
    one is: the reach limit had failed 6 of 22 YCB placements whose unreached grasps pass the
    filter, and 3 of those 4 hold and lift in MuJoCo (docs/benchmarks/naturalness.md).
    holds (m,) int 0-3, optional: the physics tests (static, squeeze, lift) the candidate holds
    (saga.physics.held_tests); among accepted candidates the more held, the better, before the
    near side (a grasp that drops the object is worse than a walk around it).
    lab: saga.grasp.labels.grasp_labels of all rows.
    -> (picked row per sample (n,), info with accepted / reason per sample)."""
    drawn = valid if drawn is None else np.asarray(drawn, bool) | valid
    ok = lab["accepted"] & valid
    spare = lab["accepted"] & drawn & ~valid
    near = np.zeros(len(ok), bool) if near is None else np.asarray(near, bool)
    holds = np.zeros(len(ok)) if holds is None else np.asarray(holds, np.float64)
    score = (ok * 100.0 + spare * 50.0 + (ok | spare) * (near * 20.0 + holds * HOLD_SCORE) + lab["contact"] * 10.0
             - lab["depth_cm"] - lab["volume_cm3"])
    pick = np.array([i * c + int(np.argmax(score[i * c:(i + 1) * c])) for i in range(n)])
    ok = ok | spare
    info = {"accepted": ok[pick].tolist(), "score": score[pick].tolist(),
            "reason": [str(lab["reason"][j]) if drawn[j] else "no_candidate" for j in pick],
            "candidates": c, "accepted_candidates": int(ok.sum()), "near_side": near[pick].tolist()}
    if lab.get("physics") is not None:
        base = score - ok * holds * HOLD_SCORE  # what the pick would be without physics (ok now has spare)
        pick0 = np.array([i * c + int(np.argmax(base[i * c:(i + 1) * c])) for i in range(n)])
        info["physics_held"] = holds[pick].astype(int).tolist()
        info["physics_held_without_selection"] = holds[pick0].astype(int).tolist()
        info["physics_tried"] = [int(ok[i * c:(i + 1) * c].sum()) for i in range(n)]
    return pick, info


def _near_side(bm: BodyModel, params: BodyParams, start_xy, object_xy) -> np.ndarray:
    """(B,) bool: the grasp's pelvis stands on the start's side of the object (the angle at the object
    between start and stance under 90 deg). A stance behind the object makes the 2 s approach walk
    around or through it and its support: half of the YCB run's grasps did, and 6 of its 7 hand
    steps over 5 cm were among them (docs/benchmarks/pipeline.md)."""
    with torch.no_grad():
        j = bm(params).joints[:, bm.joint_index("spine05"), :2].cpu().numpy()
    return _start_side(j, start_xy, object_xy)


def _start_side(xy: np.ndarray, start_xy, object_xy) -> np.ndarray:
    """(B, 2) stance points -> (B,) bool: under 90 deg from the start, seen from the object."""
    o = np.asarray(object_xy, np.float64)[:2]
    return (np.asarray(xy, np.float64) - o) @ (np.asarray(start_xy, np.float64)[:2] - o) > 0.0


_WAIST = ("LFWT", "RFWT", "LBWT", "RBWT")


def _near_side_markers(markers: torch.Tensor, names: Sequence[str], start_xy, object_xy) -> np.ndarray:
    """`_near_side` on sampled grasp markers (B, 143, 3) world (marker `names`), before any body is
    fitted: the pelvis is the mean of the four waist markers (as saga.motion.representation)."""
    pelvis = markers[:, [names.index(k) for k in _WAIST], :2].mean(1).detach().cpu().numpy()
    return _start_side(pelvis, start_xy, object_xy)


def _near_first(near: np.ndarray, n: int, draw: int, c: int) -> np.ndarray:
    """Rows to keep when sample i drew rows i*draw..i*draw+draw-1 and keeps c of them: its near-side
    rows first, in drawing order, then the others. -> (n * c,) indices, sample i owning i*c..i*c+c-1."""
    rows = []
    for i in range(n):
        own = np.arange(i * draw, (i + 1) * draw)
        rows.append(np.concatenate([own[near[own]], own[~near[own]]])[:c])
    return np.concatenate(rows)


def start_body(bm: BodyModel, pose_name: str, phenotype: torch.Tensor, start_xy=(0.0, 0.0),
               start_facing=(0.0, -1.0)) -> BodyParams:
    """The start pose (B=1) as the pipeline places it: soles on the ground at start_xy, facing start_facing."""
    return start_pose(bm, pose_name, phenotype=phenotype.reshape(1, 6), position=start_xy,
                      yaw=facing_yaw(np.asarray(start_facing)))


def motion_cost(markers: torch.Tensor, support_box: np.ndarray) -> float:
    """How far one infilled motion goes into the support, in metres: markers (T, N, 3) world,
    support_box (2, 3) AABB -> the summed per-frame deepest marker inside it."""
    m = markers.detach().cpu().float()
    return float(torch.relu(-aabb_sdf(m, np.asarray(support_box))).max(-1).values.sum())


class GraspFailed(RuntimeError):
    """No grasp of the sample passed the quality filter (see saga.grasp.labels)."""


@dataclass
class PipelineConfig:
    frames: int = 61
    fps: float = 30.0
    grasp_source: str = "vae"  # "vae" or "bootstrap"
    motion_source: str = "vae"  # "vae" or "linear"
    start_pose: str = "relaxed"
    motion_opt: MotionOptConfig = field(default_factory=MotionOptConfig)  # GraspMotion-Opt
    grasp_opt: GraspOptConfig = field(default_factory=GraspOptConfig)  # GraspPose-Opt (grasp_source "vae")
    # the bootstrap synthesizer (grasp_source "bootstrap"); it runs on the body model's device
    grasp_synth: SynthConfig = field(default_factory=SynthConfig)
    contact_threshold: float = 0.01  # body vertex within 1 cm of the object surface counts as contact
    # candidates (VAE samples or bootstrap syntheses) per sample, optimized in one batch; the
    # accepted one with the least interpenetration is kept (a bootstrap batch of 6 takes ~10 s)
    grasp_candidates: int = 6
    grasp_temperature: float = 1.0  # WholeGrasp-VAE prior scale, z ~ N(0, t^2 I) (its weights record says)
    # VAE samples drawn per kept candidate: with prefer_near_side, the candidates whose sampled waist
    # markers stand on the start's side go to GraspPose-Opt first (sampling is ~1 ms a grasp, the fit ~5 s)
    vae_oversample: int = 4
    # after GraspPose-Opt, the synthesizer's last stage (saga.grasp.synthesize.finish_pose): the face
    # turns to the object and the free arm hangs, the grasp unchanged. The shipped WholeGrasp-VAE's
    # training grasps predate that stage: without it its end poses looked 22-121 deg away from the object
    # (out of the egocentric view) with the left upper arm 39-75 deg out (8 built-in sequences; with it
    # 8-15 and 8-23 deg, the synthesizer's 5-15 and 1-18)
    vae_finish: bool = True
    require_accepted_grasp: bool = True  # a sample whose grasp fails the quality filter fails (not silently kept)
    # stances on the start's side of the object first: the synthesizer draws them, and among accepted
    # candidates they are kept (see _near_side)
    prefer_near_side: bool = True
    # MotionFill-VAE draws per sample when there is a support; the one least into it is kept (0.05 s each)
    motion_candidates: int = 8
    # an optimized motion whose body goes deeper than this into the support (GraspMotion-Opt's support
    # term can lose to the marker fit: a hanging forearm 6.4 cm through a pedestal while the body
    # turned) is infilled again from fresh draws and re-optimized, up to support_retries times; the
    # motion least into the support is kept (each retry costs one GraspMotion-Opt run)
    support_retry_cm: float = 2.0
    support_retries: int = 2
    # seeds of the extra MotionFill-VAE draws: draw j of sample i uses seed + i + infill_seed_stride * j,
    # support retry r seed + i + retry_seed_stride * r (primes, so no two draws of a batch share a seed)
    infill_seed_stride: int = 7919
    retry_seed_stride: int = 104729
    # after the grasp the hand lifts the object (saga.motion.lift); seconds 0: the sequence ends at the grasp
    lift: LiftConfig = field(default_factory=LiftConfig)
    # the accepted grasp candidates are put through the MuJoCo static, squeeze and lift tests
    # (saga.physics, ~0.3 s each; needs PipelineInputs.convex_parts) and the one that holds the most
    # is kept, as DexGraspNet filters its grasps in simulation
    physics_select: bool = True
    # with physics_select, a sample whose kept grasp does not hold in two of the three tests draws
    # grasp_candidates more, up to this many rounds in all; the best by the same ranking is kept
    grasp_rounds: int = 2

    @classmethod
    def fast(cls, **overrides) -> "PipelineConfig":
        """Reduced optimizer steps and one grasp candidate, kept even when the quality filter rejects
        it (tests and previews); `overrides` set any other field."""
        return cls(**{"motion_opt": MotionOptConfig.fast(), "grasp_opt": GraspOptConfig(steps=(60, 80, 100)),
                      "grasp_synth": SynthConfig(ik_steps=50, close_steps=40), "grasp_candidates": 1,
                      "require_accepted_grasp": False, **overrides})


@dataclass
class PipelineInputs:
    object_id: str
    points: np.ndarray  # (2048, 3) object canonical frame (centred)
    normals: np.ndarray  # (2048, 3)
    sdf: Any  # object-frame signed distance, negative inside: an SDFGrid or any callable (B, N, 3) -> (B, N)
    pose: np.ndarray  # (4, 4) object canonical -> world
    height: float  # object centre above the ground (m)
    support_box: Optional[np.ndarray] = None  # (2, 3) world AABB of the support, or None
    start_xy: tuple[float, float] = (0.0, 0.0)
    start_facing: tuple[float, float] = (0.0, -1.0)
    phenotypes: Optional[np.ndarray] = None  # (n, 6) body shapes for the bootstrap synthesizer
    grasp_object: Any = None  # saga.grasp.synthesize.GraspObject, for the bootstrap synthesizer
    mesh_vertices: Optional[np.ndarray] = None  # (Vo, 3) object mesh, canonical frame: whole-body volume check
    mesh_faces: Optional[np.ndarray] = None  # (Fo, 3)
    # convex parts of the mesh [(Ni, 3)], canonical frame: with PipelineConfig.physics_select, the
    # candidates are tried in MuJoCo (saga.physics) and those that hold are preferred
    convex_parts: Optional[list] = None

    def geometry(self, n: int = 1, device="cpu") -> ObjectGeometry:
        """The object at this placement, n times: GraspPose-Opt's batch (n samples) or GraspMotion-Opt's
        one placement (n = 1): world points/normals, SDF through the pose, support box."""
        poses = np.repeat(np.asarray(self.pose, np.float32)[None], n, 0)
        boxes = None if self.support_box is None else np.repeat(np.asarray(self.support_box)[None], n, 0)
        return ObjectGeometry.from_object(self.points, self.normals, self.sdf, poses, boxes, device=device,
                                          height=self.height)


@dataclass
class SampleResult:
    params: dict[str, np.ndarray]  # BodyParams fields, each (T, ...)
    vertices: np.ndarray  # (T, V, 3) float32
    joints: np.ndarray  # (T, J, 3)
    bone_poses: np.ndarray  # (T, J, 4, 4)
    markers: np.ndarray  # (T, 143, 3) grasp marker set on the recovered body
    motion_markers: np.ndarray  # (T, 79, 3) infilled target markers (before GraspMotion-Opt)
    marker_contact: np.ndarray  # (143,) probabilities from stage 1
    object_contact: np.ndarray  # (2048,) probabilities on the object points
    body_contact: np.ndarray  # (T, V) float16 geometric contact probability per body vertex
    foot_contact: np.ndarray  # (T, 4) [l_heel, l_toe, r_heel, r_toe]
    quality: dict[str, float]
    timings: dict[str, float]
    info: dict[str, Any] = field(default_factory=dict)
    grasp_frame: int = -1  # index of the grasp frame (the approach's last; frames after it lift the object)
    object_motion: Optional[np.ndarray] = None  # (T, 4, 4) world motion of the object from its placement (a lift)


class Pipeline:
    """Holds the body model, the learned models and the vertex/marker sets."""

    def __init__(self, bm: BodyModel, grasp_model=None, motion_model=None, pose_prior=None,
                 config: Optional[PipelineConfig] = None):
        from saga.body.markers import load_marker_set, load_vertex_sets

        self.bm = bm
        self.cfg = config or PipelineConfig()
        self.grasp_model = grasp_model
        self.motion_model = motion_model
        self.prior = pose_prior
        self.grasp_markers = load_marker_set("grasp143")
        self.motion_markers = load_marker_set("motion79")
        self.vsets_np = {k: np.asarray(v) for k, v in load_vertex_sets().items()}
        self.vsets = {k: torch.as_tensor(v, dtype=torch.long) for k, v in self.vsets_np.items()}
        if self.cfg.grasp_source == "vae" and grasp_model is None:
            raise ValueError("grasp_source='vae' needs a WholeGrasp-VAE (grasp_model)")
        if self.cfg.motion_source == "vae" and motion_model is None:
            raise ValueError("motion_source='vae' needs a MotionFill-VAE (motion_model)")

    # ------------------------------------------------------------------ stage 1
    def grasp(self, inp: PipelineInputs, n: int, seed: int) -> tuple[BodyParams, np.ndarray, np.ndarray, dict]:
        """-> end poses (n), marker contacts (n, 143), object contacts (n, 2048), timings."""
        t = {}
        t0 = time.perf_counter()
        if self.cfg.grasp_source == "vae":
            from saga.grasp.labels import grasp_labels
            from saga.grasp.optimize import grasp_pose_opt
            from saga.grasp.vae import sample_grasps

            # rejection sampling as the bootstrap branch: c VAE samples per sample, all optimized
            # in one batch, the best by the quality filter kept
            c = max(1, self.cfg.grasp_candidates)
            m = n * c
            R, ctr = inp.pose[:3, :3], inp.pose[:3, 3]
            # the VAE sees the object as it stands in the world (gravity and yaw), centred
            draw = c * max(1, self.cfg.vae_oversample) if self.cfg.prefer_near_side else c
            s = sample_grasps(self.grasp_model, inp.points @ R.T, inp.normals @ R.T, float(inp.height), n * draw,
                              seed, temperature=self.cfg.grasp_temperature)
            ctr_t = torch.as_tensor(ctr, dtype=torch.float32, device=s["markers"].device)
            if draw > c:  # a stance behind the object makes the approach walk through its support
                keep = torch.as_tensor(_near_first(
                    _near_side_markers(s["markers"] + ctr_t,
                                       self.grasp_markers.names, inp.start_xy, ctr),
                    n, draw, c))
                s = {k: v[keep] if torch.is_tensor(v) else v.index(keep) for k, v in s.items()}
            t["grasp"] = time.perf_counter() - t0
            markers = torch.as_tensor(s["markers"], dtype=torch.float32) + ctr_t
            mc = torch.as_tensor(s["marker_contact"], dtype=torch.float32)
            oc = torch.as_tensor(s["object_contact"], dtype=torch.float32)
            t1 = time.perf_counter()
            geom = inp.geometry(m, self.bm.device)
            params, info = grasp_pose_opt(self.bm, geom, markers.to(self.bm.device), mc.to(self.bm.device),
                                          oc.to(self.bm.device), None, self.cfg.grasp_opt)
            if self.cfg.vae_finish:
                from saga.grasp.synthesize import finish_pose

                params = finish_pose(self.bm, params, geom)
            lab = grasp_labels(self.bm, params, geom, keep_vertices=True)
            verts = lab.pop("vertices")
            self._check_body_volume(lab, verts, inp, np.ones(m, bool))
            near = _near_side(self.bm, params, inp.start_xy, ctr) if self.cfg.prefer_near_side else None
            holds = self._physics_holds(lab, verts, inp, np.ones(m, bool), c, t)
            pick, gi = _pick_candidates(lab, np.ones(m, bool), n, c, near, holds=holds)
            t["grasp_opt"] = time.perf_counter() - t1
            sel = torch.as_tensor(pick, dtype=torch.long)
            gi["kind"] = ["vae"] * n
            return (params.index(sel).detach(), mc.cpu().numpy()[pick], oc.cpu().numpy()[pick],
                    {"timings": t, "info": gi})
        if self.cfg.grasp_source == "bootstrap":
            if inp.grasp_object is None or inp.phenotypes is None:
                raise ValueError("grasp_source='bootstrap' needs PipelineInputs.grasp_object and .phenotypes")
            c = max(1, self.cfg.grasp_candidates)
            rng = np.random.default_rng(seed)
            params, mc, oc, gi = self._bootstrap_round(inp, np.arange(n), c, rng, t)
            gi["rounds"] = [1] * n
            t["grasp"] = 0.0
            rounds = self.cfg.grasp_rounds if "physics_held" in gi else 1
            for r in range(1, rounds):
                # samples without an accepted grasp that holds in two of the physics tests draw again
                need = [i for i in range(n) if not (gi["accepted"][i] and gi["physics_held"][i] >= 2)]
                if not need:
                    break
                p2, mc2, oc2, g2 = self._bootstrap_round(inp, np.asarray(need), c, rng, t)
                rows = []
                for k, i in enumerate(need):
                    gi["physics_tried"][i] += g2["physics_tried"][k]
                    gi["rounds"][i] = r + 1
                    if g2["score"][k] > gi["score"][i]:
                        rows.append((i, k))
                        for key in ("accepted", "reason", "near_side", "kind", "physics_held", "score"):
                            gi[key][i] = g2[key][k]
                if rows:  # row i of the kept grasps becomes row k of this round's
                    sel = torch.arange(n)
                    for i, k in rows:
                        sel[i] = n + k
                        mc[i], oc[i] = mc2[k], oc2[k]
                    params = BodyParams.cat([params, p2]).index(sel)
                gi["accepted_candidates"] += g2["accepted_candidates"]
            t["grasp_opt"] = time.perf_counter() - t0
            return params.detach(), mc, oc, {"timings": t, "info": gi}
        raise ValueError(f"unknown grasp_source {self.cfg.grasp_source!r} (vae, bootstrap)")

    def _bootstrap_round(self, inp: PipelineInputs, samples: np.ndarray, c: int, rng: np.random.Generator,
                         t: dict) -> tuple[BodyParams, np.ndarray, np.ndarray, dict]:
        """c bootstrap candidates for each of the given samples (indices into inp.phenotypes), in one
        batch, and the pick among them (_pick_candidates). -> (BodyParams (k,), marker contacts
        (k, 143), object contacts (k, 2048), pick info with per-sample lists); adds t["physics"]."""
        from saga.grasp.labels import grasp_labels
        from saga.grasp.synthesize import synthesize_batch

        k = len(samples)
        m = k * c
        cfg = replace(self.cfg.grasp_synth, device=str(self.bm.device))
        poses = np.repeat(np.asarray(inp.pose, np.float32)[None], m, 0)
        boxes = None if inp.support_box is None else np.repeat(np.asarray(inp.support_box)[None], m, 0)
        # sample j owns rows j*c..j*c+c-1
        phen = np.repeat(np.asarray(inp.phenotypes, np.float32)[np.asarray(samples)], c, 0)
        near_xy = np.asarray(inp.start_xy, np.float64) if self.cfg.prefer_near_side else None
        params, cands, info = synthesize_batch(self.bm, inp.grasp_object, poses, boxes, phen, rng, cfg, near_xy)
        lab = grasp_labels(self.bm, params, info["geom"], keep_vertices=True)
        valid = info["valid"].cpu().numpy()
        drawn = np.array([x is not None for x in cands])
        verts = lab.pop("vertices")
        self._check_body_volume(lab, verts, inp, drawn)
        near = _near_side(self.bm, params, inp.start_xy, inp.pose[:2, 3]) if self.cfg.prefer_near_side else None
        holds = self._physics_holds(lab, verts, inp, drawn, c, t)
        pick, gi = _pick_candidates(lab, valid, k, c, near, drawn, holds)
        gi["kind"] = [None if cands[j] is None else cands[j].kind for j in pick]
        sel = torch.as_tensor(pick, dtype=torch.long)
        return (params.index(sel).detach(), lab["marker_contact"][pick].astype(np.float32),
                lab["object_contact"][pick].astype(np.float32), gi)

    def _physics_holds(self, lab: dict, vertices: np.ndarray, inp: PipelineInputs, drawn: np.ndarray, c: int,
                       timings: dict) -> Optional[np.ndarray]:
        """(m,) int: the physics tests each accepted candidate holds (saga.physics.held_tests, 0-3),
        0 for the others; None without physics_select, convex parts or a choice (c candidates per
        sample). The right hand grasps (a left-hand run grasps in the mirrored world).
        vertices (m, V, 3). Adds the seconds to timings["physics"]."""
        if not self.cfg.physics_select or not inp.convex_parts or inp.mesh_vertices is None or c <= 1:
            return None  # off, no parts, or one candidate per sample: nothing to choose between
        from saga.physics import held_tests, placed_object, simulate_body_grasp

        t0 = time.perf_counter()
        try:
            parts, mp = placed_object(inp.convex_parts, inp.mesh_vertices, inp.mesh_faces, inp.pose)
        except ValueError:  # no usable mass properties: nothing to simulate
            return None
        dom = self.bm.skin_weights.argmax(1).cpu().numpy()
        holds = np.zeros(len(lab["accepted"]), np.int64)
        for j in np.flatnonzero(lab["accepted"] & drawn):
            res = simulate_body_grasp(np.asarray(vertices[j], np.float64), dom, self.bm.bone_labels, parts, mp, "R")
            holds[j] = held_tests(res)
        lab["physics"] = holds
        timings["physics"] = timings.get("physics", 0.0) + time.perf_counter() - t0
        return holds

    def _check_body_volume(self, lab: dict, vertices: np.ndarray, inp: PipelineInputs, valid: np.ndarray) -> None:
        """The filter's volume is the right hand's; `synth eval` (as the paper) measures the whole
        body's. For the candidates that pass the filter, body ∩ object is measured exactly (mesh
        boolean, saga.metrics) and replaces the volume when larger; over MAX_VOLUME the candidate
        is rejected (a built-in plate grasp passed at 2.3 cm³, most of it in the forearm).
        vertices: (B, V, 3) the candidates' body meshes, as grasp_labels evaluated them.
        Edits lab in place; a no-op without inp.mesh_vertices."""
        if inp.mesh_vertices is None or inp.mesh_faces is None:
            return
        from saga.grasp.labels import MAX_VOLUME
        from saga.metrics import interpenetration_volume

        idx = np.flatnonzero(lab["accepted"] & valid)
        if not len(idx):
            return
        pose = np.asarray(inp.pose, np.float64)
        ov = np.asarray(inp.mesh_vertices, np.float64) @ pose[:3, :3].T + pose[:3, 3]
        V = vertices[idx]
        faces = self.bm.faces.cpu().numpy()
        lab["body_volume_cm3"] = np.zeros(len(lab["accepted"]))
        for k, j in enumerate(idx):
            # exact for watertight meshes (0.04 s); an open mesh falls back to voxels, at 2 mm
            # (2.4 s for a 16 cm overlap, 1 mm took 20 s per candidate)
            vol = interpenetration_volume(V[k], faces, ov, inp.mesh_faces, pitch=0.002)
            lab["body_volume_cm3"][j] = vol
            lab["volume_cm3"][j] = max(float(lab["volume_cm3"][j]), vol)
            if vol > MAX_VOLUME:
                lab["accepted"][j] = False
                lab["reason"][j] = "penetration_volume"

    # ------------------------------------------------------------------ stage 2
    def infill(self, start: BodyParams, end: BodyParams, n: int, seed: int,
               support_box: Optional[np.ndarray] = None) -> tuple[torch.Tensor, torch.Tensor]:
        """start (1), end (n) -> markers (n, T, 79, 3) world and foot contacts (n, T, 4).

        With MotionFill-VAE and a support box (2, 3), `motion_candidates` motions are drawn (n = 1)
        and the one whose markers go least into the support is kept: GraspMotion-Opt can push a
        limb out of it locally but not route it around (an arm through a pillar came out with a
        9.7 cm hand jump)."""
        T = self.cfg.frames
        ids = torch.as_tensor(self.motion_markers.vertex_ids)
        with torch.no_grad():
            m0 = self.bm(start, marker_ids=ids).markers[0]
            mT = self.bm(end, marker_ids=ids).markers
        if self.cfg.motion_source == "linear":
            from saga.motion.linear import linear_infill
            from saga.motion.representation import marker_layout

            # [l_heel, l_toe, r_heel, r_toe] motion79 indices: the contacts come from their speed
            foot = torch.as_tensor(marker_layout()["feet"], dtype=torch.long)
            outs = [linear_infill(m0, mT[i], T, foot, self.cfg.fps) for i in range(n)]
            return torch.stack([o["markers"] for o in outs]), torch.stack([o["foot_contact"] for o in outs])
        if self.cfg.motion_source == "vae":
            from saga.motion.motionfill import infill_world

            k = self.cfg.motion_candidates if support_box is not None and n == 1 else 1
            stride = self.cfg.infill_seed_stride
            outs = [infill_world(self.motion_model, self.bm, start, end, m0, mT, T=T, seed=seed + stride * j)
                    for j in range(k)]
            if k > 1:
                cost = [motion_cost(o["markers"][0], support_box) for o in outs]
                best = int(np.argmin(cost))  # ties (all clear) keep the first draw
                outs = [outs[best]]
            return outs[0]["markers"], outs[0]["foot_contact"]
        raise ValueError(f"unknown motion_source {self.cfg.motion_source!r} (vae, linear)")

    # ------------------------------------------------------------------ all
    def run(self, inp: PipelineInputs, n: int = 1, seed: int = 0, hand: str = "right") -> list:
        """-> one SampleResult per sample, or a GraspFailed in its place (the others go on).

        hand "left": the right-hand pipeline runs in the world mirrored in the vertical plane through
        the start position (x = start x; saga.mirror) and every result is mirrored back, so the left
        hand grasps with the same synthesizer, optimizers and checks."""
        if hand == "right":
            return self._run(inp, n, seed)
        if hand != "left":
            raise ValueError(f"hand {hand!r}: expected 'right' or 'left'")
        from saga.mirror import mirror_grasp_object, mirror_inputs

        x0 = float(inp.start_xy[0])
        gobj = None if inp.grasp_object is None else mirror_grasp_object(inp.grasp_object)
        out = self._run(mirror_inputs(inp, x0, gobj), n, seed)
        world = inp.geometry(1, self.bm.device)
        return [r if isinstance(r, Exception) else self._mirror_result(r, world, x0) for r in out]

    def _mirror_result(self, r: SampleResult, world: ObjectGeometry, x0: float) -> SampleResult:
        """A result of the mirrored world seen in the real one: bodies, targets and labels mirrored,
        the geometric checks redone against the real object."""
        from saga.mirror import BodyMirror, mirror_points, mirror_rigid

        if getattr(self, "_mirror", None) is None:
            self._mirror = BodyMirror(self.bm)
        M = self._mirror
        params = M.params(BodyParams.from_numpy(r.params, device=self.bm.device), x0)
        target = mirror_points(r.motion_markers, x0)[:, M.marker_perm(self.motion_markers.vertex_ids)]
        mc = r.marker_contact[M.marker_perm(self.grasp_markers.vertex_ids)]
        fc = r.foot_contact[:, [2, 3, 0, 1]]  # [l_heel, l_toe, r_heel, r_toe]
        motion = None if r.object_motion is None else mirror_rigid(r.object_motion, x0)
        out = self._finish(world, params, torch.as_tensor(target), mc, r.object_contact, torch.as_tensor(fc),
                           object_motion=motion, grasp_frame=r.grasp_frame)
        out.quality = {**r.quality, **out.quality}  # the geometric checks redone, the others (support depth) kept
        out.timings, out.info, out.grasp_frame, out.object_motion = r.timings, r.info, r.grasp_frame, motion
        return out

    def _run(self, inp: PipelineInputs, n: int, seed: int) -> list:
        if self.cfg.grasp_source == "bootstrap" and inp.grasp_object is not None:
            from saga.grasp.synthesize import one_hand_problem

            why = one_hand_problem(inp.grasp_object)
            if why:
                return [GraspFailed(why) for _ in range(n)]
        torch.manual_seed(seed)
        bm = self.bm
        timings: dict[str, float] = {}
        end, mc, oc, g = self.grasp(inp, n, seed)
        timings.update(g["timings"])
        gi = g["info"] if isinstance(g["info"], dict) else {}
        accepted = gi.get("accepted", [True] * n)
        t0 = time.perf_counter()
        # the start pose shares the grasp's body shape; it faces the object from the start position
        world = inp.geometry(1, bm.device)
        markers_all, contacts_all = [], []
        starts = [start_body(bm, self.cfg.start_pose, end.phenotype[i:i + 1].detach(), inp.start_xy, inp.start_facing)
                  for i in range(n)]
        for i in range(n):
            m, c = self.infill(starts[i], end.index(slice(i, i + 1)), 1, seed + i, inp.support_box)
            markers_all.append(m[0])
            contacts_all.append(c[0])
        timings["infill"] = time.perf_counter() - t0
        results = []
        opt = GraspMotionOpt(bm, self.cfg.motion_opt, self.prior)
        for i in range(n):
            if self.cfg.require_accepted_grasp and not accepted[i]:
                results.append(GraspFailed(f"no acceptable grasp of {inp.object_id} at this placement "
                                           f"({gi.get('candidates', 1)} candidates; best rejected as "
                                           f"{gi.get('reason', ['?'] * n)[i]})"))
                continue
            t1 = time.perf_counter()
            mi = MotionOptInputs(markers=markers_all[i], marker_ids=torch.as_tensor(self.motion_markers.vertex_ids),
                                 foot_contact=contacts_all[i], start=starts[i], end=end.index(slice(i, i + 1)).detach(),
                                 obj=world, object_contact=torch.as_tensor(oc[i]), vertex_sets=self.vsets,
                                 fps=self.cfg.fps)
            params, info = opt.run(mi)
            res = self._finish(world, params, markers_all[i], mc[i], oc[i], contacts_all[i])
            depth = support_depth(res.vertices, inp.support_box)
            retries = 0
            while (self.cfg.motion_source == "vae" and depth * 100 > self.cfg.support_retry_cm
                   and retries < self.cfg.support_retries):
                retries += 1
                m2, c2 = self.infill(starts[i], end.index(slice(i, i + 1)), 1,
                                     seed + i + self.cfg.retry_seed_stride * retries, inp.support_box)
                p2, info2 = opt.run(replace(mi, markers=m2[0], foot_contact=c2[0]))
                res2 = self._finish(world, p2, m2[0], mc[i], oc[i], c2[0])
                d2 = support_depth(res2.vertices, inp.support_box)
                if d2 < depth:
                    res, info, depth, params = res2, info2, d2, p2
            t_mo = time.perf_counter() - t1
            lift_info = None
            if self.cfg.lift.seconds > 0:
                t2 = time.perf_counter()
                res, lift_info = self._lift(world, params, res, mc[i], oc[i])
                timings_lift = time.perf_counter() - t2
            res.timings = {**{k: v / n for k, v in timings.items()}, "motion_opt": t_mo}
            if lift_info is not None:
                res.timings["lift"] = timings_lift
            res.info = {"motion_opt": info, "grasp": gi, "support_retries": retries}
            if lift_info is not None:
                res.info["lift"] = lift_info
            if inp.support_box is not None:
                res.quality["support_depth_cm"] = float(depth * 100)
            if "accepted" in gi:
                res.quality["grasp_accepted"] = float(gi["accepted"][i])
            if "near_side" in gi:  # the stance is on the start's side of the object
                res.quality["grasp_near_side"] = float(gi["near_side"][i])
            results.append(res)
        return results

    def _lift(self, world: ObjectGeometry, params: BodyParams, res: SampleResult, mc, oc):
        """res (T frames, ending at the grasp) followed by the lift frames (saga.motion.lift): the
        object moves with the hand, the body's own motion markers stand for the infill's, the feet
        stay planted. -> (SampleResult with T + L frames, the lift's info)."""
        from saga.motion.lift import lift_motion

        T = params.batch_size
        last = params.index(slice(T - 1, T)).detach()
        lp, hand_motion, info = lift_motion(self.bm, last, self.vsets["right_hand"], self.cfg.fps, self.cfg.lift)
        motion = np.concatenate([np.repeat(np.eye(4)[None], T, 0), hand_motion])
        with torch.no_grad():
            m79 = self.bm(lp, marker_ids=torch.as_tensor(self.motion_markers.vertex_ids)).markers
        target = torch.cat([torch.as_tensor(res.motion_markers), m79.cpu()])
        fc = torch.as_tensor(res.foot_contact)
        fc = torch.cat([fc, fc[-1:].expand(len(hand_motion), -1)])
        out = self._finish(world, BodyParams.cat([params.detach(), lp]), target, mc, oc, fc, object_motion=motion,
                           grasp_frame=T - 1)
        out.grasp_frame, out.object_motion = T - 1, motion
        return out, {**info, "seconds": self.cfg.lift.seconds, "height_m": self.cfg.lift.height}

    @torch.no_grad()
    def _finish(self, world: ObjectGeometry, params: BodyParams, target, mc, oc, foot_contact,
                object_motion: Optional[np.ndarray] = None, grasp_frame: int = -1) -> SampleResult:
        """object_motion: (T, 4, 4) the object's world motion from its placement per frame (a lift):
        the body's distances are taken to the moved object; grasp_frame: the frame the grasp checks judge."""
        bm = self.bm
        out = bm(params, full=True, marker_ids=torch.as_tensor(self.grasp_markers.vertex_ids))
        v = out.vertices
        if object_motion is None:
            sd = world.query(v)  # (T, V)
        else:  # the body in the object's placement frame of each frame: v' = M^-1 v
            Mi = torch.as_tensor(np.linalg.inv(object_motion), dtype=v.dtype, device=v.device)
            sd = world.query(torch.einsum("tij,tvj->tvi", Mi[:, :3, :3], v) + Mi[:, None, :3, 3])
        body_contact = (1 - sd.clamp(min=0) / (2 * self.cfg.contact_threshold)).clamp(0, 1)
        q = quality(v, sd, self.vsets, self.cfg.contact_threshold, grasp_frame)
        return SampleResult(
            params=params.numpy(), vertices=v.cpu().numpy().astype(np.float32), joints=out.joints.cpu().numpy(),
            bone_poses=out.bone_poses.cpu().numpy(), markers=out.markers.cpu().numpy(),
            motion_markers=target.detach().cpu().numpy().astype(np.float32),
            marker_contact=np.asarray(mc, np.float32), object_contact=np.asarray(oc, np.float32),
            body_contact=body_contact.cpu().numpy().astype(np.float16),
            foot_contact=foot_contact.detach().cpu().numpy().astype(np.float32), quality=q, timings={})


def support_depth(vertices: np.ndarray, support_box: Optional[np.ndarray]) -> float:
    """Deepest body vertex inside the support's box over all frames, m (0 without a support), as
    `synth eval` measures it (saga.metrics.support_penetration; the box's two corners span it).
    vertices (T, V, 3), support_box (2, 3) world AABB."""
    if support_box is None:
        return 0.0
    from saga.metrics import support_penetration

    return support_penetration(vertices, np.asarray(support_box, np.float64))["support_depth_cm"] / 100.0


def quality(v: torch.Tensor, sd: torch.Tensor, vsets: dict, contact_threshold: float,
            grasp_frame: int = -1) -> dict[str, float]:
    """Cheap per-sequence checks (the full metrics are saga.metrics / synth eval).

    v (T, V, 3) vertices, sd (T, V) signed distance to the object; the last_* checks are those of
    the grasp frame, the lift_* ones (when frames follow it: a lift) those of the last frame."""
    hand = torch.cat([vsets["right_hand"], vsets["left_hand"]])
    feet = torch.cat([vsets["left_foot"], vsets["right_foot"]])
    g = grasp_frame % v.shape[0]
    last = sd[g]
    jumps = (v[1:, hand] - v[:-1, hand]).norm(dim=-1).max()
    out = {
        "last_contact": float((last < contact_threshold).any()),
        "last_penetration_cm": float((-last).clamp(min=0).max() * 100),
        "last_feet_height_cm": float(v[g, feet, 2].min().abs() * 100),
        "max_hand_step_cm": float(jumps * 100),
        "min_body_z_cm": float(v[..., 2].min() * 100),
    }
    if g < v.shape[0] - 1:
        out["lift_contact"] = float((sd[-1] < contact_threshold).any())
        out["lift_penetration_cm"] = float((-sd[-1]).clamp(min=0).max() * 100)
    return out
