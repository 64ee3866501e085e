"""Procedural stereo pairs with exact disparity, made on the fly for training (``dmn-train --synthetic``).

A scene is a stack of textured planes: a background that covers the whole view and foreground objects
(ellipses, polygons, rectangles, thin bars and lines) at random depths, each fronto-parallel or slanted.
Every plane has a disparity ``d(x, y) = a x + b y + c`` in left-view pixels and a texture painted in its own
coordinates, so both views sample the same surface: the left view at ``x``, the right view at the ``x``
with ``x - d(x, y) = x'``. A per-pixel z-buffer on disparity (nearer = larger) decides which plane each
view sees, so occlusions and intersecting planes are right, and a left pixel is occluded exactly where the
right view sees another plane at ``x - d`` or ``x - d`` leaves the image. Each view then gets its own
photometric change (brightness, contrast, gamma, colour, noise, blur), as two real cameras differ.

Everything comes from the ``numpy.random.Generator`` passed in, so a seed reproduces a sample exactly.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from dmn_runtime.validation.numbers import check_max_disparity

TEXTURE_KINDS = ("noise", "octaves", "stripes", "checker", "gradient", "flat", "dots", "blend")


@dataclass(frozen=True)
class StereoSample:
    left: np.ndarray       # uint8 H x W x C (C = 1 or 3, RGB)
    right: np.ndarray      # uint8 H x W x C
    disparity: np.ndarray  # float32 H x W, left view, px, exact
    occluded: np.ndarray   # bool H x W: the left pixel has no match in the right view


@dataclass(frozen=True)
class Plane:
    """Disparity a x + b y + c over the left view, painted on a box of the plane's own coordinates.

    The plane's coordinates are left-view pixels: the left view shows texture column x at x, the right view
    at x - d(x, y). ``mask`` and ``texture`` cover rows ``top:top + h`` and columns ``left:left + w``.
    """
    a: float
    b: float
    c: float
    top: int
    left: int
    mask: np.ndarray | None   # uint8 h x w (1 = covered), None = the whole box is covered
    texture: np.ndarray       # float32 h x w x 3 in [0, 1]

def _noise(rng: np.random.Generator, height: int, width: int, cell: float) -> np.ndarray:
    """float32 H x W x 3 in [0, 1]: uniform noise of about ``cell`` px, smoothly interpolated."""
    small = rng.random((max(2, int(height / cell) + 2), max(2, int(width / cell) + 2), 3), dtype=np.float32)
    interpolation = cv2.INTER_NEAREST if cell <= 1.5 and rng.random() < 0.5 else cv2.INTER_CUBIC
    return cv2.resize(small, (width, height), interpolation=interpolation)


def _two_colours(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    first = rng.random(3, dtype=np.float32)
    second = np.clip(first + rng.uniform(-0.8, 0.8, 3).astype(np.float32), 0, 1)
    return first, second


def make_texture(rng: np.random.Generator, height: int, width: int, kind: str | None = None) -> np.ndarray:
    """float32 H x W x 3 in [0, 1] of one kind (``TEXTURE_KINDS``; random when None)."""
    kind = kind or str(rng.choice(TEXTURE_KINDS, p=(0.22, 0.22, 0.12, 0.07, 0.08, 0.1, 0.07, 0.12)))
    if kind in ("stripes", "checker", "gradient"):
        rows = np.arange(height, dtype=np.float32)[:, None]
        cols = np.arange(width, dtype=np.float32)[None, :]
    if kind == "noise":
        texture = _noise(rng, height, width, float(np.exp(rng.uniform(0, np.log(24)))))
        texture = texture * rng.uniform(0.3, 1) + rng.uniform(0, 0.5)
    elif kind == "octaves":
        # 1/f-like natural texture: octaves from fine to coarse with falling weights.
        texture = np.zeros((height, width, 3), np.float32)
        for octave in range(6):
            texture += (0.6 ** octave) * (_noise(rng, height, width, 2.0 ** octave) - 0.5)
        texture = 0.5 + texture * rng.uniform(0.4, 1.2)
    elif kind in ("stripes", "checker"):
        period = float(np.exp(rng.uniform(np.log(3), np.log(60))))
        angle = rng.uniform(0, np.pi)
        phase = (cols * np.cos(angle) + rows * np.sin(angle)) * (2 * np.pi / period)
        if kind == "stripes":
            wave = 0.5 + 0.5 * np.sin(phase)
            if rng.random() < 0.5:
                wave = (wave > 0.5).astype(np.float32)
        else:
            other = (-cols * np.sin(angle) + rows * np.cos(angle)) * (2 * np.pi / period)
            wave = ((np.sin(phase) > 0) ^ (np.sin(other) > 0)).astype(np.float32)
        first, second = _two_colours(rng)
        texture = first + wave[:, :, None] * (second - first)
    elif kind == "gradient":
        first, second = _two_colours(rng)
        angle = rng.uniform(0, 2 * np.pi)
        ramp = cols * np.cos(angle) + rows * np.sin(angle)
        ramp = (ramp - ramp.min()) / max(float(ramp.max() - ramp.min()), 1.0)
        texture = first + ramp[:, :, None] * (second - first)
    elif kind == "flat":
        # Textureless: one colour (the views' sensor noise is added later), where matching has nothing to hold on to.
        texture = np.broadcast_to(rng.random(3, dtype=np.float32), (height, width, 3)).copy()
    elif kind == "dots":
        first, second = _two_colours(rng)
        texture = np.broadcast_to(first, (height, width, 3)).copy()
        count = int(height * width * rng.uniform(0.002, 0.02))
        for x, y, radius in zip(rng.integers(0, width, count), rng.integers(0, height, count),
                                rng.integers(1, 5, count)):
            cv2.circle(texture, (int(x), int(y)), int(radius), second.tolist(), -1)
    else:  # blend: two textures under a soft random mask
        weight = _noise(rng, height, width, float(rng.uniform(8, 64)))[:, :, :1]
        texture = (weight * make_texture(rng, height, width, "noise")
                   + (1 - weight) * make_texture(rng, height, width, str(rng.choice(("stripes", "octaves", "flat")))))
    return np.clip(texture, 0, 1).astype(np.float32)


def _shape_mask(rng: np.random.Generator, height: int, width: int, x_range: tuple[int, int]) -> np.ndarray:
    """uint8 H x W, 1 inside a random shape whose centre lies in columns ``x_range``."""
    mask = np.zeros((height, width), np.uint8)
    centre = (int(rng.integers(*x_range)), int(rng.integers(0, height)))
    size = float(np.exp(rng.uniform(np.log(0.03), np.log(0.45)))) * min(height, width * 0.6)
    kind = rng.choice(("ellipse", "polygon", "rectangle", "bar", "lines"), p=(0.3, 0.25, 0.2, 0.15, 0.1))
    if kind == "ellipse":
        axes = (max(1, int(size * rng.uniform(0.3, 1))), max(1, int(size * rng.uniform(0.3, 1))))
        cv2.ellipse(mask, centre, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    elif kind == "polygon":
        corners = int(rng.integers(3, 9))
        angles = np.sort(rng.uniform(0, 2 * np.pi, corners))
        radii = size * rng.uniform(0.3, 1, corners)
        points = np.stack([centre[0] + radii * np.cos(angles), centre[1] + radii * np.sin(angles)], 1)
        cv2.fillPoly(mask, [points.astype(np.int32)], 1)
    elif kind == "rectangle":
        half = (int(size * rng.uniform(0.2, 1)), int(size * rng.uniform(0.2, 1)))
        cv2.rectangle(mask, (centre[0] - half[0], centre[1] - half[1]), (centre[0] + half[0], centre[1] + half[1]),
                      1, -1)
    else:
        # Thin structures: poles, wires, fences.
        for _ in range(1 if kind == "bar" else int(rng.integers(2, 8))):
            angle = rng.uniform(0, np.pi)
            length = size * rng.uniform(1, 4)
            offset = rng.uniform(-size, size, 2)
            start = np.array(centre) + offset - length * np.array([np.cos(angle), np.sin(angle)])
            end = np.array(centre) + offset + length * np.array([np.cos(angle), np.sin(angle)])
            cv2.line(mask, tuple(int(v) for v in start), tuple(int(v) for v in end), 1,
                     int(rng.integers(1, 3 if kind == "lines" else 12)))
    return mask


def _random_plane(rng: np.random.Generator, height: int, width: int, low: float, high: float,
                  slant_share: float) -> tuple[float, float, float]:
    """(a, b, c) of a plane whose disparity over the view stays within [low, high]."""
    centre = float(rng.uniform(low, high))
    if rng.random() >= slant_share or high - low < 1:
        return 0.0, 0.0, centre
    # |a| W / 2 + |b| H / 2 <= span keeps the plane in range over the view; |a| <= 0.3 keeps 1 - a well above 0.
    span = min(centre - low, high - centre)
    a = float(rng.uniform(-1, 1)) * min(span / width, 0.3)
    b = float(rng.uniform(-1, 1)) * span / height
    return a, b, centre - a * width / 2 - b * height / 2


def _view_columns(plane: Plane, width: int, right_view: bool) -> tuple[int, int]:
    """The view's columns [start, stop) where the plane's box can appear."""
    box_height, box_width = plane.texture.shape[:2]
    x0, x1 = plane.left, plane.left + box_width
    if not right_view:
        return max(0, x0), min(width, x1)
    y0, y1 = plane.top, plane.top + box_height
    # Planar disparity: the box's extremes in the right view are at its corners.
    shifted = [x - (plane.a * x + plane.b * y + plane.c) for x in (x0, x1) for y in (y0, y1)]
    return max(0, int(np.floor(min(shifted))) - 1), min(width, int(np.ceil(max(shifted))) + 1)


def _render(planes: list[Plane], height: int, width: int, right_view: bool):
    """-> (float32 H x W x 3 image, float32 H x W disparity, int16 H x W plane index) of one view."""
    image = np.zeros((height, width, 3), np.float32)
    depth = np.full((height, width), -np.inf, np.float32)
    index = np.full((height, width), -1, np.int16)
    for number, plane in enumerate(planes):
        box_height = plane.texture.shape[0]
        top, bottom = max(0, plane.top), min(height, plane.top + box_height)
        start, stop = _view_columns(plane, width, right_view)
        if top >= bottom or start >= stop:
            continue
        rows = np.arange(top, bottom, dtype=np.float32)[:, None]
        cols = np.arange(start, stop, dtype=np.float32)[None, :]
        # The plane point that each pixel shows, in left-view (= the plane's) columns.
        source = (cols + plane.b * rows + plane.c) / (1 - plane.a) if right_view else cols + 0 * rows
        disparity = plane.a * source + plane.b * rows + plane.c
        map_x = source - plane.left
        map_y = np.broadcast_to(rows - plane.top, map_x.shape).astype(np.float32)
        if plane.mask is None:
            covered = (map_x >= 0) & (map_x <= plane.texture.shape[1] - 1)
        else:
            covered = cv2.remap(plane.mask, map_x, map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                                borderValue=0) > 0
        region = (slice(top, bottom), slice(start, stop))
        nearer = covered & (disparity > depth[region])
        colour = cv2.remap(plane.texture, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        np.copyto(image[region], colour, where=nearer[:, :, None])
        np.copyto(depth[region], disparity, where=nearer)
        index[region][nearer] = number
    return image, depth, index


def occlusion_mask(disparity: np.ndarray, left_index: np.ndarray, right_index: np.ndarray) -> np.ndarray:
    """bool H x W: left pixels whose match x - d leaves the right view or lands on another plane there."""
    height, width = disparity.shape
    target = np.rint(np.arange(width, dtype=np.float32)[None, :] - disparity).astype(np.int64)
    inside = (target >= 0) & (target < width)
    seen = np.take_along_axis(right_index, np.clip(target, 0, width - 1), axis=1)
    return ~inside | (seen != left_index)


def _photometric(rng: np.random.Generator, image: np.ndarray, light: float, strength: float) -> np.ndarray:
    """uint8 H x W x 3 -> the same after one camera's exposure, contrast, white balance, gamma, blur and noise."""
    exposure = light * rng.uniform(1 - 0.3 * strength, 1 + 0.3 * strength)
    contrast = rng.uniform(1 - 0.4 * strength, 1 + 0.3 * strength)
    balance = 1 + rng.uniform(-0.15, 0.15, 3) * strength
    gamma = rng.uniform(1 - 0.35 * strength, 1 + 0.5 * strength)
    values = np.arange(256) / 255.0
    # One lookup table per channel applies the tone changes at the cost of a table read.
    curves = [np.clip(np.clip(((values * exposure - 0.5) * contrast + 0.5) * gain, 0, 1) ** gamma * 255, 0, 255)
              for gain in balance]
    table = np.rint(np.stack(curves, 1)).astype(np.uint8)[:, None, :]
    image = cv2.LUT(image, table)
    if rng.random() < 0.5 * strength:
        image = cv2.GaussianBlur(image, (0, 0), float(rng.uniform(0.3, 1.2)))
    sigma = rng.uniform(0, 8 * strength)
    if sigma > 0.5:
        noise = rng.standard_normal(image.shape, dtype=np.float32) * np.float32(sigma)
        image = cv2.add(image, noise, dtype=cv2.CV_8U)
    return image


def _object(rng: np.random.Generator, height: int, texture_width: int, view_width: int,
            plane: tuple[float, float, float]) -> Plane | None:
    """A shape on the plane, its mask and texture cut to its bounding box; None if the shape came out empty."""
    # Shapes centred on the part of the plane either view can see: texture columns [0, W + c).
    canvas = _shape_mask(rng, height, texture_width, (0, max(1, view_width + int(plane[2]))))
    x, y, box_width, box_height = cv2.boundingRect(canvas)
    if box_width == 0 or box_height == 0:
        return None
    mask = canvas[y:y + box_height, x:x + box_width]
    return Plane(*plane, y, x, np.ascontiguousarray(mask), make_texture(rng, box_height, box_width))


def render_sample(rng: np.random.Generator, height: int, width: int, max_disparity: float, channels: int = 3,
                  augment: bool = True) -> StereoSample:
    """A random scene at H x W with disparities in [0, max_disparity]; ``channels`` 1 (BT.601 luma) or 3."""
    if channels not in (1, 3):
        raise ValueError(f"channels must be 1 or 3, got {channels}")
    check_max_disparity(max_disparity)
    # Scenes of every depth range: some with all disparities small, some reaching the maximum.
    scene_max = max_disparity * float(rng.uniform(0.15, 1.0)) ** 0.7
    background_high = scene_max * float(rng.uniform(0.05, 0.6))
    background = _random_plane(rng, height, width, 0.0, background_high, slant_share=0.7)
    # The background's box spans every column either view shows: x from 0 to W + its largest disparity.
    planes = [Plane(*background, 0, 0, None, make_texture(rng, height, width + int(np.ceil(background_high)) + 2))]
    texture_width = width + int(np.ceil(scene_max)) + 2
    for _ in range(int(rng.integers(2, 14))):
        low = float(rng.uniform(0, scene_max))
        shape = _object(rng, height, texture_width, width,
                        _random_plane(rng, height, width, low, min(scene_max, low + scene_max * 0.4), 0.35))
        if shape is not None:
            planes.append(shape)
    sample = render_planes(planes, height, width)
    left, right = sample.left, sample.right
    if augment:
        strength = float(rng.uniform(0, 1))
        light = float(rng.uniform(0.6, 1.4))  # the scene's light, the same for both cameras
        left, right = _photometric(rng, left, light, strength), _photometric(rng, right, light, strength)
    if channels == 1:
        left, right = (cv2.cvtColor(view, cv2.COLOR_RGB2GRAY)[:, :, None] for view in (left, right))
    return StereoSample(left, right, sample.disparity, sample.occluded)


def render_planes(planes: list[Plane], height: int, width: int) -> StereoSample:
    """Planes (the first should cover the view) -> an RGB sample without photometric change."""
    left, disparity, left_index = _render(planes, height, width, right_view=False)
    right, _, right_index = _render(planes, height, width, right_view=True)
    to_uint8 = lambda image: np.rint(np.clip(image, 0, 1) * 255).astype(np.uint8)  # noqa: E731
    return StereoSample(to_uint8(left), to_uint8(right), disparity.astype(np.float32),
                        occlusion_mask(disparity, left_index, right_index))
