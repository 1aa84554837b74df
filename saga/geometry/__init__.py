"""Contact geometry shared by the optimizers and the metrics (torch, batched, CPU-friendly)."""
from .contact import (
    BODY_CONTACT_M,
    MARKER_CONTACT_M,
    OBJECT_CONTACT_M,
    body_contact_labels,
    contact_labels,
    marker_contact_labels,
    object_contact_labels,
)
from .distance import nearest, point_cloud_distance, signed_distance_to_vertices, vertex_normals
from .mesh_query import mesh_signed_distance
from .sdf import SDFGrid, default_cache_dir

__all__ = [
    "SDFGrid", "default_cache_dir", "mesh_signed_distance",
    "nearest", "point_cloud_distance", "signed_distance_to_vertices", "vertex_normals",
    "contact_labels", "body_contact_labels", "marker_contact_labels", "object_contact_labels",
    "BODY_CONTACT_M", "OBJECT_CONTACT_M", "MARKER_CONTACT_M",
]
