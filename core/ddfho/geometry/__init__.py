"""Geometry: cameras, Blender camera conversion, rotations, frames, rays, ray-bone
closest points and skeleton geodesics.

Torch-first and batched (any leading dims ``...``), metres and pixels; never imports
``bpy`` (:mod:`ddfho.geometry.blender_camera` takes plain numbers). Conventions are
in ``docs/conventions.md`` and in each module's docstring.
"""

from ddfho.geometry.blender_camera import (
    blender_from_intrinsics,
    blender_matrix_world_from_opencv,
    blender_resolution,
    flip_camera_axes,
    intrinsics_from_blender,
    opencv_from_blender_matrix_world,
)
from ddfho.geometry.camera import (
    Camera,
    backproject,
    camera_center,
    camera_to_world,
    grid_to_pixel,
    in_image,
    intrinsics,
    invert_transform,
    make_transform,
    pixel_to_grid,
    project,
    split_transform,
    world_to_camera,
)
from ddfho.geometry.frames import (
    CENTER_OFFSET,
    NORMALISED_SCALE,
    hand_to_normalised,
    hand_to_normalised_directions,
    hand_to_normalised_distance,
    hand_to_world,
    normalised_center,
    normalised_to_hand,
    normalised_to_hand_directions,
    normalised_to_hand_distance,
    transform_directions,
    transform_points,
    world_to_hand,
)
from ddfho.geometry.geodesic import (
    bone_lengths,
    joint_geodesic_matrix,
    nearest_joints_geodesic,
    point_to_joint_geodesic,
)
from ddfho.geometry.rays import ImageRay, clip_segment_to_front, image_ray, normalize, points_at
from ddfho.geometry.rotations import (
    axis_angle_to_matrix,
    axis_angle_to_quaternion,
    matrix_to_axis_angle,
    matrix_to_quaternion,
    quaternion_to_axis_angle,
    quaternion_to_matrix,
    skew,
)
from ddfho.geometry.segments import bone_endpoints, closest_bone, closest_points_ray_segment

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
