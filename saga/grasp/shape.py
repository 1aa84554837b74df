"""Shape analysis for choosing a grasp type: principal extents, wrap axes and handles.

All in the object's canonical frame, on its label points (O, 3) with outward normals and the
inward thickness of `saga.grasp.synthesize.prepare_object`.

- Principal extents: the point cloud's extent along its three principal axes. An object whose
  largest extent is under `SMALL` is small (precision grasp); one whose smallest extent is under
  `FLAT_THIN` and whose middle one is over `FLAT_WIDE` is flat (rim grasp).
- Wrap sites: at a site p (normal n) the object is cut by planes through p that contain n, one
  per direction d perpendicular to n (`N_DIRS` of them). Each cut keeps the slab |(x - p) . d| <
  `SLAB` and, of it, the points connected to p by steps under `LINK` (so a handle's cut leaves out
  the mug's wall). The cut's diameter is its largest extent in the plane perpendicular to d. The
  wrap axis of p is the d whose cut is narrowest; the site can be wrapped when that diameter is at
  most `WRAP_MAX`, the part is elongated along d (the cut's diameter at most `ELONGATED` x the
  widest cut through p) and the cut is about as deep along -n as it is wide (a ring, not the
  strip of a box face that the cut's links lost at its edges).
- Handles: wrap sites at most `HANDLE_MAX` across whose cut centre lies off the object's main
  body: farther from the principal long axis's line than half the object's extent across it
  (a mug's handle beside the cup, a drill's grip under the motor), or at the end of a part whose
  cut is much thinner than the object (a pan's handle). A bottle's neck lies on the long axis and
  is no handle.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SMALL = 0.085  # m, largest extent of a small object
FLAT_THIN, FLAT_WIDE = 0.035, 0.12  # m
N_DIRS = 8
SLAB = 0.006  # m, half thickness of a cut
LINK = 0.013  # m, neighbour step within a cut
WRAP_MAX = 0.105  # m, widest cross-section a hand wraps (a 10 cm can)
ELONGATED = 0.8
HANDLE_MAX = 0.05  # m
SITES = 200  # sites analysed per object (farthest-point subset of the label points)
CLOUD = 700  # label points the cuts are made of (farthest-point subset)


@dataclass
class ObjectShape:
    """extents (3,) principal extents, largest first, m; axes (3, 3) rows the principal directions;
    centre (3,); small, flat: bool; sites (S,) label point ids; axis (S, 3) wrap axis per site;
    width (S,) narrowest cut diameter, m; cut_centre (S, 3) that cut's centroid; wrap, handle (S,) bool;
    cuts: list of S arrays, each cut's label point ids."""
    extents: np.ndarray
    axes: np.ndarray
    centre: np.ndarray
    small: bool
    flat: bool
    sites: np.ndarray
    axis: np.ndarray
    width: np.ndarray
    cut_centre: np.ndarray
    wrap: np.ndarray
    handle: np.ndarray
    cuts: list


def principal_frame(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(O, 3) -> centre (3,), axes (3, 3) rows (largest extent first), extents (3,)."""
    c = points.mean(0)
    _, _, Vt = np.linalg.svd(points - c, full_matrices=False)
    proj = (points - c) @ Vt.T
    ext = proj.max(0) - proj.min(0)
    order = np.argsort(-ext)
    return c, Vt[order], ext[order]


def _component(pts: np.ndarray, seed: int, link: float) -> np.ndarray:
    """Indices (into pts (M, 3)) connected to pts[seed] by steps shorter than link."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    d = ((pts[:, None] - pts[None]) ** 2).sum(-1) < link * link
    _, lab = connected_components(csr_matrix(d), directed=False)
    return np.nonzero(lab == lab[seed])[0]


def _diameter(x: np.ndarray) -> float:
    """Largest pairwise distance of (M, 2|3) points (M small)."""
    if len(x) < 2:
        return 0.0
    return float(np.sqrt(((x[:, None] - x[None]) ** 2).sum(-1).max()))


def _fps(points: np.ndarray, k: int) -> np.ndarray:
    idx = [0]
    d = np.linalg.norm(points - points[0], axis=1)
    for _ in range(min(k, len(points)) - 1):
        i = int(d.argmax())
        idx.append(i)
        d = np.minimum(d, np.linalg.norm(points - points[i], axis=1))
    return np.array(idx)


def analyze_shape(points: np.ndarray, normals: np.ndarray, n_sites: int = SITES) -> ObjectShape:
    """points, normals (O, 3) canonical frame -> ObjectShape."""
    P_all = np.asarray(points, np.float64)
    centre, axes, ext = principal_frame(P_all)
    cloud = _fps(P_all, CLOUD)
    P, N = P_all[cloud], np.asarray(normals, np.float64)[cloud]
    # the cut's slab and neighbour step follow the cloud's spacing (a cereal box's points lie ~1.5 cm apart)
    nn = np.sort(np.linalg.norm(P[:, None] - P[None], axis=-1), 1)[:, 1]
    spacing = float(np.median(nn))
    slab, link = max(SLAB, spacing), max(LINK, 3.0 * spacing)
    sites = np.arange(min(n_sites, len(P)))  # the first farthest points: spread over the object
    S = len(sites)
    axis = np.zeros((S, 3))
    width = np.full(S, np.inf)
    cut_centre = np.zeros((S, 3))
    widest = np.zeros(S)
    depth = np.zeros(S)
    cuts = []
    for s, i in enumerate(sites):
        p, n = P[i], N[i]
        t1 = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(n, t1)
        near = np.nonzero(np.linalg.norm(P - p, axis=1) < 0.16)[0]
        best = None
        for k in range(N_DIRS):
            th = np.pi * k / N_DIRS
            d = np.cos(th) * t1 + np.sin(th) * t2
            sl = near[np.abs((P[near] - p) @ d) < slab]
            seed = int(np.nonzero(sl == i)[0][0])
            comp = sl[_component(P[sl], seed, link)]
            if len(comp) < 6:  # too few points to tell the section's size
                continue
            x = P[comp] - np.outer((P[comp] - p) @ d, d)
            w = _diameter(x)
            widest[s] = max(widest[s], w)
            if w < width[s]:
                width[s], axis[s], best = w, d, comp
        best = np.array([i]) if best is None else best
        cut_centre[s] = P[best].mean(0)
        depth[s] = float(((p - P[best]) @ n).max())
        cuts.append(cloud[best])
    # a section the hand can close around: narrow, elongated, and about as deep (along -n) as wide
    # (a box face's strip cut off at its edges is wide and flat)
    wrap = (width <= WRAP_MAX) & (width <= ELONGATED * widest) & (depth >= 0.5 * width)
    # handles: thin wrap sites off the main body
    rel = cut_centre - centre
    off_axis = np.linalg.norm(rel - np.outer(rel @ axes[0], axes[0]), axis=1)
    across = 0.5 * ext[1]
    along = np.abs(rel @ axes[0])
    handle = wrap & (width <= HANDLE_MAX) & (
        (off_axis > across) | ((width < 0.35 * ext[1]) & (along > 0.2 * ext[0])))
    return ObjectShape(extents=ext, axes=axes, centre=centre, small=bool(ext[0] < SMALL),
                       flat=bool(ext[2] < FLAT_THIN and ext[1] > FLAT_WIDE), sites=cloud[sites], axis=axis, width=width,
                       cut_centre=cut_centre, wrap=wrap, handle=handle, cuts=cuts)
