"""Grasp synthesis: hand poses that hold a given object (approach and close, with
contact and penetration figures).  See :mod:`ddfho.grasp.synthesis`."""

from ddfho.grasp.sdf import ObjectSDF
from ddfho.grasp.synthesis import CATEGORY_GRASP_MIX, GRASP_TYPES, Grasp, GraspSynthesizer

__all__ = ["CATEGORY_GRASP_MIX", "GRASP_TYPES", "Grasp", "GraspSynthesizer", "ObjectSDF"]
