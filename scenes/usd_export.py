"""USD export of an AnimatedScene for DCC tools (Blender, Houdini, Maya, Omniverse, usdview).

Layout of the written stage (defaultPrim /World, metres, z up, time code t = frame t):

    /World                        Xform; saga:* custom attributes (metadata, per-frame attributes)
      /<Body>_rig                 SkelRoot (skel mode, one per mesh with a Skeleton)
        /Skeleton                 joints (rig-hierarchy paths), jointNames, bind/rest transforms
          /Animation              SkelAnimation: translations, rotations (quatf), scales per frame
        /<Body>                   Mesh bound with UsdSkel.BindingAPI (points = bind pose)
      /<Body>                     Mesh with time-sampled points and extent (points mode)
      /<Object>, /<Support>, /Ground   Meshes, time-sampled xformOp:transform for rigid tracks
      /Cameras/<name>             UsdGeom.Camera, time-sampled transform, intrinsics from K
      /Looks/<name>               UsdPreviewSurface materials (+ UsdUVTexture when textured)

Per-vertex labels (e.g. "contact", (V,) or (T, V)) become primvars:<label> (vertex interpolation,
time-sampled when (T, V)); "contact" also drives a displayColor heat map.
"""
from __future__ import annotations

import json
import os
import shutil
import warnings
from pathlib import Path
from typing import Optional, Union

import numpy as np
from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdShade, UsdSkel, Vt

from scenes.scene import AnimatedScene, Camera, Material, MeshTrack, Skeleton

MODES = ("skel", "points")
FILM_WIDTH_MM = 36.0  # horizontal aperture of every exported camera; focal length follows from K
METERS_PER_UNIT = 1.0
# OpenCV camera (x right, y down, z forward) -> USD camera (x right, y up, looks down -z)
_CV_TO_USD_CAM = np.diag([1.0, -1.0, -1.0, 1.0])
_HEAT_HOT = np.array([1.0, 0.05, 0.0], np.float32)  # colour of contact probability 1


# --------------------------------------------------------------------------- small helpers

def _gf_matrix(M: np.ndarray) -> Gf.Matrix4d:
    """(4, 4) column-vector matrix (ours) -> Gf.Matrix4d (USD is row-vector: the transpose)."""
    return Gf.Matrix4d(np.asarray(M, np.float64).T.tolist())


def _matrix_array(M: np.ndarray) -> Vt.Matrix4dArray:
    """(N, 4, 4) column-vector matrices -> Vt.Matrix4dArray."""
    return Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(np.asarray(M, np.float64).transpose(0, 2, 1)))


def _vec3f(a: np.ndarray) -> Vt.Vec3fArray:
    return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(a, np.float32))


def _extent(points: np.ndarray) -> Vt.Vec3fArray:
    return _vec3f(np.stack([points.min(0), points.max(0)]))


class _Names:
    """USD-safe, unique child names under one parent."""

    def __init__(self, reserved=()):
        self.used = set(reserved)

    def __call__(self, name: str) -> str:
        base = Tf.MakeValidIdentifier(str(name)) or "_"
        out, i = base, 1
        while out in self.used:
            out, i = f"{base}_{i}", i + 1
        self.used.add(out)
        return out


def joint_paths(joint_names: list[str], parents: np.ndarray) -> list[str]:
    """UsdSkel joint paths from the hierarchy, e.g. 'root/pelvis_L/upperleg01_L' (names made USD-safe)."""
    children: dict[int, _Names] = {}
    paths: list[str] = []
    for j, name in enumerate(joint_names):
        p = int(parents[j])
        if p >= j:
            raise ValueError(f"skeleton: parent of joint {j} ({name!r}) is {p}; parents must precede children")
        names = children.setdefault(p, _Names())
        leaf = names(name)
        paths.append(leaf if p < 0 else f"{paths[p]}/{leaf}")
    return paths


def _heat_colors(prob: np.ndarray, base: tuple[float, float, float]) -> np.ndarray:
    """(..., V) probabilities in [0, 1] -> (..., V, 3) colours from the material colour to red."""
    p = np.clip(np.nan_to_num(prob.astype(np.float32)), 0.0, 1.0)[..., None]
    return (1.0 - p) * np.asarray(base, np.float32) + p * _HEAT_HOT


# --------------------------------------------------------------------------- Anny rig

def skeleton_from_anny(model, output: dict, to_world: Optional[np.ndarray] = None) -> Skeleton:
    """Skeleton of an Anny body from one forward pass over T frames.

    model: `anny.Anny()` (bone_labels, bone_parents, vertex_bone_indices/weights (V, K)).
    output: `model(pose_parameters=(T, J, 4, 4), ...)`: 'rest_vertices' (1|T, V, 3),
        'rest_bone_poses' (1|T, J, 4, 4) bind pose, 'bone_poses' (T, J, 4, 4) world poses.
    to_world: optional (4, 4) or (T, 4, 4) placement of the model frame in the world,
        so that skinning reproduces `to_world @ output['vertices']`.
    The rest shape of frame 0 is the bind mesh (shape does not vary over a sequence).
    """
    def np64(x):
        return x.detach().cpu().double().numpy() if hasattr(x, "detach") else np.asarray(x, np.float64)

    world = np64(output["bone_poses"])  # (T, J, 4, 4)
    if world.ndim != 4:
        raise ValueError(f"skeleton_from_anny: bone_poses must be (T, J, 4, 4), got {world.shape}")
    bind = np64(output["rest_bone_poses"])[0]  # (J, 4, 4)
    if to_world is not None:
        world = np.asarray(to_world, np.float64).reshape(-1, 1, 4, 4) @ world
    parents = np.asarray(list(model.bone_parents), np.int64)
    local = world.copy()
    has_parent = parents >= 0
    local[:, has_parent] = np.linalg.inv(world[:, parents[has_parent]]) @ world[:, has_parent]
    return Skeleton(
        joint_names=list(model.bone_labels),
        parents=parents,
        bind_world=bind,
        local=local,
        bind_points=np64(output["rest_vertices"])[0].astype(np.float32),
        joint_indices=np64(model.vertex_bone_indices).astype(np.int32),
        joint_weights=np64(model.vertex_bone_weights).astype(np.float32),
    )


def skinned_vertices(skel: Skeleton) -> np.ndarray:
    """(T, V, 3) float32 LBS of skel.bind_points with the per-frame joint transforms."""
    A = skel.world() @ np.linalg.inv(skel.bind_world)[None]  # (T, J, 4, 4)
    p = skel.bind_points.astype(np.float64)
    out = np.zeros((A.shape[0], len(p), 3))
    for k in range(skel.joint_indices.shape[1]):
        Ak = A[:, skel.joint_indices[:, k]]  # (T, V, 4, 4)
        out += skel.joint_weights[None, :, k, None] * (np.einsum("tvij,vj->tvi", Ak[..., :3, :3], p) + Ak[..., :3, 3])
    return out.astype(np.float32)


# --------------------------------------------------------------------------- writer

class _Writer:
    def __init__(self, scene: AnimatedScene, stage: Usd.Stage, mode: str, out_dir: Path, copy_textures: bool,
                 ground_plane: bool, heat_map: bool):
        self.scene, self.stage, self.mode, self.heat_map = scene, stage, mode, heat_map
        self.out_dir, self.copy_textures, self.ground_plane = out_dir, copy_textures, ground_plane
        self.T = scene.num_frames
        self.root = Sdf.Path("/World")
        self.names = _Names(reserved={"Cameras", "Looks"})
        self.look_names = _Names()

    def write(self) -> None:
        s, sc = self.stage, self.scene
        UsdGeom.SetStageMetersPerUnit(s, METERS_PER_UNIT)
        UsdGeom.SetStageUpAxis(s, UsdGeom.Tokens.z)
        s.SetTimeCodesPerSecond(float(sc.fps))
        s.SetFramesPerSecond(float(sc.fps))
        s.SetStartTimeCode(0)
        s.SetEndTimeCode(max(self.T - 1, 0))
        world = UsdGeom.Xform.Define(s, self.root)
        s.SetDefaultPrim(world.GetPrim())
        Usd.ModelAPI(world).SetKind("assembly")
        s.GetRootLayer().documentation = "SAGA-on-Anny whole-body grasp sequence (saga_synth)"
        self._root_attributes(world.GetPrim())
        for m in sc.meshes:
            if m.skeleton is not None and self.mode == "skel":
                self._skinned_mesh(m)
            else:
                self._plain_mesh(m)
        if self.ground_plane and not any(m.segment == "ground" for m in sc.meshes):
            self._plain_mesh(self._default_ground())
        for c in sc.cameras:
            self._camera(c)

    # ----- root metadata
    def _root_attributes(self, prim: Usd.Prim) -> None:
        md = self.scene.metadata or {}
        prim.CreateAttribute("saga:metadata", Sdf.ValueTypeNames.String, custom=True).Set(
            json.dumps(md, sort_keys=True, default=str))
        prim.CreateAttribute("saga:exportMode", Sdf.ValueTypeNames.Token, custom=True).Set(self.mode)
        self._flat_attributes(prim, "saga", md)
        prim.SetCustomDataByKey("saga", {"numFrames": self.T, "fps": float(self.scene.fps)})
        for name, arr in (self.scene.frame_attributes or {}).items():
            arr = np.asarray(arr)
            if arr.shape[0] != self.T:
                raise ValueError(f"frame attribute {name!r}: {arr.shape[0]} frames, scene has {self.T}")
            attr = prim.CreateAttribute(f"saga:frame:{Tf.MakeValidIdentifier(name)}", Sdf.ValueTypeNames.FloatArray,
                                        custom=True)
            attr.SetCustomDataByKey("shape", Vt.IntArray(list(arr.shape[1:])))
            flat = arr.reshape(self.T, -1).astype(np.float32)
            for t in range(self.T):
                attr.Set(Vt.FloatArray.FromNumpy(flat[t]), t)

    def _flat_attributes(self, prim: Usd.Prim, prefix: str, d: dict) -> None:
        """JSON-able dict -> typed custom attributes prefix:key (nested dicts nest namespaces)."""
        T = Sdf.ValueTypeNames
        for key, v in d.items():
            name = f"{prefix}:{Tf.MakeValidIdentifier(str(key))}"
            if isinstance(v, dict):
                self._flat_attributes(prim, name, v)
                continue
            if isinstance(v, (np.generic, np.ndarray)):
                v = v.tolist()
            if isinstance(v, bool):
                typ, val = T.Bool, v
            elif isinstance(v, int):
                typ, val = T.Int64, v
            elif isinstance(v, float):
                typ, val = T.Double, v
            elif isinstance(v, str):
                typ, val = T.String, v
            elif isinstance(v, (list, tuple)) and v and all(isinstance(x, str) for x in v):
                typ, val = T.StringArray, list(v)
            elif isinstance(v, (list, tuple)) and v and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                            for x in v):
                typ, val = T.DoubleArray, [float(x) for x in v]
            else:
                continue  # kept in saga:metadata (JSON) only
            prim.CreateAttribute(name, typ, custom=True).Set(val)

    # ----- meshes
    def _mesh_prim(self, path: Sdf.Path, m: MeshTrack, rest_points: np.ndarray) -> UsdGeom.Mesh:
        mesh = UsdGeom.Mesh.Define(self.stage, path)
        faces = np.asarray(m.faces)
        if faces.ndim != 2 or faces.shape[1] != 3:
            raise ValueError(f"mesh {m.name}: faces must be (F, 3) triangles, got {faces.shape}")
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(faces), 3, np.int32)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces.astype(np.int32).ravel()))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
        mesh.CreatePointsAttr(_vec3f(rest_points))
        mesh.CreateExtentAttr(_extent(rest_points))
        prim = mesh.GetPrim()
        prim.CreateAttribute("saga:segment", Sdf.ValueTypeNames.Token, custom=True).Set(m.segment)
        prim.CreateAttribute("saga:name", Sdf.ValueTypeNames.String, custom=True).Set(m.name)
        pv = UsdGeom.PrimvarsAPI(mesh)
        V = m.num_vertices()
        if m.vertex_segments is not None:
            seg = np.asarray(m.vertex_segments).astype(np.int32)
            if seg.shape != (V,):
                raise ValueError(f"mesh {m.name}: vertex_segments has shape {seg.shape}, expected ({V},)")
            pv.CreatePrimvar("segment", Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.vertex).Set(
                Vt.IntArray.FromNumpy(seg))
        for label, arr in m.labels.items():
            arr = np.asarray(arr, np.float32)
            if arr.shape[-1] != V or arr.ndim not in (1, 2) or (arr.ndim == 2 and arr.shape[0] != self.T):
                raise ValueError(f"mesh {m.name}: label {label!r} has shape {arr.shape}, expected ({V},) or "
                                 f"({self.T}, {V})")
            primvar = pv.CreatePrimvar(Tf.MakeValidIdentifier(label), Sdf.ValueTypeNames.FloatArray,
                                       UsdGeom.Tokens.vertex)
            self._set_maybe_animated(primvar, arr, Vt.FloatArray.FromNumpy, 1)
        color = mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant)
        if "contact" in m.labels and self.heat_map:
            color.SetInterpolation(UsdGeom.Tokens.vertex)
            heat = _heat_colors(np.asarray(m.labels["contact"]), m.material.color)
            self._set_maybe_animated(color, heat, _vec3f, 2)
        else:
            color.Set(Vt.Vec3fArray([Gf.Vec3f(*map(float, m.material.color))]))
        if m.uvs is not None:
            uvs = np.asarray(m.uvs, np.float32)
            if uvs.shape != (V, 2):
                raise ValueError(f"mesh {m.name}: uvs has shape {uvs.shape}, expected ({V}, 2)")
            pv.CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex).Set(
                Vt.Vec2fArray.FromNumpy(uvs))
        elif m.corner_uvs is not None:  # an atlas with seams: one (u, v) per face corner
            pv.CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying).Set(
                Vt.Vec2fArray.FromNumpy(np.ascontiguousarray(np.asarray(m.corner_uvs, np.float32).reshape(-1, 2))))
        self._material(prim, m)
        return mesh

    def _set_maybe_animated(self, attr, arr: np.ndarray, to_vt, static_ndim: int) -> None:
        """arr of static_ndim dims (V, ...) -> one default value; one more leading T -> a sample per frame."""
        if arr.ndim == static_ndim:
            attr.Set(to_vt(arr))
        else:
            for t in range(self.T):
                attr.Set(to_vt(arr[t]), t)

    def _plain_mesh(self, m: MeshTrack) -> None:
        path = self.root.AppendChild(self.names(m.name))
        if m.deforming:  # point cache
            verts = np.asarray(m.vertices, np.float32)
            mesh = self._mesh_prim(path, m, verts[0])
            pts, ext = mesh.GetPointsAttr(), mesh.GetExtentAttr()
            for t in range(self.T):
                pts.Set(_vec3f(verts[t]), t)
                ext.Set(_extent(verts[t]), t)
        else:
            mesh = self._mesh_prim(path, m, np.asarray(m.vertices, np.float32))
        if m.transforms is not None:
            op = mesh.AddTransformOp()
            for t in range(self.T):
                op.Set(_gf_matrix(m.transforms[t]), t)

    def _skinned_mesh(self, m: MeshTrack) -> None:
        sk = m.skeleton
        J, V = len(sk.joint_names), m.num_vertices()
        if sk.local.shape != (self.T, J, 4, 4) or sk.bind_world.shape != (J, 4, 4):
            raise ValueError(f"mesh {m.name}: skeleton local {sk.local.shape} / bind {sk.bind_world.shape} do not "
                             f"match {self.T} frames and {J} joints")
        if sk.bind_points.shape != (V, 3) or sk.joint_indices.shape != sk.joint_weights.shape \
                or sk.joint_indices.shape[0] != V:
            raise ValueError(f"mesh {m.name}: skeleton bind_points {sk.bind_points.shape}, joint_indices "
                             f"{sk.joint_indices.shape}, joint_weights {sk.joint_weights.shape} for {V} vertices")
        leaf = self.names(m.name)
        root_path = self.root.AppendChild(self.names(f"{leaf}_rig"))
        skel_root = UsdSkel.Root.Define(self.stage, root_path)
        paths = Vt.TokenArray(joint_paths(sk.joint_names, sk.parents))

        skel = UsdSkel.Skeleton.Define(self.stage, root_path.AppendChild("Skeleton"))
        skel.CreateJointsAttr(paths)
        skel.CreateJointNamesAttr(Vt.TokenArray(list(map(str, sk.joint_names))))
        skel.GetPrim().CreateAttribute("saga:jointNames", Sdf.ValueTypeNames.StringArray, custom=True).Set(
            list(map(str, sk.joint_names)))
        skel.GetPrim().CreateAttribute("saga:jointParents", Sdf.ValueTypeNames.IntArray, custom=True).Set(
            Vt.IntArray.FromNumpy(np.asarray(sk.parents, np.int32)))
        bind = np.asarray(sk.bind_world, np.float64)
        rest = bind.copy()
        par = np.asarray(sk.parents)
        hp = par >= 0
        rest[hp] = np.linalg.inv(bind[par[hp]]) @ bind[hp]
        skel.CreateBindTransformsAttr(_matrix_array(bind))
        skel.CreateRestTransformsAttr(_matrix_array(rest))

        anim = UsdSkel.Animation.Define(self.stage, skel.GetPath().AppendChild("Animation"))
        anim.CreateJointsAttr(paths)
        anim.CreateTranslationsAttr()
        anim.CreateRotationsAttr()
        anim.CreateScalesAttr()
        for t in range(self.T):  # SetTransforms authors translations, rotations and scales together
            if not anim.SetTransforms(_matrix_array(sk.local[t]), Usd.TimeCode(t)):
                raise ValueError(f"mesh {m.name}: joint transforms of frame {t} cannot be decomposed into TRS")
        UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])

        mesh = self._mesh_prim(root_path.AppendChild(leaf), m, np.asarray(sk.bind_points, np.float32))
        binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
        binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
        K = sk.joint_indices.shape[1]
        if sk.joint_indices.min() < 0 or sk.joint_indices.max() >= J:
            raise ValueError(f"mesh {m.name}: joint_indices out of range [0, {J})")
        binding.CreateJointIndicesPrimvar(False, K).Set(Vt.IntArray.FromNumpy(sk.joint_indices.astype(np.int32).ravel()))
        binding.CreateJointWeightsPrimvar(False, K).Set(
            Vt.FloatArray.FromNumpy(sk.joint_weights.astype(np.float32).ravel()))
        binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
        # bounds of the deformed mesh (our own vertices when present, else our LBS)
        verts = m.vertices if m.deforming else skinned_vertices(sk)
        model = UsdGeom.ModelAPI(skel_root)
        for t in range(self.T):
            model.SetExtentsHint(_extent(np.asarray(verts[t])), t)

    def _default_ground(self) -> MeshTrack:
        pts = [m.world_vertices(t) for m in self.scene.meshes for t in (0, self.T - 1)]
        allp = np.concatenate(pts) if pts else np.zeros((1, 3), np.float32)
        lo, hi = allp[:, :2].min(0) - 1.5, allp[:, :2].max(0) + 1.5
        v = np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0]], np.float32)
        return MeshTrack(name="Ground", faces=np.array([[0, 1, 2], [0, 2, 3]], np.int32), vertices=v,
                         segment="ground", material=Material(color=(0.5, 0.5, 0.5), roughness=0.9))

    # ----- materials
    def _texture_asset(self, m: MeshTrack) -> str:
        src = Path(m.material.texture).expanduser().resolve()
        if not src.is_file():
            raise FileNotFoundError(f"mesh {m.name}: texture {src} does not exist")
        if self.copy_textures:
            dst_dir = self.out_dir / "textures"
            dst_dir.mkdir(parents=True, exist_ok=True)
            dst = dst_dir / f"{Tf.MakeValidIdentifier(m.name)}{src.suffix.lower()}"
            shutil.copyfile(src, dst)
            return f"./textures/{dst.name}"
        try:
            rel = os.path.relpath(src, self.out_dir).replace(os.sep, "/")
        except ValueError:  # other drive (Windows)
            return src.as_posix()
        return rel if rel.startswith("../") else f"./{rel}"

    def _material(self, prim: Usd.Prim, m: MeshTrack) -> None:
        T = Sdf.ValueTypeNames
        mat_path = self.root.AppendChild("Looks").AppendChild(self.look_names(f"{m.name}_mat"))
        if not self.stage.GetPrimAtPath(mat_path.GetParentPath()):
            UsdGeom.Scope.Define(self.stage, mat_path.GetParentPath())
        mat = UsdShade.Material.Define(self.stage, mat_path)
        surf = UsdShade.Shader.Define(self.stage, mat_path.AppendChild("PreviewSurface"))
        surf.CreateIdAttr("UsdPreviewSurface")
        surf.CreateInput("roughness", T.Float).Set(float(m.material.roughness))
        surf.CreateInput("metallic", T.Float).Set(0.0)
        mat.CreateSurfaceOutput().ConnectToSource(surf.ConnectableAPI(), "surface")
        diffuse = surf.CreateInput("diffuseColor", T.Color3f)
        if m.material.texture:
            if m.uvs is None and m.corner_uvs is None:
                raise ValueError(f"mesh {m.name}: material has texture {m.material.texture} but the mesh has no uvs")
            reader = UsdShade.Shader.Define(self.stage, mat_path.AppendChild("stReader"))
            reader.CreateIdAttr("UsdPrimvarReader_float2")
            reader.CreateInput("varname", T.String).Set("st")
            reader.CreateOutput("result", T.Float2)
            tex = UsdShade.Shader.Define(self.stage, mat_path.AppendChild("DiffuseTexture"))
            tex.CreateIdAttr("UsdUVTexture")
            tex.CreateInput("file", T.Asset).Set(Sdf.AssetPath(self._texture_asset(m)))
            tex.CreateInput("st", T.Float2).ConnectToSource(reader.ConnectableAPI(), "result")
            tex.CreateInput("wrapS", T.Token).Set("repeat")
            tex.CreateInput("wrapT", T.Token).Set("repeat")
            tex.CreateInput("sourceColorSpace", T.Token).Set("sRGB")
            tex.CreateOutput("rgb", T.Float3)
            diffuse.ConnectToSource(tex.ConnectableAPI(), "rgb")
        elif "contact" in m.labels and self.heat_map:  # shade with the contact heat map (displayColor)
            reader = UsdShade.Shader.Define(self.stage, mat_path.AppendChild("displayColorReader"))
            reader.CreateIdAttr("UsdPrimvarReader_float3")
            reader.CreateInput("varname", T.String).Set("displayColor")
            reader.CreateInput("fallback", T.Float3).Set(Gf.Vec3f(*map(float, m.material.color)))
            reader.CreateOutput("result", T.Float3)
            diffuse.ConnectToSource(reader.ConnectableAPI(), "result")
        else:
            diffuse.Set(Gf.Vec3f(*map(float, m.material.color)))
        UsdShade.MaterialBindingAPI.Apply(prim).Bind(mat)

    # ----- cameras
    def _camera(self, c: Camera) -> None:
        scope = self.root.AppendChild("Cameras")
        if not self.stage.GetPrimAtPath(scope):
            UsdGeom.Scope.Define(self.stage, scope)
            self.cam_names = _Names()
        cam = UsdGeom.Camera.Define(self.stage, scope.AppendChild(self.cam_names(c.name)))
        for k, v in usd_camera_intrinsics(c.K, c.width, c.height).items():
            cam.GetPrim().GetAttribute(k).Set(v)
        cam.CreateProjectionAttr(UsdGeom.Tokens.perspective)
        cam.CreateClippingRangeAttr(Gf.Vec2f(float(c.near), float(c.far)))
        prim = cam.GetPrim()
        prim.CreateAttribute("saga:K", Sdf.ValueTypeNames.Matrix3d, custom=True).Set(Gf.Matrix3d(
            np.asarray(c.K, np.float64).tolist()))
        prim.CreateAttribute("saga:imageSize", Sdf.ValueTypeNames.Int2, custom=True).Set(Gf.Vec2i(c.width, c.height))
        prim.CreateAttribute("saga:name", Sdf.ValueTypeNames.String, custom=True).Set(c.name)
        # the lens model: UsdGeom.Camera is a pinhole; a fisheye's projection is only in these attributes
        # (its focalLength / apertures are the pinhole with the same K: exact at the principal point only)
        fisheye = c.lens is not None and c.lens.fisheye
        prim.CreateAttribute("saga:lens", Sdf.ValueTypeNames.Token, custom=True).Set(
            "fisheye_equidistant" if fisheye else "pinhole")
        if fisheye:
            prim.CreateAttribute("saga:lensMaxAngleDeg", Sdf.ValueTypeNames.Double, custom=True).Set(
                float(c.lens.max_angle_deg))
            prim.CreateAttribute("saga:opencvFisheyeD", Sdf.ValueTypeNames.Double4, custom=True).Set(
                Gf.Vec4d(0.0, 0.0, 0.0, 0.0))
        op = cam.AddTransformOp()
        c2w = c.cam_to_world @ _CV_TO_USD_CAM
        for t in range(self.T):
            op.Set(_gf_matrix(c2w[t]), t)


def usd_camera_intrinsics(K: np.ndarray, width: int, height: int) -> dict[str, float]:
    """OpenCV K for a width x height image -> UsdGeom.Camera attributes.

    USD gives lens and film values in tenths of a scene unit (so 1 = 100 mm at metersPerUnit 1;
    Blender reads them that way). USD's image window spans [-ap/2 + offset, ap/2 + offset] on the film
    at distance focalLength; the horizontal aperture is FILM_WIDTH_MM, so one pixel is
    FILM_WIDTH_MM / width mm wide and the focal length follows from fx.
    """
    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    to_usd = 1.0 / (100.0 * METERS_PER_UNIT)  # mm -> tenths of a scene unit
    focal = fx * FILM_WIDTH_MM / width  # mm
    mm_x, mm_y = focal / fx, focal / fy  # film mm per pixel (differ only for non-square pixels)
    return {
        "focalLength": focal * to_usd,
        "horizontalAperture": width * mm_x * to_usd,
        "verticalAperture": height * mm_y * to_usd,
        # the principal ray sits at window centre - offset; image v runs down, film y up
        "horizontalApertureOffset": (width / 2.0 - cx) * mm_x * to_usd,
        "verticalApertureOffset": (cy - height / 2.0) * mm_y * to_usd,
    }


# --------------------------------------------------------------------------- public API

def _resolve_path(path: Union[str, Path], usda: bool) -> tuple[Path, dict]:
    path = Path(path)
    if path.is_dir() or path.suffix == "":
        path = (path / "scene") if path.is_dir() else path
        path = path.with_suffix(".usda" if usda else ".usdc")
    suf = path.suffix.lower()
    if suf not in (".usd", ".usda", ".usdc"):
        raise ValueError(f"{path}: USD file names end in .usd, .usda or .usdc")
    if usda and suf == ".usdc":
        raise ValueError(f"{path}: usda=True asks for text but the name ends in .usdc")
    args = {"format": "usda" if usda else "usdc"} if suf == ".usd" else {}
    return path, args


def export_usd(scene: AnimatedScene, path: Union[str, Path], mode: str = "skel", usda: bool = False,
               copy_textures: bool = False, ground_plane: bool = True, heat_map: bool = True) -> Path:
    """Write `scene` to a USD file and return its path.

    mode: 'skel' binds meshes that carry a Skeleton through UsdSkel (a SkelAnimation drives the
        bind mesh); 'points' writes every deforming mesh as a point cache. Meshes without a
        skeleton are point-cached in both modes.
    path: a file (.usdc, .usda or .usd) or a directory (-> <dir>/scene.usdc, .usda with usda=True).
    copy_textures: copy texture images next to the file (./textures/) instead of referencing
        them by relative path.
    ground_plane: add a z = 0 plane when the scene has no mesh with segment 'ground'.
    heat_map: copy 'contact' labels into a vertex displayColor (and shade with it); per-frame
        labels make this the largest part of the file (10 of 11 MB for 61 Anny frames).
    """
    if mode not in MODES:
        raise ValueError(f"export_usd: mode must be one of {MODES}, got {mode!r}")
    scene.validate()
    if scene.num_frames < 1:
        raise ValueError("export_usd: the scene has no frames")
    path, args = _resolve_path(path, usda)
    path.parent.mkdir(parents=True, exist_ok=True)
    if mode == "skel" and not any(m.skeleton is not None for m in scene.meshes):
        warnings.warn(f"{path}: skel mode but no mesh has a skeleton; deforming meshes are point-cached")
    stage = Usd.Stage.CreateInMemory()
    _Writer(scene, stage, mode, path.parent.resolve(), copy_textures, ground_plane, heat_map).write()
    # write next to the target, then rename, so readers never see a half-written file
    tmp = path.with_name(f".{path.stem}.partial{os.getpid()}{path.suffix}")
    try:
        if not stage.GetRootLayer().Export(str(tmp), args=args):
            raise OSError(f"{path}: USD could not write the file")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def validate_usd(path: Union[str, Path]) -> list[str]:
    """Errors (not warnings) that pxr's validators report for a USD file; [] when clean.

    Uses UsdValidation (usd-core >= 24.11) with every registered validator, else UsdUtils.ComplianceChecker.
    """
    path = str(path)
    stage = Usd.Stage.Open(path)
    if stage is None:
        return [f"{path}: USD cannot open the file"]
    try:
        from pxr import UsdValidation
    except ImportError:
        UsdValidation = None
    if UsdValidation is not None:
        reg = UsdValidation.ValidationRegistry()
        ctx = UsdValidation.ValidationContext(reg.GetOrLoadAllValidators())
        errors = ctx.Validate(stage)
        return [f"{e.GetName()}: {e.GetMessage()}" for e in errors
                if e.GetType() == UsdValidation.ValidationErrorType.Error]
    from pxr import UsdUtils
    checker = UsdUtils.ComplianceChecker()
    checker.CheckCompliance(path)
    return list(checker.GetErrors()) + list(checker.GetFailedChecks())
