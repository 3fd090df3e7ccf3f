"""Geometry of savo: rotations, rigid transforms, the pinhole camera, inverse warping, alignment.

Frame conventions (the project's contract, used everywhere):

- Camera frame: x right, y down, z forward (OpenCV / KITTI).
- Pixels: ``(u, v)`` = (column, row); pixel centres at integer coordinates, ``u = 0`` is
  the centre of the first column (as KITTI's P matrices assume). A camera point ``X``
  projects to ``(u, v, 1) ~ K X``. Resizing an image from (h0, w0) to (h1, w1) maps
  ``fx' = fx * w1/w0`` and ``cx' = (cx + 0.5) * w1/w0 - 0.5`` (the same for y).
- Transforms are 4x4 ``[[R, t], [0, 0, 0, 1]]`` acting on column vectors, ``p -> R p + t``.
- KITTI pose ``i`` is the camera-to-world transform of the camera at frame ``i``. The
  transform that maps points of target camera ``t`` into source camera ``s`` is
  ``T_s_t = inv(pose[s]) @ pose[t]`` (:func:`relative_pose`). For a consecutive pair the
  networks predict ``T_{t-1}_t``; trajectories accumulate as
  ``pose[t] = pose[t-1] @ T_{t-1}_t``, and view synthesis warps frame t-1 into frame t
  with ``inverse_warp(img[t-1], depth[t], T_{t-1}_t, K)``.
- Euler angles ``(rx, ry, rz)`` in radians, ``R = Rz(rz) @ Ry(ry) @ Rx(rx)``.
- 6-DoF pose vectors: ``[rx, ry, rz, tx, ty, tz]`` (Euler angles, then translation).

A camera that drives 1 m forward: a point 5 m ahead of the new camera is 6 m ahead of the
previous one; a point to the right of and below the optical axis (x, y > 0) projects right
of and below the principal point ``(cx, cy) = (31.5, 19.5)``:

>>> import torch
>>> from savo.geometry import pose_vec_to_mat, project, relative_pose
>>> poses = torch.stack([torch.eye(4), pose_vec_to_mat(torch.tensor([0.0, 0, 0, 0, 0, 1]))])
>>> T_0_1 = relative_pose(poses[0], poses[1])  # maps points of camera 1 into camera 0
>>> (T_0_1 @ torch.tensor([0.0, 0.0, 5.0, 1.0]))[:3].tolist()
[0.0, 0.0, 6.0]
>>> K = torch.tensor([[100.0, 0, 31.5], [0, 100.0, 19.5], [0, 0, 1]])
>>> pix, z = project(torch.tensor([1.0, 0.5, 5.0]).view(1, 3, 1, 1), K[None])
>>> pix.flatten().tolist(), z.flatten().tolist()  # (u, v) = (cx + fx x / z, cy + fy y / z)
([51.5, 29.5], [5.0])

Torch functions are batched over leading dimensions and differentiable; they run in float32
under any autocast (:func:`savo.geometry.precision.full_precision`: bf16 pixel coordinates
would sit on a 1-pixel grid). The trajectory alignment functions work on numpy float64.
"""

from savo.geometry.alignment import (
    ALIGNMENT_MODES,
    Alignment,
    AlignmentError,
    AlignmentMode,
    align_trajectory,
    apply_alignment_to_poses,
    least_squares_scale,
    umeyama_alignment,
)
from savo.geometry.camera import (
    backproject,
    crop_intrinsics,
    pixel_grid,
    project,
    resize_intrinsics,
    scale_intrinsics,
)
from savo.geometry.epipolar import fundamental_from_pose, sampson_distance
from savo.geometry.flow import chain_flows, invert_flow
from savo.geometry.transforms import (
    axis_angle_to_matrix,
    compose,
    euler_to_matrix,
    invert_pose,
    mat_to_pose_vec,
    matrix_to_axis_angle,
    matrix_to_euler,
    pose_vec_to_mat,
    relative_pose,
    rotation_angle,
    skew,
)
from savo.geometry.warp import MIN_WARP_DEPTH, inverse_warp, warp_depth

__all__ = [
    "euler_to_matrix",
    "matrix_to_euler",
    "pose_vec_to_mat",
    "mat_to_pose_vec",
    "invert_pose",
    "compose",
    "relative_pose",
    "chain_flows",
    "invert_flow",
    "fundamental_from_pose",
    "sampson_distance",
    "axis_angle_to_matrix",
    "matrix_to_axis_angle",
    "rotation_angle",
    "skew",
    "pixel_grid",
    "backproject",
    "project",
    "scale_intrinsics",
    "resize_intrinsics",
    "crop_intrinsics",
    "inverse_warp",
    "warp_depth",
    "MIN_WARP_DEPTH",
    "umeyama_alignment",
    "least_squares_scale",
    "align_trajectory",
    "apply_alignment_to_poses",
    "Alignment",
    "AlignmentError",
    "ALIGNMENT_MODES",
    "AlignmentMode",
]
