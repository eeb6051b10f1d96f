"""AprilTag (tag36h11) images for the blocks' top and bottom faces.

Convention (shared by the block models and the pose estimator):

- Family tag36h11 (``cv2.aruco.DICT_APRILTAG_36h11``, 587 ids); tag id = block id.
- On a face of side ``s`` the tag's black square (the 8 x 8-cell marker including its black
  border) has side ``TAG_FRACTION * s``, centred, inside a white margin.
- **Top face** (+z of the block), seen from above: image right = block +x, image up = block +y,
  so the tag reads normally from above.
- **Bottom face** (-z of the block), seen from below (e.g. a camera under a transparent table):
  image right = block +x, image up = block -y, so the tag reads normally (not mirrored) from
  below too.
- **Side faces** of a cube (normal +x, -x, +y, -y) carry the same tag, so a cube that rolled onto
  a side still shows a tag to the camera under the table (and to one above). Seen from outside
  each face, image right / image up are the block axes ``SIDE_FACE_AXES[face]``: chosen so that
  the face lying down reads like a bottom face (image right = world +x, image up = world -y at
  zero yaw) and, for a roll about the block's x axis, the estimated yaw is the block's yaw.

A detector that returns the tag's corners in the image order top-left, top-right,
bottom-right, bottom-left (OpenCV's order) therefore sees, on the top face, corners at
block-frame (-h, +h), (+h, +h), (+h, -h), (-h, -h), and on the bottom face corners at
(-h, -h), (+h, -h), (+h, +h), (-h, +h), with ``h = TAG_FRACTION * s / 2`` (x, y in the block frame).
"""

from __future__ import annotations

import numpy as np

TAG_FAMILY = "tag36h11"
TAG_FRACTION = 0.8
NUM_TAG_IDS = 587
SIDE_FACE_AXES = {
    "+x": ((0, 0, 1), (0, -1, 0)),
    "-x": ((0, 0, -1), (0, -1, 0)),
    "+y": ((1, 0, 0), (0, 0, -1)),
    "-y": ((1, 0, 0), (0, 0, 1)),
}
"""Side face (outward normal) -> (image right, image up) as block-frame unit axes, seen from outside."""
_MARKER_CELLS = 8  # tag36h11 as OpenCV draws it: 6 x 6 data cells + a one-cell black border


def _dictionary():
    import cv2

    return cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)


def check_tag_id(tag_id: int) -> int:
    """``tag_id`` as an int, or ValueError if tag36h11 has no such id."""
    if int(tag_id) != tag_id or not 0 <= int(tag_id) < NUM_TAG_IDS:
        raise ValueError(f"tag id must be an integer in [0, {NUM_TAG_IDS - 1}] (tag36h11), got {tag_id!r}")
    return int(tag_id)


def tag_image(tag_id: int, pixels: int) -> np.ndarray:
    """The top-face image of tag ``tag_id``: ``pixels`` x ``pixels`` uint8 gray, white margin.

    The black square spans ``TAG_FRACTION`` of the side (rounded to whole pixels per cell),
    centred; rows run from the face's +y edge (row 0) to its -y edge, columns from -x to +x.
    """
    import cv2

    tag_id = check_tag_id(tag_id)
    if pixels < 4 * _MARKER_CELLS:
        raise ValueError(f"pixels must be >= {4 * _MARKER_CELLS}, got {pixels}")
    cell = max(1, int(round(TAG_FRACTION * pixels / _MARKER_CELLS)))
    side = cell * _MARKER_CELLS
    marker = cv2.aruco.generateImageMarker(_dictionary(), tag_id, _MARKER_CELLS)
    marker = np.kron(marker, np.ones((cell, cell), dtype=np.uint8))
    image = np.full((pixels, pixels), 255, dtype=np.uint8)
    offset = (pixels - side) // 2
    image[offset:offset + side, offset:offset + side] = marker
    return image


def bottom_tag_image(tag_id: int, pixels: int) -> np.ndarray:
    """The bottom face's texture as laid out in the block frame seen from *above*.

    Seen from below the bottom tag reads normally with image up = block -y; seen from above
    through the block (x right, y up) the same face is the top image flipped upside down.
    """
    return np.ascontiguousarray(tag_image(tag_id, pixels)[::-1, :])


def tag_corners_block_frame(face: str, face_side_m: float) -> np.ndarray:
    """(4, 2) block-frame x, y of the tag's black-square corners in OpenCV detection order.

    ``face`` is ``"top"`` or ``"bottom"``; order: image top-left, top-right, bottom-right,
    bottom-left as seen by a camera from that face's side, reading the tag upright.
    """
    h = TAG_FRACTION * face_side_m / 2
    if face == "top":
        return np.array([[-h, h], [h, h], [h, -h], [-h, -h]])
    if face == "bottom":
        return np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
    raise ValueError(f"face must be 'top' or 'bottom', got {face!r}")
