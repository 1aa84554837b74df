"""Does the grasp hold? Physical grasp-stability tests in MuJoCo.

The simulation-displacement protocol of hand-object grasp work (ObMan, Hasson et al. CVPR 2019;
GraspTTA, Jiang et al. ICCV 2021) with the squeeze of DexGraspNet's simulation test (Wang et al.
ICRA 2023; BODex, Chen et al. ICRA 2025). At the grasp pose:

  - the grasping hand and forearm are one convex hull per bone (`hand_hulls`), moved
    kinematically: each hull is a heavy gravity-compensated free body welded to a mocap
    target that follows the prescribed motion. (A bare mocap body has no velocity in
    MuJoCo's contact equations, so its friction would resist the object's motion in the world
    rather than relative to the hand: a pinched object would stay behind when the hand lifts.
    The weld makes the hull's velocity real while it still follows the target to ~0.1 mm);
  - the object is a free body whose collision geometry is the given convex parts (an
    approximate convex decomposition of its mesh), with the mass, centre of mass and inertia
    given (`mass_properties`: uniform density, capped mass);
  - nothing else: the support the object stood on is gone, gravity is on.

Tests (`simulate_grasp`), each from the same start:
  static   the hulls stay where they are for `hold_s`;
  squeeze  every finger-bone hull moves `squeeze_m` towards its nearest object point over the
           first `squeeze_s` (smoothly), then stays, until `hold_s`;
  lift     continues the squeeze run: the whole hand rises `lift_m` over `lift_s`.
Held (static, squeeze) = the object's centre of mass moved at most `max_displacement_m` and it
still touches the hand (some hull within `touch_m`). Lift held = at the top the object is within
`max_displacement_m` of where it would be had it moved rigidly with the hand from the start (its
start + the lift), and still touches the hand.

Each test reports a status: "ok", "exploded" (NaN state, a solver instability, or the object
flung: faster than free fall plus `max_extra_speed`, typically by a deep initial overlap) or
"error"; a test that is not "ok" does not hold. Units: metres, seconds, kilograms; z up.
mujoco and trimesh are imported inside the functions that use them.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Optional, Sequence

import numpy as np

__all__ = ["PhysicsConfig", "mass_properties", "simulate_grasp", "hand_hulls", "cosine_ramp", "grasp_bones",
           "placed_object", "simulate_body_grasp", "held_tests"]

GRAVITY = 9.81
DENSITY = 500.0  # kg/m^3: about the mean of household objects (YCB can 0.55 kg, Rubik's cube 0.09 kg here)
MAX_MASS = 1.0  # kg: a one-hand grasp; a denser or bigger object is made lighter, not left out
FOREARM_BONES = ("lowerarm01", "lowerarm02")
HAND_GROUP, OBJECT_GROUP = 2, 1  # contype/conaffinity bits: hulls collide with the object only


@dataclass(frozen=True)
class PhysicsConfig:
    friction: float = 1.0  # sliding friction coefficient (hand and object alike)
    torsional_patch_m: float = 0.005  # torsional friction = friction x this (a ~5 mm contact patch)
    timestep: float = 0.002
    contact_timeconst: float = 0.004  # contact solref time constant (MuJoCo's floor is 2 x timestep)
    hold_s: float = 1.0
    squeeze_m: float = 0.002
    squeeze_s: float = 0.1
    lift_m: float = 0.10
    lift_s: float = 0.5
    max_displacement_m: float = 0.02
    touch_m: float = 0.002
    max_extra_speed: float = 2.0  # m/s above the free-fall speed g t: faster means flung
    max_angular_speed: float = 200.0  # rad/s
    hull_mass: float = 5.0  # kg per hand hull: heavy, so the object hardly pushes the hand off its target
    weld_timeconst: float = 0.004
    impratio: float = 10.0  # friction-to-normal impedance ratio: less creep of held objects (MuJoCo's advice)


def mass_properties(vertices: np.ndarray, faces: np.ndarray, density: float = 500.0, max_mass: float = 1.0,
                    parts: Optional[Sequence[np.ndarray]] = None) -> dict:
    """Mass, centre of mass and inertia of a solid of uniform `density` (kg/m^3) bounded by the
    mesh vertices (V, 3), faces (F, 3) (metres), its mass capped at `max_mass` (kg; the density is
    then lowered, so the centre of mass stays and the inertia scales with the mass).
    A mesh that is not watertight (or has no positive volume) has no trustworthy volume integral:
    the union of `parts` (list of (Ni, 3) convex point sets, overlaps counted twice) is used then.
    -> {mass (kg), com (3,), inertia (3, 3) about the com in the mesh frame, volume (m^3),
        source: "mesh" | "convex parts", capped: bool}. Raises ValueError when neither works."""
    import trimesh

    mesh = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), process=False)
    if mesh.is_watertight and mesh.volume > 1e-9:
        vol, com = float(mesh.volume), np.asarray(mesh.center_mass, np.float64)
        inertia = np.asarray(mesh.moment_inertia, np.float64)  # unit density, about com
        source = "mesh"
    elif parts:
        hulls = [trimesh.Trimesh(np.asarray(p, np.float64)).convex_hull for p in parts if len(p) >= 4]
        hulls = [h for h in hulls if h.volume > 1e-12]
        if not hulls:
            raise ValueError("mass properties: the mesh is not watertight and no convex part has a volume")
        vols = np.array([h.volume for h in hulls])
        vol = float(vols.sum())
        com = (vols[:, None] * np.stack([h.center_mass for h in hulls])).sum(0) / vol
        inertia = np.zeros((3, 3))
        for h, v in zip(hulls, vols):  # parallel-axis shift of each part to the common com
            d = h.center_mass - com
            inertia += h.moment_inertia + v * (d @ d * np.eye(3) - np.outer(d, d))
        source = "convex parts"
    else:
        raise ValueError("mass properties: the mesh is not watertight (no volume) and no convex parts were given")
    mass = density * vol
    capped = mass > max_mass
    if capped:
        mass = max_mass
    inertia = inertia * (mass / vol)
    return {"mass": float(mass), "com": com, "inertia": inertia, "volume": vol, "source": source,
            "capped": bool(capped)}


def hand_hulls(vertices: np.ndarray, dominant_bone: np.ndarray, bone_labels: Sequence[str],
               bones: Sequence[str]) -> tuple[list[np.ndarray], list[str]]:
    """One point set per bone: the vertices (V, 3) whose largest skinning weight is that bone's
    (dominant_bone (V,) indices into bone_labels). -> (point sets (Ni, 3), their bone names); bones
    with fewer than 4 vertices or a flat point set (no convex volume) are left out."""
    out, names = [], []
    for name in bones:
        if name not in bone_labels:
            continue
        p = np.asarray(vertices[dominant_bone == list(bone_labels).index(name)], np.float64)
        if _solid(p, 1e-9):
            out.append(p)
            names.append(name)
    return out, names


def grasp_bones(side: str = "R") -> tuple[str, ...]:
    """The hand's and forearm's bone names (side 'R' or 'L'): the bones `hand_hulls` models."""
    from saga.body.model import HAND_BONES

    return (f"wrist.{side}", *HAND_BONES[side], *(f"{b}.{side}" for b in FOREARM_BONES))


def placed_object(parts: Sequence[np.ndarray], vertices: np.ndarray, faces: np.ndarray,
                  pose: Optional[np.ndarray] = None, density: float = DENSITY, max_mass: float = MAX_MASS
                  ) -> tuple[list[np.ndarray], dict]:
    """The object at its placement: convex parts (Ni, 3) and mesh vertices (V, 3), faces (F, 3),
    all in the object's own frame, moved by pose (4, 4) (None: identity).
    -> (world parts, mass_properties with com and inertia in the world)."""
    pose = np.eye(4) if pose is None else np.asarray(pose, np.float64)
    R, t = pose[:3, :3], pose[:3, 3]
    mp = mass_properties(vertices, faces, density, max_mass, parts=parts)
    world = [np.asarray(p, np.float64) @ R.T + t for p in parts]
    return world, {**mp, "com": R @ mp["com"] + t, "inertia": R @ mp["inertia"] @ R.T}


def simulate_body_grasp(vertices: np.ndarray, dominant_bone: np.ndarray, bone_labels: Sequence[str],
                        parts: Sequence[np.ndarray], mp: dict, side: str = "R",
                        cfg: "PhysicsConfig" = None) -> dict:
    """simulate_grasp for a posed body: vertices (V, 3) world, dominant_bone (V,) indices into
    bone_labels, the object's world parts and mass properties (placed_object); side: the hand."""
    hulls, names = hand_hulls(vertices, dominant_bone, bone_labels, grasp_bones(side))
    return simulate_grasp(hulls, [n.startswith("finger") for n in names], parts, mp["mass"], mp["com"],
                          mp["inertia"], cfg or PhysicsConfig())


def held_tests(res: dict) -> int:
    """How many of the static, squeeze and lift tests a simulate_grasp result holds (0-3)."""
    return sum(bool(res.get(k, {}).get("held")) for k in ("static", "squeeze", "lift"))


def _solid(points: np.ndarray, min_volume: float) -> bool:
    """Whether the convex hull of (N, 3) points has at least min_volume (m^3): MuJoCo's hull
    builder fails on flat or too-few point sets."""
    from scipy.spatial import ConvexHull, QhullError

    if len(points) < 4 or not np.isfinite(points).all():
        return False
    try:
        return ConvexHull(points).volume >= min_volume
    except (QhullError, ValueError):
        return False


# --- the MuJoCo model -------------------------------------------------------------------------
def _fmt(a: np.ndarray) -> str:
    return " ".join(f"{x:.7g}" for x in np.asarray(a, np.float64).ravel())


def _model_xml(hulls, parts, mass: float, com, inertia, cfg: PhysicsConfig) -> str:
    """MJCF text: hull i -> body h{i} (free, welded to mocap t{i}), object -> body obj (free) with one
    geom per part. Mesh vertices are given relative to their body; MuJoCo takes their convex hull."""
    mu = max(float(cfg.friction), 0.0)
    fr = f'friction="{mu:.6g} {mu * cfg.torsional_patch_m:.6g} 0"'
    common = f'condim="4" {fr} solref="{cfg.contact_timeconst:.6g} 1"'
    assets, bodies, welds = [], [], []
    for i, h in enumerate(hulls):
        c = h.mean(0)
        assets.append(f'<mesh name="hm{i}" vertex="{_fmt(h - c)}" inertia="shell"/>')
        bodies.append(f'<body name="t{i}" mocap="true" pos="{_fmt(c)}"/>')
        bodies.append(
            f'<body name="h{i}" pos="{_fmt(c)}" gravcomp="1"><freejoint/>'
            f'<inertial pos="0 0 0" mass="{cfg.hull_mass:.6g}" diaginertia="{_fmt([cfg.hull_mass * 4e-4] * 3)}"/>'
            f'<geom name="hg{i}" type="mesh" mesh="hm{i}" contype="{HAND_GROUP}" conaffinity="{OBJECT_GROUP}" {common}/>'
            f'</body>')
        welds.append(f'<weld body1="h{i}" body2="t{i}" solref="{cfg.weld_timeconst:.6g} 1"/>')
    com = np.asarray(com, np.float64)
    ogeoms = []
    for k, p in enumerate(parts):
        assets.append(f'<mesh name="om{k}" vertex="{_fmt(np.asarray(p, np.float64) - com)}" inertia="shell"/>')
        ogeoms.append(f'<geom name="og{k}" type="mesh" mesh="om{k}" contype="{OBJECT_GROUP}" '
                      f'conaffinity="{HAND_GROUP}" {common}/>')
    I = np.asarray(inertia, np.float64)
    full = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
    bodies.append(f'<body name="obj" pos="{_fmt(com)}"><freejoint/>'
                  f'<inertial pos="0 0 0" mass="{mass:.7g}" fullinertia="{_fmt(full)}"/>{"".join(ogeoms)}</body>')
    xml = (f'<mujoco model="grasp"><compiler inertiafromgeom="false"/>'
           f'<option timestep="{cfg.timestep:.6g}" gravity="0 0 {-GRAVITY}" cone="elliptic" '
           f'impratio="{cfg.impratio:.6g}"><flag autoreset="disable"/></option>'
           f'<asset>{"".join(assets)}</asset><worldbody>{"".join(bodies)}</worldbody>'
           f'<equality>{"".join(welds)}</equality></mujoco>')
    return xml


def cosine_ramp(s):
    """0 -> 1 with zero velocity at both ends, s clipped to [0, 1]: the squeeze and lift checks'
    height profile, which a generated lift (saga.motion.lift) follows too. Scalar or array."""
    s = np.clip(s, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * s)


class _Sim:
    def __init__(self, xml: str, n_hulls: int, n_parts: int, cfg: PhysicsConfig):
        import mujoco

        self.mj = mujoco
        self.cfg = cfg
        self.m = mujoco.MjModel.from_xml_string(xml)
        self.d = mujoco.MjData(self.m)
        self.obj = self.m.body("obj").id
        self.hand_geoms = np.array([self.m.geom(f"hg{i}").id for i in range(n_hulls)])
        self.obj_geoms = np.array([self.m.geom(f"og{k}").id for k in range(n_parts)])
        mujoco.mj_forward(self.m, self.d)
        self.mocap0 = self.d.mocap_pos.copy()

    def com(self) -> np.ndarray:
        return self.d.xipos[self.obj].copy()

    def quat(self) -> np.ndarray:
        return self.d.xquat[self.obj].copy()

    def gap(self, distmax: float) -> float:
        """Smallest signed distance between a hand hull and an object part (negative: overlap;
        inf when every pair is farther than distmax). Read with mj_geomDistance, not the contact
        list: MuJoCo's contact margins would also push."""
        fromto = np.zeros(6)
        best = np.inf
        for g in self.hand_geoms:
            for og in self.obj_geoms:
                dist = self.mj.mj_geomDistance(self.m, self.d, int(g), int(og), distmax, fromto)
                if dist < distmax:
                    best = min(best, dist)
        return float(best)

    def squeeze_directions(self) -> np.ndarray:
        """(H, 3) unit vectors from each hull towards its nearest object point (into the object when
        the hull already overlaps it; towards the object's centre of mass when no nearest pair is found)."""
        fromto = np.zeros(6)
        out = np.zeros((len(self.hand_geoms), 3))
        com = self.com()
        for i, g in enumerate(self.hand_geoms):
            best, vec = np.inf, None
            for og in self.obj_geoms:
                dist = self.mj.mj_geomDistance(self.m, self.d, int(g), int(og), 0.5, fromto)
                if dist < best:
                    best, vec = dist, fromto[3:] - fromto[:3]
                    if dist < 0:  # overlapping: the witness points run out of the object
                        vec = -vec
            n = np.linalg.norm(vec) if vec is not None else 0.0
            if not np.isfinite(best) or n < 1e-9:
                vec = com - self.d.xpos[self.m.geom_bodyid[g]]
                n = np.linalg.norm(vec)
            out[i] = vec / max(n, 1e-12)
        return out

    def run(self, seconds: float, t0: float, targets) -> Optional[str]:
        """Step `seconds` from time t0 with mocap positions targets(t) (H, 3) (None: stay).
        -> None, or the reason the simulation is not trustworthy."""
        cfg = self.cfg
        n = int(round(seconds / cfg.timestep))
        for k in range(n):
            t = t0 + (k + 1) * cfg.timestep
            if targets is not None:
                self.d.mocap_pos[:] = targets(t)
            self.mj.mj_step(self.m, self.d)
            if k % 5 == 4 or k == n - 1:
                reason = self._bad(t)
                if reason:
                    return reason
        return None

    def _bad(self, t: float) -> Optional[str]:
        d, cfg = self.d, self.cfg
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            return f"the state became NaN at t = {t:.3f} s"
        if d.warning[self.mj.mjtWarning.mjWARN_BADQACC].number > 0:
            return f"unstable accelerations at t = {t:.3f} s"
        j = self.m.body_dofadr[self.obj]
        v, w = d.qvel[j:j + 3], d.qvel[j + 3:j + 6]
        limit = GRAVITY * t + cfg.max_extra_speed
        if np.linalg.norm(v) > limit:
            return (f"the object was flung: {np.linalg.norm(v):.1f} m/s at t = {t:.3f} s "
                    f"(free fall reaches {GRAVITY * t:.1f})")
        if np.linalg.norm(w) > cfg.max_angular_speed:
            return f"the object spins at {np.linalg.norm(w):.0f} rad/s at t = {t:.3f} s"
        return None


def _angle_deg(q0: np.ndarray, q1: np.ndarray) -> float:
    return float(np.degrees(2 * np.arccos(min(1.0, abs(float(np.dot(q0, q1)))))))


def _result(held: bool, disp: float, rot: float, gap: float, touch_m: float, status: str, reason: str) -> dict:
    return {"held": bool(held and status == "ok"), "displacement_m": float(disp), "rotation_deg": float(rot),
            "touching": bool(gap <= touch_m), "status": status, "reason": reason}


def _failed(status: str, reason: str) -> dict:
    return {"held": False, "displacement_m": float("nan"), "rotation_deg": float("nan"), "touching": False,
            "status": status, "reason": reason}


def simulate_grasp(hulls: Sequence[np.ndarray], finger: Sequence[bool], parts: Sequence[np.ndarray], mass: float,
                   com: np.ndarray, inertia: np.ndarray, cfg: PhysicsConfig = PhysicsConfig()) -> dict:
    """Run the static, squeeze and lift tests of one grasp.

    hulls:   H point sets (Ni, 3), world frame, one per hand/forearm bone (their convex hulls collide)
    finger:  (H,) bools: which hulls squeeze (the finger bones)
    parts:   P point sets (Mi, 3), world frame: the object's convex parts
    mass:    object mass (kg); com (3,) its centre of mass (world); inertia (3, 3) about the com,
             world axes (kg m^2)
    -> {"static" | "squeeze" | "lift": {held, displacement_m, rotation_deg, touching, status, reason},
        "initial_gap_m" (smallest hand-object gap at the start, negative = overlap), "initial_overlap_m",
        "n_hulls", "n_parts" (used), "parts_dropped" (slivers under 1 mm^3), "squeezed" (finger hulls that
        moved), "config": cfg as a dict}.
    displacement_m: the com's move (lift: its distance from start + lift, the rigid follower's place); rotation_deg: the
    object's turn. Bad input (NaN, no hulls or parts, a mass <= 0) gives status "bad_input" for every
    test; a model MuJoCo cannot build gives "error".
    """
    out = {"n_hulls": len(hulls), "n_parts": len(parts), "config": asdict(cfg), "initial_gap_m": float("nan"),
           "initial_overlap_m": float("nan"), "squeezed": 0}
    names = ("static", "squeeze", "lift")
    problem = None
    if not len(hulls) or not len(parts):
        problem = "no hand hulls" if not len(hulls) else "no object parts"
    elif len(finger) != len(hulls):
        problem = f"{len(finger)} finger flags for {len(hulls)} hulls"
    elif not all(np.isfinite(np.asarray(a, np.float64)).all() for a in (*hulls, *parts, com, inertia)):
        problem = "NaN or infinite coordinates in the hand hulls, object parts or mass properties"
    elif not (np.isfinite(mass) and mass > 0):
        problem = f"object mass {mass} is not positive"
    if problem:
        return {**out, **{k: _failed("bad_input", problem) for k in names}}
    hulls = [np.asarray(h, np.float64) for h in hulls]
    # slivers of a convex decomposition (< 1 mm^3 or flat) carry no contact worth having
    solid = [np.asarray(p, np.float64) for p in parts if _solid(np.asarray(p, np.float64), 1e-9)]
    out["n_parts"], out["parts_dropped"] = len(solid), len(parts) - len(solid)
    if not solid:
        return {**out, **{k: _failed("bad_input", "no object part has a volume") for k in names}}
    parts = solid
    xml = _model_xml(hulls, parts, float(mass), com, inertia, cfg)

    def make():
        return _Sim(xml, len(hulls), len(parts), cfg)

    try:
        sim = make()
    except Exception as exc:  # noqa: BLE001 - e.g. a degenerate mesh MuJoCo's compiler rejects
        return {**out, **{k: _failed("error", f"MuJoCo could not build the model: {exc}") for k in names}}
    gap = sim.gap(0.05)
    out["initial_gap_m"] = gap if np.isfinite(gap) else float("nan")  # nan: no hull within 5 cm
    out["initial_overlap_m"] = max(0.0, -gap)
    tol = cfg.max_displacement_m

    # (a) static: nothing moves but the object
    c0, q0 = sim.com(), sim.quat()
    bad = sim.run(cfg.hold_s, 0.0, None)
    if bad:
        out["static"] = _failed("exploded", bad)
    else:
        disp = float(np.linalg.norm(sim.com() - c0))
        g = sim.gap(cfg.touch_m)
        out["static"] = _result(disp <= tol and g <= cfg.touch_m, disp, _angle_deg(q0, sim.quat()), g, cfg.touch_m,
                                "ok", "" if disp <= tol and g <= cfg.touch_m else _why(disp, g, cfg))

    # (b) squeeze, then (c) lift, in one run from the start
    sim = make()
    fingers = np.asarray(finger, bool)
    dirs = sim.squeeze_directions() * fingers[:, None]
    out["squeezed"] = int(fingers.sum())
    base = sim.mocap0.copy()
    closed = base + cfg.squeeze_m * dirs

    def squeeze_targets(t):
        return base + (closed - base) * cosine_ramp(t / cfg.squeeze_s)

    bad = sim.run(cfg.hold_s, 0.0, squeeze_targets)
    if bad:
        out["squeeze"] = _failed("exploded", bad)
        out["lift"] = _failed("exploded", "the squeeze run was unstable: " + bad)
        return out
    c1, q1 = sim.com(), sim.quat()
    disp = float(np.linalg.norm(c1 - c0))
    g = sim.gap(cfg.touch_m)
    ok = disp <= tol and g <= cfg.touch_m
    out["squeeze"] = _result(ok, disp, _angle_deg(q0, q1), g, cfg.touch_m, "ok", "" if ok else _why(disp, g, cfg))

    up = np.array([0.0, 0.0, cfg.lift_m])
    t_lift = cfg.hold_s

    def lift_targets(t):
        return closed + up * cosine_ramp((t - t_lift) / cfg.lift_s)

    bad = sim.run(cfg.lift_s, t_lift, lift_targets)
    if bad:
        out["lift"] = _failed("exploded", bad)
        return out
    err = float(np.linalg.norm(sim.com() - c0 - up))  # against the start: a slid object does not "follow"
    g = sim.gap(cfg.touch_m)
    ok = err <= tol and g <= cfg.touch_m
    out["lift"] = _result(ok, err, _angle_deg(q1, sim.quat()), g, cfg.touch_m, "ok",
                          "" if ok else _why(err, g, cfg, "lagged the hand by"))
    return out


def _why(disp: float, gap: float, cfg: PhysicsConfig, verb: str = "moved") -> str:
    parts = []
    if disp > cfg.max_displacement_m:
        parts.append(f"the object {verb} {disp * 100:.1f} cm (> {cfg.max_displacement_m * 100:g})")
    if gap > cfg.touch_m:
        parts.append("it no longer touches the hand")
    return "; ".join(parts)
