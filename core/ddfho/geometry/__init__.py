"""Geometry: cameras, Blender camera conversion, rotations, frames, rays, ray-bone
closest points and skeleton geodesics.

Torch-first and batched (any leading dims ``...``), metres and pixels; never imports
``bpy`` (:mod:`ddfho.geometry.blender_camera` takes plain numbers). Conventions are
in ``docs/conventions.md`` and in each module's docstring.

Imported lazily: :mod:`~ddfho.geometry.blender_camera` is numpy-only and is used
inside Blender, where torch is not installed.
"""

import importlib

_LAZY = {
    "blender_from_intrinsics": "ddfho.geometry.blender_camera",
    "blender_matrix_world_from_opencv": "ddfho.geometry.blender_camera",
    "blender_resolution": "ddfho.geometry.blender_camera",
    "flip_camera_axes": "ddfho.geometry.blender_camera",
    "intrinsics_from_blender": "ddfho.geometry.blender_camera",
    "opencv_from_blender_matrix_world": "ddfho.geometry.blender_camera",
    "Camera": "ddfho.geometry.camera",
    "backproject": "ddfho.geometry.camera",
    "camera_center": "ddfho.geometry.camera",
    "camera_to_world": "ddfho.geometry.camera",
    "grid_to_pixel": "ddfho.geometry.camera",
    "in_image": "ddfho.geometry.camera",
    "intrinsics": "ddfho.geometry.camera",
    "invert_transform": "ddfho.geometry.camera",
    "make_transform": "ddfho.geometry.camera",
    "pixel_to_grid": "ddfho.geometry.camera",
    "project": "ddfho.geometry.camera",
    "split_transform": "ddfho.geometry.camera",
    "world_to_camera": "ddfho.geometry.camera",
    "CENTER_OFFSET": "ddfho.geometry.frames",
    "NORMALISED_SCALE": "ddfho.geometry.frames",
    "hand_to_normalised": "ddfho.geometry.frames",
    "hand_to_normalised_directions": "ddfho.geometry.frames",
    "hand_to_normalised_distance": "ddfho.geometry.frames",
    "hand_to_world": "ddfho.geometry.frames",
    "normalised_center": "ddfho.geometry.frames",
    "normalised_to_hand": "ddfho.geometry.frames",
    "normalised_to_hand_directions": "ddfho.geometry.frames",
    "normalised_to_hand_distance": "ddfho.geometry.frames",
    "transform_directions": "ddfho.geometry.frames",
    "transform_points": "ddfho.geometry.frames",
    "world_to_hand": "ddfho.geometry.frames",
    "bone_lengths": "ddfho.geometry.geodesic",
    "joint_geodesic_matrix": "ddfho.geometry.geodesic",
    "nearest_joints_geodesic": "ddfho.geometry.geodesic",
    "point_to_joint_geodesic": "ddfho.geometry.geodesic",
    "ImageRay": "ddfho.geometry.rays",
    "clip_segment_to_front": "ddfho.geometry.rays",
    "image_ray": "ddfho.geometry.rays",
    "normalize": "ddfho.geometry.rays",
    "points_at": "ddfho.geometry.rays",
    "axis_angle_to_matrix": "ddfho.geometry.rotations",
    "axis_angle_to_quaternion": "ddfho.geometry.rotations",
    "matrix_to_axis_angle": "ddfho.geometry.rotations",
    "matrix_to_quaternion": "ddfho.geometry.rotations",
    "quaternion_to_axis_angle": "ddfho.geometry.rotations",
    "quaternion_to_matrix": "ddfho.geometry.rotations",
    "skew": "ddfho.geometry.rotations",
    "bone_endpoints": "ddfho.geometry.segments",
    "closest_bone": "ddfho.geometry.segments",
    "closest_points_ray_segment": "ddfho.geometry.segments",
}

__all__ = [
    # camera
    "Camera", "intrinsics", "project", "backproject", "world_to_camera", "camera_to_world",
    "camera_center", "make_transform", "split_transform", "invert_transform",
    "pixel_to_grid", "grid_to_pixel", "in_image",
    # blender camera (numpy)
    "opencv_from_blender_matrix_world", "blender_matrix_world_from_opencv",
    "intrinsics_from_blender", "blender_from_intrinsics", "blender_resolution", "flip_camera_axes",
    # rotations
    "axis_angle_to_matrix", "matrix_to_axis_angle", "axis_angle_to_quaternion",
    "quaternion_to_axis_angle", "matrix_to_quaternion", "quaternion_to_matrix", "skew",
    # frames
    "hand_to_world", "world_to_hand", "transform_points", "transform_directions",
    "NORMALISED_SCALE", "CENTER_OFFSET", "normalised_center", "hand_to_normalised",
    "normalised_to_hand", "hand_to_normalised_directions", "normalised_to_hand_directions",
    "hand_to_normalised_distance", "normalised_to_hand_distance",
    # rays
    "normalize", "points_at", "clip_segment_to_front", "image_ray", "ImageRay",
    # segments
    "closest_points_ray_segment", "closest_bone", "bone_endpoints",
    # geodesic
    "joint_geodesic_matrix", "point_to_joint_geodesic", "nearest_joints_geodesic", "bone_lengths",
]


def __getattr__(name):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'ddfho.geometry' has no attribute '{name}'")
