"""Acclaim ASF (skeleton) / AMC (motion) reader: CMU and HDM05.

Conventions of the format (Acclaim, as written by Vicon BodyBuilder):
- `:units length L`: lengths and the root translation are in units of 1/L inch
  (CMU and HDM05 write 0.45, i.e. 0.056444 m). `angle deg|rad`.
- Each bone has a global rest `direction` (unit) and `length`, and an `axis a b c ORDER`
  giving its local frame C (Euler angles, extrinsic in ORDER). The AMC values of a bone,
  in the order of its `dof` line, build M = R_last ... R_first (first listed applied
  first). The bone's world rotation from rest is G_b = G_parent C M C^-1 (root:
  C M C^-1 with its `order` line, translation applied as is), its head is the parent's
  tail and its tail is head + length * G_b direction.
The result is converted to metres, z up (see `saga.data.clip`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from saga.data.clip import CMU_UNIT_M, Y_UP_TO_Z_UP, Clip


@dataclass
class AsfBone:
    name: str
    direction: np.ndarray  # (3,) unit, global rest direction (source axes)
    length: float  # source units
    axis: np.ndarray  # (3,) degrees
    axis_order: str  # e.g. 'XYZ'
    dofs: list[str] = field(default_factory=list)  # e.g. ['rx', 'ry', 'rz']
    parent: int = -1


@dataclass
class AsfSkeleton:
    name: str
    length_unit: float  # ':units length' (0.45: 1/0.45 inch per unit)
    angle_deg: bool
    root_order: list[str]  # e.g. ['TX','TY','TZ','RX','RY','RZ']
    root_axis: str
    root_position: np.ndarray
    root_orientation: np.ndarray
    bones: list[AsfBone]  # bones[0] is 'root'

    @property
    def metres_per_unit(self) -> float:
        return 0.0254 / self.length_unit

    def index(self) -> dict[str, int]:
        return {b.name: i for i, b in enumerate(self.bones)}


def _euler(order: str, angles: np.ndarray, degrees: bool) -> np.ndarray:
    """Extrinsic rotations applied in `order` ('XYZ' -> Rz Ry Rx), batched over leading dims."""
    if not order:
        return np.broadcast_to(np.eye(3), (*angles.shape[:-1], 3, 3)).copy()
    flat = np.asarray(angles, dtype=np.float64).reshape(-1, len(order))
    R = Rotation.from_euler(order.lower(), flat, degrees=degrees).as_matrix()
    return R.reshape(*angles.shape[:-1], 3, 3)


def read_asf(path: str | Path) -> AsfSkeleton:
    path = Path(path)
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ASF file ({exc})") from exc
    section = None
    length_unit, angle_deg = 1.0, True
    root = {"order": ["TX", "TY", "TZ", "RX", "RY", "RZ"], "axis": "XYZ", "position": np.zeros(3),
            "orientation": np.zeros(3)}
    bones = [AsfBone("root", np.zeros(3), 0.0, np.zeros(3), "XYZ")]
    cur: dict | None = None
    hierarchy: list[list[str]] = []
    name = path.stem
    for raw in lines:
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if line.startswith(":"):
            key, *rest = line[1:].split()
            section = key.lower()
            if section == "name" and rest:
                name = rest[0]
            continue
        tok = line.split()
        if section == "units":
            if tok[0] == "length":
                length_unit = float(tok[1])
            elif tok[0] == "angle":
                angle_deg = tok[1].lower().startswith("deg")
        elif section == "root":
            if tok[0] == "order":
                root["order"] = [t.upper() for t in tok[1:]]
            elif tok[0] == "axis":
                root["axis"] = tok[1].upper()
            elif tok[0] in ("position", "orientation"):
                root[tok[0]] = np.array([float(t) for t in tok[1:4]])
        elif section == "bonedata":
            if tok[0] == "begin":
                cur = {"dofs": []}
            elif tok[0] == "end":
                if cur is None or "name" not in cur:
                    raise ValueError(f"{path}: bone without a name in :bonedata")
                bones.append(AsfBone(cur["name"], cur.get("direction", np.zeros(3)), cur.get("length", 0.0),
                                     cur.get("axis", np.zeros(3)), cur.get("axis_order", "XYZ"), cur["dofs"]))
                cur = None
            elif cur is not None:
                if tok[0] == "name":
                    cur["name"] = tok[1]
                elif tok[0] == "direction":
                    cur["direction"] = np.array([float(t) for t in tok[1:4]])
                elif tok[0] == "length":
                    cur["length"] = float(tok[1])
                elif tok[0] == "axis":
                    cur["axis"] = np.array([float(t) for t in tok[1:4]])
                    cur["axis_order"] = tok[4].upper() if len(tok) > 4 else "XYZ"
                elif tok[0] == "dof":
                    cur["dofs"] = [t.lower() for t in tok[1:]]
        elif section == "hierarchy":
            if tok[0] not in ("begin", "end"):
                hierarchy.append(tok)
    if len(bones) < 2:
        raise ValueError(f"{path}: no :bonedata bones (not an ASF skeleton?)")
    index = {b.name: i for i, b in enumerate(bones)}
    for tok in hierarchy:
        if tok[0] not in index:
            raise ValueError(f"{path}: hierarchy names unknown bone {tok[0]!r}")
        for child in tok[1:]:
            if child not in index:
                raise ValueError(f"{path}: hierarchy names unknown bone {child!r}")
            bones[index[child]].parent = index[tok[0]]
    for b in bones[1:]:
        if b.parent < 0:
            raise ValueError(f"{path}: bone {b.name!r} is not in the :hierarchy")
    return AsfSkeleton(name, length_unit, angle_deg, root["order"], root["axis"], root["position"],
                       root["orientation"], bones)


def read_amc(path: str | Path, skeleton: AsfSkeleton) -> dict[str, np.ndarray]:
    """-> {bone name: (T, n_dof) float64}; 'root' has the root `order` channels."""
    path = Path(path)
    try:
        text = path.read_text(errors="replace")
    except OSError as exc:
        raise ValueError(f"{path}: cannot read AMC file ({exc})") from exc
    ndof = {b.name: len(b.dofs) for b in skeleton.bones[1:]}
    ndof["root"] = len(skeleton.root_order)
    frames: list[dict[str, list[float]]] = []
    cur = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line[0] in "#:":
            continue
        if line[0].isdigit() and " " not in line:
            cur = {}
            frames.append(cur)
            continue
        if cur is None:
            raise ValueError(f"{path}: motion data before the first frame number")
        tok = line.split()
        cur[tok[0]] = tok[1:]
    if not frames:
        raise ValueError(f"{path}: no frames")
    out = {}
    for name, n in ndof.items():
        arr = np.zeros((len(frames), n))
        for t, f in enumerate(frames):
            v = f.get(name)
            if v is not None:
                if len(v) != n:
                    raise ValueError(f"{path}: frame {t + 1} bone {name!r} has {len(v)} values, the ASF says {n}")
                arr[t] = [float(x) for x in v]
        out[name] = arr
    return out


def asf_amc_to_clip(skeleton: AsfSkeleton, motion: dict[str, np.ndarray], name: str, source: str,
                    fps: float = 120.0) -> Clip:
    bones = skeleton.bones
    J = len(bones)
    T = motion["root"].shape[0]
    s = skeleton.metres_per_unit
    A = Y_UP_TO_Z_UP
    deg = skeleton.angle_deg
    G = np.zeros((T, J, 3, 3))
    heads = np.zeros((T, J, 3))
    tails = np.zeros((T, J, 3))
    C = [_euler(b.axis_order, b.axis, deg) for b in bones]
    C[0] = _euler(skeleton.root_axis, skeleton.root_orientation, deg)
    # root channels
    rv = motion["root"]
    order = skeleton.root_order
    trans = np.zeros((T, 3))
    rot_axes, rot_vals = "", []
    for k, ch in enumerate(order):
        if ch.startswith("T"):
            trans[:, "XYZ".index(ch[1])] = rv[:, k]
        else:
            rot_axes += ch[1]
            rot_vals.append(rv[:, k])
    M0 = _euler(rot_axes, np.stack(rot_vals, -1) if rot_vals else np.zeros((T, 0)), deg)
    G[:, 0] = C[0] @ M0 @ C[0].T
    heads[:, 0] = trans + skeleton.root_position
    tails[:, 0] = heads[:, 0]
    rest_heads = np.zeros((J, 3))
    rest_heads[0] = skeleton.root_position
    rest_tails = rest_heads.copy()
    for j in range(1, J):  # ASF bonedata lists parents before children in practice; checked below
        b = bones[j]
        p = b.parent
        if p >= j:
            raise ValueError(f"{skeleton.name}: bone {b.name!r} listed before its parent")
        axes = "".join(d[1].upper() for d in b.dofs if d.startswith("r"))
        vals = motion.get(b.name, np.zeros((T, len(b.dofs))))
        rot = vals[:, [i for i, d in enumerate(b.dofs) if d.startswith("r")]]
        M = _euler(axes, rot, deg) if axes else np.eye(3)[None].repeat(T, 0)
        G[:, j] = G[:, p] @ C[j] @ M @ C[j].T
        heads[:, j] = tails[:, p]
        tails[:, j] = heads[:, j] + b.length * (G[:, j] @ b.direction)
        rest_heads[j] = rest_tails[p]
        rest_tails[j] = rest_heads[j] + b.length * b.direction
    # world frame of each bone: G C; rest frame: C. Convert to metres, z up.
    Cs = np.stack(C)
    rot = A @ (G @ Cs[None]) @ A.T
    return Clip(
        name=name, source=source, fps=float(fps),
        bone_names=[b.name for b in bones], parents=[b.parent for b in bones],
        heads=(heads * s) @ A.T, tails=(tails * s) @ A.T, rotations=rot,
        rest_heads=(rest_heads * s) @ A.T, rest_tails=(rest_tails * s) @ A.T,
        rest_rotations=A @ Cs @ A.T,
        meta={"units": "m", "metres_per_source_unit": s, "skeleton": skeleton.name},
    )


def load_asf_amc(amc_path: str | Path, asf_path: str | Path, name: str | None = None, source: str = "asf",
                 fps: float = 120.0) -> Clip:
    """Read one AMC with its ASF -> `Clip` (metres, z up). CMU and HDM05 record at 120 Hz."""
    sk = read_asf(asf_path)
    mo = read_amc(amc_path, sk)
    return asf_amc_to_clip(sk, mo, name or Path(amc_path).stem, source, fps)
