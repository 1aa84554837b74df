"""Contact labels from distance thresholds.

Thresholds (metres), chosen to match GRAB/SAGA-style pipelines:

* BODY_CONTACT_M = 5 mm: a body vertex is in contact with the object when its signed
  distance to the object surface is <= 5 mm (penetration counts as contact). GRAB-style
  per-vertex contact annotations use a few-millimetre proximity threshold; 5 mm is
  also the "minimal contact" threshold of `saga.metrics.contact_ratio`.
* OBJECT_CONTACT_M = 5 mm: an object point is in contact when its signed distance to
  the body surface (nearest vertex + normal, as the paper's S) is <= 5 mm. Anny's hand
  vertices are ~2-4 mm apart, so the nearest-vertex distance over-estimates the surface
  distance by < 2 mm.
* MARKER_CONTACT_M = 1 cm: SAGA's markers are a sparse subset of body vertices, so a
  finger-pad marker of a stable grasp sits a few mm off the object; 1 cm keeps the
  label stable to the marker's exact placement and is SAGA's palm-proximity radius.
"""
from __future__ import annotations

import torch

from .distance import signed_distance_to_vertices, vertex_normals
from .sdf import SDFGrid

__all__ = [
    "BODY_CONTACT_M", "OBJECT_CONTACT_M", "MARKER_CONTACT_M",
    "contact_labels", "body_contact_labels", "marker_contact_labels", "object_contact_labels",
]

BODY_CONTACT_M = 0.005
OBJECT_CONTACT_M = 0.005
MARKER_CONTACT_M = 0.01


def contact_labels(signed_distance: torch.Tensor, threshold: float) -> torch.Tensor:
    """In contact where the signed distance (negative inside) is <= threshold: bool, same shape."""
    return signed_distance <= threshold


def body_contact_labels(body_verts: torch.Tensor, sdf: SDFGrid, pose: torch.Tensor | None = None,
                        threshold: float = BODY_CONTACT_M) -> torch.Tensor:
    """Body vertices (B, V, 3) -> bool (B, V): within `threshold` of the object's surface."""
    return contact_labels(sdf.query(body_verts, pose), threshold)


def marker_contact_labels(markers: torch.Tensor, sdf: SDFGrid, pose: torch.Tensor | None = None,
                          threshold: float = MARKER_CONTACT_M) -> torch.Tensor:
    """Markers (B, M, 3) -> bool (B, M): within `threshold` of the object's surface."""
    return contact_labels(sdf.query(markers, pose), threshold)


def object_contact_labels(object_points: torch.Tensor, body_verts: torch.Tensor, body_faces: torch.Tensor | None = None,
                          body_normals: torch.Tensor | None = None, threshold: float = OBJECT_CONTACT_M) -> torch.Tensor:
    """Object points (B, N, 3) -> bool (B, N): within `threshold` of the body surface (B, V, 3).

    Give either body_faces (F, 3) (normals are computed) or body_normals (B, V, 3).
    """
    if body_normals is None:
        if body_faces is None:
            raise ValueError("object_contact_labels: need body_faces or body_normals")
        body_normals = vertex_normals(body_verts, body_faces)
    return contact_labels(signed_distance_to_vertices(object_points, body_verts, body_normals), threshold)
