"""Target detection in the camera image: the camera node's core (docs/algorithms.md A.5 and D).

Targets are balls of saturated colour (core.appearance); floor, walls, ceiling and robots are
grey. So: convert to HSV, keep saturated pixels, give each the class whose hue is nearest
(thresholds derived from the appearance table, :func:`colour_classes`), and take every
8-connected blob of one class above ``min_area_px`` as a target.

What a detection reports (conventions of core.camera, shared with camera_render and camera/features):
- ``u, v``: the image of the ball's CENTRE in pixels about the principal point (u - cx, v - cy;
  u right, v down). This is the point feature s of IBVS (docs/algorithms.md D), s = (u / fx, v / fy).
  It is not the blob centroid: a ball off the optical axis images as an ellipse stretched away
  from the principal point, whose centroid lies up to ~1 px farther out than the centre's image.
- ``radius``: fx * R / Z, with Z the depth of the ball's centre along the optical axis: close to
  the radius of the ball's image (on the axis that is fx tan(beta) and this fx sin(beta), beta the
  half-angle the ball subtends; 1 % apart at 1.1 m). With it Z = fx * R / radius for a ball of
  known radius R (:func:`range_from_radius`), exactly, wherever the ball is in the image.

How (choice): the rays through a sphere's outline form a right circular cone about the direction
a of its centre with half-angle beta, r.a = cos(beta) for each unit outline ray r. With
w = a / cos(beta) this is linear, r.w = 1, so a least-squares fit over the outline points gives
a, beta and from them u, v, radius. Outline points are the "crack" points midway between each
blob pixel and its 4-neighbours outside the blob (no half-pixel inward bias). Only outline
points against floor, walls or ceiling are used: those on the image border (ball cut by the
border) and those against a robot (dark, below ``value_dark``) or another target (which may be
in front) are left out, so a ball cut by the border or partly hidden is still fitted from its
true outline as long as a large enough arc (``min_arc``) remains. Otherwise it falls back to all
in-image outline points, then to the blob's moment centroid and sqrt(area / pi).
Limits: two overlapping balls of one colour merge into one blob.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from swarm_tracking.core.appearance import (
    CEILING_RGB,
    FLOOR_RGB,
    ROBOT_RGB,
    ROBOT_TOP_RGB,
    TARGET_APPEARANCES,
    WALL_RGB,
)
from swarm_tracking.core.camera import Intrinsics, MountedCamera
from swarm_tracking.core.observation.fits import lstsq_solution, vector_norm

#: How a detection's centre and radius were obtained (Detection.fit).
FIT_OUTLINE = 0  # cone fit on the outline against scenery only (the normal case)
FIT_ALL_EDGES = 1  # cone fit including outline against robots / other targets (may be biased)
FIT_MOMENTS = 2  # moment centroid and sqrt(area / pi) (too little outline for a fit)

# Outline neighbour kinds (index into the padded neighbour map).
_SCENERY, _OCCLUDER, _OUTSIDE = 0, 1, 2
_NO_CLASS = 255


@dataclass(frozen=True)
class Detection:
    """One target blob. u, v, radius in pixels (conventions in the module docstring)."""

    class_id: int
    u: float  # centre's image about the principal point, right positive
    v: float  # down positive
    radius: float  # fx * R / Z
    area: float  # blob pixels
    touches_border: bool  # blob reaches the image border (cut)
    occluded: bool  # part of its outline borders a robot or another target: may be partly hidden
    fit: int  # FIT_OUTLINE / FIT_ALL_EDGES / FIT_MOMENTS


#: Structured dtype of detections, e.g. for a PointCloud2 of camera/features.
DETECTION_DTYPE = np.dtype(
    [
        ("u", "f4"),
        ("v", "f4"),
        ("radius", "f4"),
        ("class_id", "i4"),
        ("area", "f4"),
        ("touches_border", "u1"),
        ("occluded", "u1"),
        ("fit", "u1"),
    ]
)


def detections_to_array(detections: Sequence[Detection]) -> np.ndarray:
    """Detections as a structured array of DETECTION_DTYPE."""
    out = np.zeros(len(detections), dtype=DETECTION_DTYPE)
    for i, d in enumerate(detections):
        out[i] = (d.u, d.v, d.radius, d.class_id, d.area, d.touches_border, d.occluded, d.fit)
    return out


# --------------------------------------------------------------------------- colour classes


@dataclass(frozen=True)
class ColourClasses:
    """HSV segmentation derived from the appearance table (OpenCV HSV: H 0..179, S and V 0..255)."""

    class_ids: tuple[int, ...]  # class id of each table entry
    hues: tuple[int, ...]  # its OpenCV hue
    hue_lut: np.ndarray  # (256,) uint8: hue -> index into class_ids, 255 = no class
    saturation_min: int
    value_min: int
    value_dark: int  # below: a robot (a possible occluder)


def _hsv(rgb_colours: Sequence[Sequence[int]]) -> np.ndarray:
    return cv2.cvtColor(np.array([rgb_colours], dtype=np.uint8), cv2.COLOR_RGB2HSV)[0].astype(int)


def colour_classes(
    appearances: Mapping[str, tuple[int, tuple[int, int, int]]] | None = None,
    max_hue_window: int = 15,
) -> ColourClasses:
    """Thresholds from the appearance and scenery colours (choice, argued per threshold below)."""
    if appearances is None:
        return _default_colour_classes(max_hue_window)
    return _build_colour_classes(tuple((cid, tuple(rgb)) for cid, rgb in appearances.values()), max_hue_window)


@lru_cache(maxsize=4)
def _default_colour_classes(max_hue_window: int) -> ColourClasses:
    table = tuple((cid, tuple(rgb)) for cid, rgb in TARGET_APPEARANCES.values())
    return _build_colour_classes(table, max_hue_window)


def _build_colour_classes(table, max_hue_window) -> ColourClasses:
    ids = tuple(int(cid) for cid, _ in table)
    target_hsv = _hsv([rgb for _, rgb in table])
    scenery_hsv = _hsv([FLOOR_RGB, CEILING_RGB, WALL_RGB, ROBOT_RGB, ROBOT_TOP_RGB])
    robot_hsv = _hsv([ROBOT_RGB, ROBOT_TOP_RGB])
    background_hsv = _hsv([FLOOR_RGB, CEILING_RGB, WALL_RGB])
    hues = target_hsv[:, 0]
    # Hue: each class owns the hues nearer to it than to any other class (circular, period 180),
    # capped at +-max_hue_window so an unlisted colour is not forced into a class.
    h = np.arange(256)[:, None]
    dist = np.abs((h - hues[None, :] + 90) % 180 - 90)
    nearest = dist.argmin(axis=1)
    lut = np.where((dist.min(axis=1) <= max_hue_window) & (h[:, 0] < 180), nearest, _NO_CLASS).astype(np.uint8)
    # Saturation: halfway between the most saturated scenery and the least saturated target.
    saturation_min = int(round((scenery_hsv[:, 1].max() + target_hsv[:, 1].min()) / 2))
    # Value: half the darkest target, so dark noise never counts as colour.
    value_min = int(round(target_hsv[:, 2].min() / 2))
    # Robots are the dark scenery: halfway between the brightest robot grey and the darkest background.
    value_dark = int(round((robot_hsv[:, 2].max() + background_hsv[:, 2].min()) / 2))
    return ColourClasses(ids, tuple(int(x) for x in hues), lut, saturation_min, value_min, value_dark)


# --------------------------------------------------------------------------- the fit


def _cone_fit(points_uv: np.ndarray, camera: Intrinsics) -> tuple[float, float, float] | None:
    """Sphere outline points (n, 2) in pixels -> (u, v about the principal point, fx R / Z) or None."""
    x = (points_uv[:, 0] - camera.cx) / camera.fx
    y = (points_uv[:, 1] - camera.cy) / camera.fy
    rays = np.empty((len(x), 3))
    rays[:, 0], rays[:, 1], rays[:, 2] = x, y, 1.0
    rays /= np.sqrt(np.einsum("ij,ij->i", rays, rays))[:, None]
    w = lstsq_solution(rays, np.ones(len(rays)))  # np.linalg.lstsq's kernel, bit for bit
    norm = vector_norm(w)
    if not norm > 1.0:
        return None
    a = w / norm
    if a[2] <= 1e-6:
        return None
    sin_beta = math.sqrt(1.0 - 1.0 / (norm * norm))
    return camera.fx * a[0] / a[2], camera.fy * a[1] / a[2], camera.fx * sin_beta / a[2]


def _arc_covered(points_uv: np.ndarray, centre_uv: tuple[float, float]) -> float:
    """Angle (rad) of the outline arc the points cover around the centre: 2 pi minus the largest gap."""
    angles = np.sort(np.arctan2(points_uv[:, 1] - centre_uv[1], points_uv[:, 0] - centre_uv[0]))
    gaps = np.diff(np.concatenate([angles, angles[:1] + 2.0 * np.pi]))
    return float(2.0 * np.pi - gaps.max())


_CRACK_STEPS = ((0, 1), (0, -1), (1, 0), (-1, 0))  # (row, column) step to the pixel beyond a crack
_CRACK_ROWS = np.array([step[0] for step in _CRACK_STEPS])
_CRACK_COLS = np.array([step[1] for step in _CRACK_STEPS])


def _outline(blob_pad: np.ndarray, kind_pad: np.ndarray, x0: int, y0: int) -> tuple[np.ndarray, np.ndarray]:
    """Crack points (n, 2) in image pixels and the kind of pixel beyond each.

    blob_pad, kind_pad: the blob's bounding box plus a one-pixel ring (padded image coordinates).
    """
    inner = blob_pad[1:-1, 1:-1]
    h, w = inner.shape
    # Speed (issue 9): the four directions' crack masks in one (4, h, w) array, so one nonzero gives
    # the points in the same order as one pass per direction (direction, then row, then column).
    cracks = np.empty((4, h, w), dtype=bool)
    for i, (step_r, step_c) in enumerate(_CRACK_STEPS):
        beyond = blob_pad[1 + step_r : h + 1 + step_r, 1 + step_c : w + 1 + step_c]
        np.greater(inner, beyond, out=cracks[i])  # inner & ~beyond
    direction, rows, cols = np.nonzero(cracks)
    dr, dc = _CRACK_ROWS[direction], _CRACK_COLS[direction]
    points = np.empty((len(rows), 2))
    points[:, 0] = cols + (x0 + 0.5 * dc)
    points[:, 1] = rows + (y0 + 0.5 * dr)
    return points, kind_pad[1 + dr + rows, 1 + dc + cols]


def label_map(hsv: np.ndarray, classes: ColourClasses) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel class index (H, W) uint8 of an OpenCV HSV image (255 = no class), and its value plane.

    label = classes.hue_lut[hue], or 255 where saturation < saturation_min or value < value_min.
    Speed (issue 9): OpenCV's integer kernels on contiguous planes instead of numpy masks on strided
    channel views (~3x less CPU); every step is exact integer logic, so the map is the same
    (test_vision checks it against the numpy form).
    """
    hue, sat, val = cv2.split(hsv)
    label = cv2.LUT(hue, classes.hue_lut)
    for plane, minimum in ((sat, classes.saturation_min), (val, classes.value_min)):
        too_low = cv2.threshold(plane, minimum - 1, 255, cv2.THRESH_BINARY_INV)[1]  # 255 where plane < minimum
        cv2.bitwise_or(label, too_low, dst=label)
    return label, val


def detect_targets(
    image_rgb: np.ndarray,
    camera: Intrinsics,
    min_area_px: int = 6,
    min_arc: float = math.pi / 2.0,
    classes: ColourClasses | None = None,
    opencv_threads: int | None = 1,
) -> list[Detection]:
    """All target blobs in an rgb8 image (H, W, 3) uint8 (see the module docstring).

    camera: anything with fx, fy, cx, cy (core.camera: PinholeCamera, CameraIntrinsics). min_area_px: smaller
    blobs are ignored. min_arc: outline arc (rad) a cone fit needs. Sorted by class, then area
    (largest first).

    opencv_threads: OpenCV's thread count during the call (the caller's setting is restored after;
    None = leave it). Speed (issue 9): on a 160x120 image OpenCV's thread pool hands off more
    than it computes: 1 thread costs half the CPU of the default 2 on these 2 cores, loaded
    (0.57 against 1.17 ms per image, 1400 images of the 7-robot floor); the results are the same
    (every step is exact integer work, or serial).
    """
    if opencv_threads is None:
        return _detect_targets(image_rgb, camera, min_area_px, min_arc, classes)
    threads = cv2.getNumThreads()
    cv2.setNumThreads(opencv_threads)
    try:
        return _detect_targets(image_rgb, camera, min_area_px, min_arc, classes)
    finally:
        cv2.setNumThreads(threads)


def _detect_targets(
    image_rgb: np.ndarray, camera: Intrinsics, min_area_px: int, min_arc: float, classes: ColourClasses | None
) -> list[Detection]:
    classes = classes or colour_classes()
    height, width = image_rgb.shape[:2]
    hsv = cv2.cvtColor(np.ascontiguousarray(image_rgb), cv2.COLOR_RGB2HSV)
    label, val = label_map(hsv, classes)
    masks = {}  # class index -> its pixels (255 / 0), for the classes with at least min_area_px pixels
    for c in range(len(classes.class_ids)):
        mask = cv2.compare(label, c, cv2.CMP_EQ)  # type: ignore[call-overload]  # a scalar operand: not in the stubs
        if cv2.countNonZero(mask) >= min_area_px:
            masks[c] = mask
    if not masks:
        return []

    # Padded (one-pixel ring) maps, so every blob window has its outside ring: the class's pixels
    # (ring = not the class) and what lies beyond each outline point (scenery, a possible occluder, the border).
    occluder = cv2.bitwise_or(
        cv2.compare(label, _NO_CLASS, cv2.CMP_NE),  # type: ignore[call-overload]
        cv2.compare(val, classes.value_dark, cv2.CMP_LT),  # type: ignore[call-overload]
    )
    kind_pad = cv2.copyMakeBorder(
        cv2.threshold(occluder, 0, _OCCLUDER, cv2.THRESH_BINARY)[1], 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=_OUTSIDE
    )  # 0 scenery, 1 a possible occluder, 2 outside the image

    detections = []
    for c, class_mask in masks.items():
        mask = cv2.copyMakeBorder(class_mask, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
        box_x, box_y, box_w, box_h = cv2.boundingRect(mask)  # the class's pixels (exact, integer)
        # Label only the class's bounding box (+ ring): OpenCV's labelling costs ~55 us a full frame.
        r_off, c_off = box_y - 1, box_x - 1
        crop = mask[r_off : box_y + box_h + 1, c_off : box_x + box_w + 1]
        n_blobs, blobs, stats, centroids = cv2.connectedComponentsWithStats(crop, connectivity=8, ltype=cv2.CV_32S)
        found = []
        for k in range(1, n_blobs):
            x, y, w, h, area = (int(s) for s in stats[k])
            if area < min_area_px:
                continue
            x0, y0 = c_off + x - 1, r_off + y - 1  # image coordinates of the blob's box
            touches = x0 == 0 or y0 == 0 or x0 + w == width or y0 + h == height
            points, kinds = _outline(
                blobs[y - 1 : y + h + 1, x - 1 : x + w + 1] == k, kind_pad[y0 : y0 + h + 2, x0 : x0 + w + 2], x0, y0
            )
            occluded = bool(np.any(kinds == _OCCLUDER))
            result = None
            for fit, usable in ((FIT_OUTLINE, kinds == _SCENERY), (FIT_ALL_EDGES, kinds != _OUTSIDE)):
                if fit == FIT_ALL_EDGES and not occluded:
                    break  # same points as before
                pts = points[usable]
                if len(pts) < 6:
                    continue
                cone = _cone_fit(pts, camera)
                if cone is not None and _arc_covered(pts, (cone[0] + camera.cx, cone[1] + camera.cy)) >= min_arc:
                    result = (*cone, fit)
                    break
            if result is None:  # moment centroid of the blob pixels
                cu, cv = centroids[k] + (c_off - 1, r_off - 1)
                result = (cu - camera.cx, cv - camera.cy, math.sqrt(area / math.pi), FIT_MOMENTS)
            u, v, radius, fit = result
            found.append(
                Detection(
                    classes.class_ids[c],
                    float(u),
                    float(v),
                    float(radius),
                    float(area),
                    bool(touches),
                    occluded,
                    int(fit),
                )
            )
        detections.extend(sorted(found, key=lambda d: -d.area))
    return sorted(detections, key=lambda d: d.class_id)


# --------------------------------------------------------------------------- geometry of a feature


def bearing_from_feature(u, camera: Intrinsics) -> np.ndarray:
    """Bearing (rad) of image column u (pixels about the principal point) seen from the camera.

    Robot-frame convention: positive to the left (u < 0), 0 straight ahead.
    """
    return np.arctan2(-np.asarray(u, dtype=float), camera.fx)


def range_from_radius(radius_px, target_radius_m, camera: Intrinsics) -> np.ndarray:
    """Depth Z (m) of a ball's centre along the optical axis from its Detection.radius: fx R / radius.

    Exact for the radius detect_targets reports, anywhere in the image. The distance from the
    camera is Z * sqrt(1 + (u/fx)^2 + (v/fy)^2); :func:`target_position_from_feature` gives the
    centre in the robot frame.
    """
    return camera.fx * np.asarray(target_radius_m, dtype=float) / np.asarray(radius_px, dtype=float)


def target_position_from_feature(u, v, radius_px, target_radius_m, camera: MountedCamera) -> np.ndarray:
    """Ball centre (..., 3) in the robot frame (x fwd, y left, z up) from a detection.

    camera needs the mounting too (core.camera.MountedCamera): optical axis along robot x, mount_x ahead of
    the centre, mount_z above the floor.
    """
    z = range_from_radius(radius_px, target_radius_m, camera)
    x_opt = np.asarray(u, dtype=float) * z / camera.fx
    y_opt = np.asarray(v, dtype=float) * z / camera.fy
    return np.stack([camera.mount_x + z, -x_opt, camera.mount_z - y_opt], axis=-1)
