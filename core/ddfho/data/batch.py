"""The batch contract between datasets (:mod:`ddfho.data`) and models (:mod:`ddfho.model`).

A dataset item is a dict of tensors; the default collate stacks them into a batch
with a leading dimension B.  Shapes below are per item (R rays, M mirrored pairs,
P SDF query points).  Frames: "n" = the hand's normalised frame
(``docs/conventions.md``); the camera frame is OpenCV; the image is the crop.

=====================  ======================  ==============================================
key                    shape, dtype            meaning
=====================  ======================  ==============================================
image                  (3, S, S) float32       RGB crop in [0, 1] (models normalise it)
K                      (3, 3) float32          intrinsics of the crop (pixel-centre convention)
norm_to_cam            (4, 4) float32          normalised frame -> camera frame (similarity)
hand_to_norm           (4, 4) float32          hand frame (metres) -> normalised frame
joints_n               (21, 3) float32         extended hand joints, normalised frame
joint_frames_n         (16, 4, 4) float32      joint-to-normalised transforms (rotation, translation)
rays_o, rays_d         (R, 3) float32          ray origins / unit directions, normalised frame
rays_hit               (R,) float32            visibility GT (1 hit, 0 miss)
rays_dist              (R,) float32            distance GT, normalised units (0 for misses)
sym_a_o, sym_a_d       (M, 3) float32          mirrored pairs: rays B1 ...
sym_b_o, sym_b_d       (M, 3) float32          ... and their mirrors B2
sym_hit                (M,) float32            1 where B1 hits the object (GT), else 0
sym_mask               (M,) float32            1 where the pair is valid (symmetric object), else 0
points                 (P, 3) float32          SDF baseline only: query points, normalised frame
sdf                    (P,) float32            SDF baseline only: signed distance GT, normalised units
category               () int64                index into ddfho.shapes.CATEGORIES (-1 unknown)
index                  () int64                sample id
=====================  ======================  ==============================================
"""

IMAGE = "image"
K = "K"
NORM_TO_CAM = "norm_to_cam"
HAND_TO_NORM = "hand_to_norm"
JOINTS_N = "joints_n"
JOINT_FRAMES_N = "joint_frames_n"
RAYS_O, RAYS_D, RAYS_HIT, RAYS_DIST = "rays_o", "rays_d", "rays_hit", "rays_dist"
SYM_A_O, SYM_A_D, SYM_B_O, SYM_B_D = "sym_a_o", "sym_a_d", "sym_b_o", "sym_b_d"
SYM_HIT, SYM_MASK = "sym_hit", "sym_mask"
POINTS, SDF = "points", "sdf"
CATEGORY, INDEX = "category", "index"
