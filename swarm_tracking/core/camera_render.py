"""A small renderer of the arena as each robot's camera sees it.

docs/algorithms.md A.5 and D (paper §5): the camera is what tells targets from robots (appearance)
and gives the point feature of the tracked target for visual servoing. world_sim renders the
images with this module; the camera node (core.vision) reads them with the same intrinsics. The
camera model itself (intrinsics, mounting, projection; docs/architecture.md §3) is
core.camera.PinholeCamera.

Scene (core.scene.Scene): floor, ceiling, four walls of ``wall_height``, robots as vertical
cylinders (dark grey, lighter top), targets as spheres resting on the floor in their appearance colour
(core.appearance). Occlusion by the painter's algorithm: walls first (the arena is convex and
the camera inside it, so every wall lies behind everything in the arena and no two walls
overlap in the image), then robots and targets farthest first by the horizontal distance of their
centres from the camera (exact for equal radii, and robot and target radii here are close).
The viewer's own body is not drawn: with the camera above and behind the front of its own disc
it is out of the field of view. Nothing is drawn at depth Z > max_range (walls are clipped at
that depth plane, robots and targets are culled by the depth of their centre), and walls and
robots are clipped at the near plane Z = near.

Walls and robots are filled with OpenCV polygons (sub-pixel vertices; OpenCV fills about half a
pixel fat, which does not matter for them). Targets are rasterised exactly: a pixel is the
target's colour if the ray through its centre meets the sphere, so the image of a ball is the
true perspective ellipse, which core.vision measures to sub-pixel accuracy.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from functools import lru_cache

import cv2
import numpy as np

from swarm_tracking.core.appearance import CEILING_RGB, FLOOR_RGB, ROBOT_RGB, ROBOT_TOP_RGB, WALL_RGB
from swarm_tracking.core.camera import PinholeCamera
from swarm_tracking.core.scene import Scene

__all__ = ["add_pixel_noise", "render_view", "render_views"]

#: Fractional bits of the fixed-point polygon vertices handed to OpenCV (1/16 pixel).
_SHIFT = 4
#: Vertices of the polygon approximating a robot's top and bottom circles.
_RING_POINTS = 24
_RING = np.exp(1j * np.linspace(0.0, 2.0 * np.pi, _RING_POINTS, endpoint=False))


# --------------------------------------------------------------------------- drawing helpers


@lru_cache(maxsize=16)
def _pixel_rays(camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    """Normalised image coordinates of the pixel centres: x (1, W) and y (H, 1)."""
    x = ((np.arange(camera.width) - camera.cx) / camera.fx)[None, :]
    y = ((np.arange(camera.height) - camera.cy) / camera.fy)[:, None]
    return x, y


def _clip_polygon(points: np.ndarray, axis: int, limit: float, keep_above: bool) -> np.ndarray:
    """Sutherland-Hodgman clip of a convex polygon (n, d) to points[:, axis] >= limit (or <=)."""
    n = len(points)
    if n == 0:
        return points
    side = points[:, axis] - limit
    if not keep_above:
        side = -side
    inside = side >= 0.0
    if inside.all():
        return points
    if not inside.any():
        return points[:0]
    out = []
    for i in range(n):
        j = (i + 1) % n
        if inside[i]:
            out.append(points[i])
        if inside[i] != inside[j]:
            t = side[i] / (side[i] - side[j])
            out.append(points[i] + t * (points[j] - points[i]))
    return np.asarray(out)


def _fixed_point(camera: PinholeCamera, optical: np.ndarray) -> np.ndarray:
    """Project optical-frame points (n, 3) with Z > 0 to OpenCV fixed-point pixel vertices (n, 2)."""
    scale = float(1 << _SHIFT)
    uv = np.empty((len(optical), 2))
    np.divide(optical[:, 0], optical[:, 2], out=uv[:, 0])
    np.divide(optical[:, 1], optical[:, 2], out=uv[:, 1])
    uv *= (camera.fx * scale, camera.fy * scale)
    uv += (camera.cx * scale, camera.cy * scale)
    # Clamp far outside the image so huge near-plane coordinates stay in int32.
    np.clip(uv, -1e6, 1e6, out=uv)
    return np.rint(uv).astype(np.int32)


def _clip_depth(points: list, limit: float, keep_above: bool) -> list:
    """:func:`_clip_polygon` on axis 2 for a polygon as a list of [X, Y, Z] floats: the same
    arithmetic operation by operation (so the same vertices bit for bit), without numpy's per-call
    cost on a 4-vertex polygon (issue 9)."""
    n = len(points)
    if n == 0:
        return points
    side = [p[2] - limit for p in points]
    if not keep_above:
        side = [-d for d in side]
    inside = [d >= 0.0 for d in side]
    if all(inside):
        return points
    if not any(inside):
        return []
    out = []
    for i in range(n):
        j = (i + 1) % n
        if inside[i]:
            out.append(points[i])
        if inside[i] != inside[j]:
            t = side[i] / (side[i] - side[j])
            p, q = points[i], points[j]
            out.append([p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]), p[2] + t * (q[2] - p[2])])
    return out


def _fixed_point_list(camera: PinholeCamera, optical: list) -> np.ndarray:
    """:func:`_fixed_point` for vertices as [X, Y, Z] floats (the same operations, in Python:
    round() and np.rint both round half to even)."""
    scale = float(1 << _SHIFT)
    fu, fv, cu, cv = camera.fx * scale, camera.fy * scale, camera.cx * scale, camera.cy * scale
    out = []
    for x, y, z in optical:
        u, v = x / z * fu + cu, y / z * fv + cv
        out.append((round(min(max(u, -1e6), 1e6)), round(min(max(v, -1e6), 1e6))))
    return np.array(out, dtype=np.int32)


def _draw_walls(image: np.ndarray, camera: PinholeCamera, corners_optical: np.ndarray) -> None:
    """Fill each wall quad (4, 4, 3), clipped to near <= Z <= max_range."""
    for quad in corners_optical.tolist():
        poly = _clip_depth(quad, camera.near, keep_above=True)
        poly = _clip_depth(poly, camera.max_range, keep_above=False)
        if len(poly) >= 3:
            cv2.fillConvexPoly(image, _fixed_point_list(camera, poly), WALL_RGB, cv2.LINE_8, _SHIFT)


def _draw_cylinder(image, camera, centre_xz, radius, height, with_top) -> None:
    """A vertical cylinder standing on the floor, centre (X, Z) in the optical frame.

    Its image is the convex hull of the images of its top and bottom circles (perspective maps a
    convex body in front of the camera to the convex hull of its projected points).
    """
    ring = np.empty((_RING_POINTS, 2))
    ring[:, 0] = centre_xz[0] + radius * _RING.real
    ring[:, 1] = centre_xz[1] + radius * _RING.imag
    ring = _clip_polygon(ring, 1, camera.near, keep_above=True)  # (X, Z) polygon, clipped at the near plane
    if len(ring) < 3:
        return
    n = len(ring)
    points = np.empty((2 * n, 3))  # bottom circle, then top circle
    points[:n, 0] = points[n:, 0] = ring[:, 0]
    points[:n, 2] = points[n:, 2] = ring[:, 1]
    points[:n, 1] = camera.mount_z
    points[n:, 1] = camera.mount_z - height
    _fill_cylinder(image, _fixed_point(camera, points), with_top)


def _cylinder_vertices(camera: PinholeCamera, x: np.ndarray, z: np.ndarray, radius: np.ndarray, height: float) -> list:
    """:func:`_draw_cylinder`'s fixed-point vertices (48, 2) of K cylinders at once (issue 9: one
    set of numpy calls a view instead of one a robot), None for a cylinder whose ring crosses the
    near plane (it needs the clip). The same elementwise operations, so the same vertices."""
    k = len(x)
    if k == 0:
        return []
    ring_x = x[:, None] + radius[:, None] * _RING.real[None, :]  # (K, 24)
    ring_z = z[:, None] + radius[:, None] * _RING.imag[None, :]
    whole = ((ring_z - camera.near) >= 0.0).all(axis=1)  # _clip_polygon keeps these rings as they are
    points = np.empty((k, 2 * _RING_POINTS, 3))  # bottom circle, then top circle
    points[:, :_RING_POINTS, 0] = points[:, _RING_POINTS:, 0] = ring_x
    points[:, :_RING_POINTS, 2] = points[:, _RING_POINTS:, 2] = ring_z
    points[:, :_RING_POINTS, 1] = camera.mount_z
    points[:, _RING_POINTS:, 1] = camera.mount_z - height
    points[~whole, :, 2] = 1.0  # placeholders, not drawn (no division by a zero depth)
    pts = _fixed_point(camera, points.reshape(-1, 3)).reshape(k, 2 * _RING_POINTS, 2)
    return [pts[i] if whole[i] else None for i in range(k)]


def _fill_cylinder(image: np.ndarray, pts: np.ndarray, with_top: bool) -> None:
    """Fill a cylinder from its fixed-point vertices (bottom circle, then top circle)."""
    cv2.fillConvexPoly(image, cv2.convexHull(pts), ROBOT_RGB, cv2.LINE_8, _SHIFT)
    if with_top:  # camera above the top: the lid shows, a projected convex polygon
        cv2.fillConvexPoly(image, pts[len(pts) // 2 :], ROBOT_TOP_RGB, cv2.LINE_8, _SHIFT)


def _draw_sphere(image, camera, centre, radius, rgb) -> None:
    """Paint the pixels whose centre ray meets the sphere (optical-frame centre (3,)): exact ellipse.

    Ray r meets the sphere iff the angle between r and the centre direction a is at most the
    half-angle beta of the sphere's cone: r.a >= |r| cos(beta) (and r.a > 0).
    """
    dist2 = float(centre @ centre)
    if dist2 <= radius * radius:
        return  # camera inside the ball
    dist = math.sqrt(dist2)
    a = centre / dist
    cos2_beta = 1.0 - radius * radius / dist2
    x_img, y_img = _pixel_rays(camera)
    xc, yc, zc = float(centre[0]), float(centre[1]), float(centre[2])
    if zc - radius > camera.near:
        # Exact bounding box: the image lines u = cx + fx k (planes X = k Z) tangent to the sphere
        # solve (xc - k zc)^2 = R^2 (1 + k^2); likewise the rows with Y = m Z.
        denom = zc * zc - radius * radius
        du = radius * math.sqrt(xc * xc + zc * zc - radius * radius)
        dv = radius * math.sqrt(yc * yc + zc * zc - radius * radius)
        u_lo, u_hi = camera.cx + camera.fx * (xc * zc - du) / denom, camera.cx + camera.fx * (xc * zc + du) / denom
        v_lo, v_hi = camera.cy + camera.fy * (yc * zc - dv) / denom, camera.cy + camera.fy * (yc * zc + dv) / denom
        c0, c1 = max(int(math.floor(u_lo)), 0), min(int(math.ceil(u_hi)) + 1, camera.width)
        r0, r1 = max(int(math.floor(v_lo)), 0), min(int(math.ceil(v_hi)) + 1, camera.height)
        if c0 >= c1 or r0 >= r1:
            return
    else:  # reaches behind the near plane: unbounded image, test every pixel
        c0, c1, r0, r1 = 0, camera.width, 0, camera.height
    x, y = x_img[:, c0:c1], y_img[r0:r1]
    dot = a[0] * x + a[1] * y + a[2]
    mask = (dot > 0.0) & (dot * dot >= (x * x + y * y + 1.0) * cos2_beta)
    image[r0:r1, c0:c1][mask] = rgb


# --------------------------------------------------------------------------- pixel noise


def _normal_cdf(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.vectorize(math.erf)(x / math.sqrt(2.0)))


@lru_cache(maxsize=8)
def _noise_table(std: float) -> np.ndarray:
    """int16 table (65536,): entry i is the integer level of round(N(0, std)) at quantile (i+.5)/65536.

    Images are integers, so round(pixel + N(0, std)) = pixel + round(N(0, std)): looking integer
    noise up from 16 random bits gives the same distribution (to 2^-16 in probability) at a
    fraction of the cost of drawing 57,600 normals (measured 0.11 ms instead of 0.6 ms per
    160x120x3 frame).
    """
    reach = int(math.ceil(8.0 * std)) + 1
    levels = np.arange(-reach, reach + 1)
    upper_cdf = _normal_cdf((levels + 0.5) / std)
    quantiles = (np.arange(65536) + 0.5) / 65536.0
    index = np.minimum(np.searchsorted(upper_cdf, quantiles), len(levels) - 1)
    return levels[index].astype(np.int16)


def _uint16_draws(rng: np.random.Generator, shape: tuple) -> np.ndarray:
    """``rng.integers(0, 65536, size=shape, dtype=np.uint16)``, the same numbers and the same
    generator state afterwards, at less than half the cost when it can be (issue 9).

    For the full uint16 range numpy hands out the 16-bit halves of successive 32-bit draws, low
    half first, and PCG64's 32-bit draws are the halves of its 64-bit outputs, low half first: so
    with no 32-bit half buffered, 4k draws are the bytes of k raw 64-bit outputs (little-endian).
    Any other case (another bit generator, a buffered half, a size not a multiple of 4) draws
    through ``integers``. test_camera_render checks both give the same stream.
    """
    size = math.prod(shape)
    bits = rng.bit_generator
    if size % 4 == 0 and _LITTLE_ENDIAN and type(bits) is np.random.PCG64 and not bits.state["has_uint32"]:
        return bits.random_raw(size // 4).view(np.uint16).reshape(shape)
    return rng.integers(0, 65536, size=shape, dtype=np.uint16)


_LITTLE_ENDIAN = sys.byteorder == "little"


def add_pixel_noise(
    images: np.ndarray, std: float, rng: np.random.Generator, out: np.ndarray | None = None
) -> np.ndarray:
    """uint8 images (any shape) plus independent rounded N(0, std) grey levels per channel, clipped.

    ``out`` (uint8, images' shape; may be images itself): written in place and returned, one copy
    fewer (issue 9); the same pixels and the same draws from rng.
    """
    if std <= 0.0:
        if out is None or out is images:
            return images
        np.copyto(out, images)
        return out
    idx = _uint16_draws(rng, images.shape)
    # idx < 65536 = the table's length, so mode="wrap" is the identity (and numpy's fastest mode here)
    noisy = np.take(_noise_table(float(std)), idx, mode="wrap")
    noisy += images
    np.clip(noisy, 0, 255, out=noisy)
    if out is None:
        return noisy.astype(np.uint8)
    np.copyto(out, noisy, casting="unsafe")  # == astype(uint8): the values are 0..255
    return out


# --------------------------------------------------------------------------- rendering


def _wall_corners(arena: Sequence[float]) -> np.ndarray:
    """World corners (4 walls, 4 corners, xyz) of the arena walls, each a vertical quad."""
    w, h, wall_h = float(arena[0]), float(arena[1]), float(arena[2])
    base = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])
    quads = []
    for i in range(4):
        p0, p1 = base[i], base[(i + 1) % 4]
        quads.append([[*p0, 0.0], [*p1, 0.0], [*p1, wall_h], [*p0, wall_h]])
    return np.asarray(quads)


@lru_cache(maxsize=8)
def _background(shape: tuple, horizon: int) -> np.ndarray:
    """The empty view (H, W, 3) uint8: ceiling above row ``horizon``, floor from it down (read-only)."""
    image = np.empty(shape, dtype=np.uint8)
    image[:horizon] = CEILING_RGB
    image[horizon:] = FLOOR_RGB
    image.flags.writeable = False
    return image


def _bodies(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Every robot then every target as vertical discs: centres (N + M, 2) and radii (N + M,),
    built once a scene (render_views) rather than once a view without the viewer (issue 9)."""
    centres = np.vstack([scene.robot_xy, scene.target_xy.reshape(-1, 2)])
    radii = np.concatenate([np.full(scene.robot_count, scene.robot_radius), scene.target_radius.reshape(-1)])
    return centres, radii


def _render_into(
    image: np.ndarray,
    camera: PinholeCamera,
    viewer: int,
    scene: Scene,
    walls_world: np.ndarray,
    bodies: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    """Draw viewer's noise-free view into image (H, W, 3) uint8 (``bodies``: :func:`_bodies` of scene)."""
    robot_xy, target_xy = scene.robot_xy, scene.target_xy
    if not 0 <= viewer < len(robot_xy):  # (the viewer is masked by its index below: no negative one)
        raise IndexError(f"viewer {viewer} of a scene with {len(robot_xy)} robots")
    theta = float(scene.robot_theta[viewer])
    c, s = math.cos(theta), math.sin(theta)
    cam_xy = robot_xy[viewer] + camera.mount_x * np.array([c, s])

    def to_optical_xz(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dx, dy = xy[..., 0] - cam_xy[0], xy[..., 1] - cam_xy[1]
        return -(-s * dx + c * dy), c * dx + s * dy  # X = -left, Z = forward

    # Background: ceiling above the horizon row (v < cy), floor from it down (one copy of a
    # cached frame: cheaper than two broadcast fills, the same pixels).
    np.copyto(image, _background(image.shape, int(math.ceil(camera.cy))))

    wx, wz = to_optical_xz(walls_world[..., :2])
    walls_optical = np.stack([wx, camera.mount_z - walls_world[..., 2], wz], axis=-1)
    _draw_walls(image, camera, walls_optical)

    # Robots (all but the viewer) then targets, as one list of vertical discs to sort. The viewer
    # stays in the list, never visible: the others keep their order, so the sort below (stable)
    # draws them in the same order as a list without it, and each disc's X, Z are elementwise.
    n_robots, n_targets = len(robot_xy), len(target_xy)
    if n_robots + n_targets <= 1:
        return
    centres, radii = _bodies(scene) if bodies is None else bodies
    X, Z = to_optical_xz(centres)
    # Cull: beyond max_range, wholly behind the near plane, or wholly outside the horizontal FOV
    # (the left edge u = -0.5 is the wider half-angle: use it on both sides).
    half = math.atan((camera.cx + 0.5) / camera.fx)
    ch, sh = math.cos(half), math.sin(half)
    visible = (Z <= camera.max_range) & (Z + radii > camera.near) & (np.abs(X) * ch - Z * sh < radii)
    visible[viewer] = False
    order = np.nonzero(visible)[0]
    order = order[np.argsort(-(X[order] ** 2 + Z[order] ** 2), kind="stable")]  # farthest first
    with_top = camera.mount_z > scene.robot_height
    robots_seen = order[order < n_robots]
    hulls = dict(
        zip(
            robots_seen.tolist(),
            _cylinder_vertices(camera, X[robots_seen], Z[robots_seen], radii[robots_seen], scene.robot_height),
        )
    )
    for j in order:
        if j < n_robots:
            pts = hulls.get(int(j))
            if pts is None:  # crosses the near plane: clipped one by one
                _draw_cylinder(image, camera, (X[j], Z[j]), radii[j], scene.robot_height, with_top)
            else:
                _fill_cylinder(image, pts, with_top)
        else:
            centre = np.array([X[j], camera.mount_z - radii[j], Z[j]])  # resting on the floor
            _draw_sphere(image, camera, centre, radii[j], scene.target_rgb[j - n_robots])


def _checked(camera: PinholeCamera, scene: Scene, max_range: float | None) -> PinholeCamera:
    if len(scene.target_rgb) != scene.target_count:
        raise ValueError(f"Scene has {scene.target_count} targets but {len(scene.target_rgb)} target colours")
    if max_range is not None and float(max_range) != camera.max_range:
        return camera.with_max_range(float(max_range))
    return camera


def render_view(
    camera: PinholeCamera,
    scene: Scene,
    viewer_index: int,
    rng: np.random.Generator,
    pixel_noise_std: float = 0.0,
    max_range: float | None = None,
) -> np.ndarray:
    """The rgb8 image (H, W, 3) uint8 of robot ``viewer_index``'s camera in ``scene``.

    ``max_range`` overrides camera.max_range. Noise: rounded N(0, pixel_noise_std) grey levels
    per channel, clipped to 0..255, drawn from rng.
    """
    camera = _checked(camera, scene, max_range)
    image = np.empty((camera.height, camera.width, 3), dtype=np.uint8)
    _render_into(image, camera, int(viewer_index), scene, _wall_corners(scene.arena))
    return add_pixel_noise(image, pixel_noise_std, rng)


def render_views(
    camera: PinholeCamera,
    scene: Scene,
    rng: np.random.Generator,
    pixel_noise_std: float | Sequence[float] | np.ndarray = 0.0,
    max_range: float | None = None,
    viewers: Sequence[int] | None = None,
) -> list[np.ndarray]:
    """Every robot's image (or those in ``viewers``), as a list of (H, W, 3) uint8 arrays.

    Same arguments as :func:`render_view`, but ``pixel_noise_std`` may also be one std a view (a
    noise fault, core.scenario.faults); a view whose std is 0 while another's is not still draws
    its noise and discards it, so each view's noise does not depend on the others'. The noise is
    drawn view after view, so
    ``render_views(..., viewers=[i])`` equals ``render_view(camera, scene, i, ...)`` for the same rng state.
    """
    camera = _checked(camera, scene, max_range)
    chosen = range(scene.robot_count) if viewers is None else [int(v) for v in viewers]
    walls = _wall_corners(scene.arena)
    bodies = _bodies(scene)
    images = np.empty((len(chosen), camera.height, camera.width, 3), dtype=np.uint8)
    stds = [float(s) for s in np.broadcast_to(np.asarray(pixel_noise_std, float), (len(chosen),))]
    draws = any(s > 0.0 for s in stds)
    for slot, viewer in enumerate(chosen):
        _render_into(images[slot], camera, viewer, scene, walls, bodies)
        # Noise view by view (cache-friendly: measured faster than one draw for all views).
        if stds[slot] > 0.0:
            add_pixel_noise(images[slot], stds[slot], rng, out=images[slot])
        elif draws:
            _uint16_draws(rng, images[slot].shape)
    return list(images)
