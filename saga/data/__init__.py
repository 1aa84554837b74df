"""Mocap ingestion: readers (ASF/AMC, BVH, AMP npz), retargeting onto Anny, 2-second windows."""
from saga.data.clip import Clip

__all__ = ["Clip"]
