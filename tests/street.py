"""The bundled sample: a KITTI-like street, ray cast with exact disparity, in KITTI's geometry.

The camera is KITTI's: a 721.5377 px focal length, the 0.5327 m baseline of its colour cameras (2 and 3), 1.65 m
above the road, its principal point at (609.56, 172.85) px of the 1242x375 frame; the image is that frame's bottom
200 rows and columns 9..1232, the 1224x200 crop the `kitti2015` model was trained on, so its top row is just
below the horizon. The street: a 14 m road with a dashed centre line and edge lines, pavements at road level,
1.8 m hedges, a wall 60 m ahead, parked and driving cars (back, side, windows, lights, wheels, a shadow) and
poles. Every texture is procedural (tileable 1/f noise), so the scene holds no third-party image. Each view is
ray cast 3x3 per pixel and averaged, blurred a little and given sensor noise; the truth is the disparity of each
pixel's centre ray.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

FOCAL, BASELINE, HEIGHT = 721.5377, 0.5327, 1.65      # px, m, m: KITTI's rectified colour cameras 2 and 3
FRAME_CENTRE = (609.5593, 172.854)                    # px: KITTI's principal point in its 1242x375 frame
CROP_ORIGIN = (9, 175)                                # px: the 1224x200 crop's top-left corner in that frame
REMAP_ROW = 4096                                      # cv2.remap's maps: rows of this many texels
SUPERSAMPLING = 3                                     # rays per pixel along each axis (odd: one is the centre)


@dataclass(frozen=True)
class Rect:
    """An axis-aligned rectangle: ``axis`` (0: X, 1: Y, 2: Z) = ``at`` m, spanning ``first`` and ``second`` (m,
    along the axes ``ALONG`` names), its float32 H x W x 3 texture tiled at ``per_metre`` texels/m, times
    ``light`` (the shading of its side)."""

    axis: int
    at: float
    first: tuple[float, float]
    second: tuple[float, float]
    texture: np.ndarray
    per_metre: float
    light: float = 1.0


@functools.lru_cache(maxsize=None)
def _falloff(size: int, slope: float) -> np.ndarray:
    """float64 size x size: 1 / frequency**slope over the FFT's frequencies, 0 at frequency 0."""
    fx, fy = np.meshgrid(np.fft.rfftfreq(size), np.fft.fftfreq(size))
    radius = np.hypot(fx, fy)
    radius[0, 0] = 1.0
    falloff = radius ** -slope
    falloff[0, 0] = 0.0
    return falloff


def noise(rng: np.random.Generator, size: int, slope: float) -> np.ndarray:
    """float32 size x size, zero mean, unit std, tileable: noise whose amplitude falls as 1 / frequency**slope."""
    falloff = _falloff(size, slope)
    spectrum = falloff * (rng.standard_normal(falloff.shape) + 1j * rng.standard_normal(falloff.shape))
    field = np.fft.irfft2(spectrum, s=(size, size)).astype(np.float32)
    return field / field.std()


def tinted(gray: np.ndarray, rgb: tuple[float, float, float]) -> np.ndarray:
    """float32 H x W (about 1) -> float32 H x W x 3: the gray texture times an RGB albedo."""
    return np.ascontiguousarray(gray[:, :, None] * np.asarray(rgb, np.float32))


def asphalt(rng: np.random.Generator, tone: float) -> np.ndarray:
    """float32 512 x 512 x 3 at 128 texels/m: fine grit over broad stains, gray ``tone`` on average."""
    grit = 0.15 * noise(rng, 512, 0.45) + 0.09 * noise(rng, 512, 1.5)
    return tinted(np.clip(1.0 + grit, 0.4, 1.6), (tone, tone, tone * 1.02))


def facade(rng: np.random.Generator, rgb: tuple[float, float, float]) -> np.ndarray:
    """float32 1024 x 1024 x 3 at 64 texels/m (16 m square): rendered plaster with rows of dark windows."""
    gray = 1.0 + 0.08 * noise(rng, 1024, 0.8) + 0.06 * noise(rng, 1024, 1.8)
    wall = tinted(np.clip(gray, 0.5, 1.5), rgb)
    for top in range(40, 920, 192):           # a storey every 3 m, windows 1.4 m high and 1.2 m wide
        for left in range(32, 920, 160):
            glass = 0.10 + 0.05 * noise(rng, 128, 1.2)[:90, :77]
            wall[top - 5:top + 95, left - 5:left + 82] = 0.85
            wall[top:top + 90, left:left + 77] = tinted(np.clip(glass, 0.02, 0.3), (0.8, 0.9, 1.0))
    return wall


def car_back(rng: np.random.Generator, rgb: tuple[float, float, float]) -> np.ndarray:
    """float32 125 x 180 x 3 at 100 texels/m (1.8 m wide, 1.25 m high, from the roof down): paint with dirt and
    reflections, rear window, tail lights, number plate, bumper."""
    back = tinted(np.clip(1.0 + 0.12 * noise(rng, 256, 1.0)[:125, :180], 0.6, 1.4), rgb)
    back[10:52, 16:164] = 0.06 + 0.03 * noise(rng, 64, 1.0)[:42, :1, None]
    for left in (6, 142):
        back[58:74, left:left + 32] = (0.75, 0.08, 0.06)
    back[78:90, 68:112] = 0.85
    back[100:116] = 0.10
    return back


def car_side(rng: np.random.Generator, rgb: tuple[float, float, float]) -> np.ndarray:
    """float32 125 x 430 x 3 at 100 texels/m (4.3 m long, 1.25 m high): side windows with pillars, a door line."""
    side = tinted(np.clip(1.0 + 0.12 * noise(rng, 512, 1.0)[:125, :430], 0.6, 1.4), rgb) * 0.85
    side[8:50, 60:380] = 0.08
    side[8:50, 200:210] = side[60, 100]
    side[52:110, 205:207] *= 0.5
    return side


def plain(rng: np.random.Generator, rgb: tuple[float, float, float], amount: float = 0.1) -> np.ndarray:
    """float32 256 x 256 x 3 at any scale: a plain material with a little 1/f variation."""
    return tinted(np.clip(1.0 + amount * noise(rng, 256, 1.2), 0.3, 1.7), rgb)


def car(rng: np.random.Generator, x: float, z: float, rgb: tuple[float, float, float]) -> list[Rect]:
    """A car whose back faces the camera, centred at ``x`` m, its back ``z`` m ahead: back, the side nearer the
    street's middle, four wheels showing below the body, and its shadow on the road."""
    width, length, y0, y1 = 1.8, 4.3, HEIGHT - 1.45, HEIGHT - 0.2
    side_x = x + width / 2 if x < 0 else x - width / 2
    tyre = plain(rng, (0.05, 0.05, 0.05), 0.2)
    rects = [Rect(2, z, (x - width / 2, x + width / 2), (y0, y1), car_back(rng, rgb), 100),
             Rect(0, side_x, (z, z + length), (y0, y1), car_side(rng, rgb), 100),
             Rect(1, HEIGHT - 0.002, (x - width / 2 - 0.1, x + width / 2 + 0.1), (z - 0.3, z + length + 0.2),
                  asphalt(rng, 0.09), 128)]
    for wheel_x in (x - width / 2 + 0.05, x + width / 2 - 0.3):
        rects.append(Rect(2, z + 0.6, (wheel_x, wheel_x + 0.25), (HEIGHT - 0.6, HEIGHT), tyre, 100))
    for wheel_z in (z + 0.45, z + length - 1.05):
        rects.append(Rect(0, side_x + (0.01 if x < 0 else -0.01), (wheel_z, wheel_z + 0.6), (HEIGHT - 0.6, HEIGHT),
                          tyre, 100))
    return rects


@dataclass(frozen=True)
class Layout:
    """The street's plan, in m: the road's half width, the pavements' width, the hedges' height, the far wall's
    distance, each car's (x, z) (the middle of its back) and each pole's."""

    road: float = 7.0
    pavement: float = 3.0
    hedge: float = 1.8
    end: float = 60.0
    cars: tuple[tuple[float, float], ...] = ((-5.5, 12.0), (-5.5, 25.0), (5.5, 16.0), (2.0, 20.0), (-1.8, 35.0),
                                             (5.5, 40.0))
    poles: tuple[tuple[float, float], ...] = ((-9.6, 12.0), (9.6, 8.0))


CAR_COLOURS = ((0.7, 0.7, 0.72), (0.15, 0.2, 0.45), (0.55, 0.1, 0.08), (0.85, 0.85, 0.85), (0.1, 0.1, 0.1),
               (0.35, 0.4, 0.35))


def street(rng: np.random.Generator, plan: Layout) -> list[Rect]:
    """The scene's rectangles: road, lines, pavements, hedges, a far wall, cars and poles. Of two in one plane the
    first listed is seen."""
    paint = plain(rng, (0.8, 0.8, 0.78), 0.08)
    outer, far = plan.road + plan.pavement, 300.0
    rects = [Rect(1, HEIGHT, (-plan.road, plan.road), (0.0, far), asphalt(rng, 0.30), 128)]
    for sign in (-1, 1):
        span = lambda near, away: tuple(sorted((sign * near, sign * away)))  # noqa: E731
        rects += [Rect(1, HEIGHT, span(plan.road, outer), (0.0, far), asphalt(rng, 0.42), 128),
                  Rect(1, HEIGHT - 0.001, span(plan.road - 0.25, plan.road - 0.12), (0.0, far), paint, 128),
                  Rect(0, sign * outer, (0.0, far), (HEIGHT - plan.hedge, HEIGHT),
                       plain(rng, (0.16, 0.26, 0.10), 0.45), 64)]
    rects.append(Rect(1, HEIGHT, (-far, far), (0.0, far), plain(rng, (0.25, 0.30, 0.18), 0.35), 64))  # the verges
    for start in np.arange(2.0, far, 9.0):   # the dashed centre line: 3 m marks, 6 m gaps
        rects.append(Rect(1, HEIGHT - 0.001, (-0.06, 0.06), (start, start + 3.0), paint, 128))
    rects.append(Rect(2, plan.end, (-far, far), (-30.0, HEIGHT), facade(rng, (0.55, 0.55, 0.6)), 64, 0.9))
    for (x, z), rgb in zip(plan.cars, CAR_COLOURS):
        rects += car(rng, x, z, rgb)
    for x, z in plan.poles:
        rects.append(Rect(2, z, (x - 0.06, x + 0.06), (-6.0, HEIGHT), plain(rng, (0.4, 0.4, 0.42)), 128))
    return rects


ALONG = {0: (2, 1), 1: (0, 2), 2: (0, 1)}   # a rectangle's axis -> the axes of its ``first`` and ``second`` spans


def rays(width: int, height: int) -> np.ndarray:
    """-> float32 3 x (height * S) x (width * S) ray directions (z = 1) of the crop's pixels, S x S per pixel."""
    offsets = (np.arange(SUPERSAMPLING) + 0.5) / SUPERSAMPLING - 0.5
    columns = (np.arange(width)[:, None] + offsets).ravel() + CROP_ORIGIN[0]
    rows = (np.arange(height)[:, None] + offsets).ravel() + CROP_ORIGIN[1]
    x, y = np.meshgrid((columns - FRAME_CENTRE[0]) / FOCAL, (rows - FRAME_CENTRE[1]) / FOCAL)
    return np.stack([x, y, np.ones_like(x)]).astype(np.float32)


def bilinear(texture: np.ndarray, columns: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """float32 H x W x 3 texture, N texel columns and rows (any float, the texture tiled) -> float32 N x 3."""
    count = columns.size
    padded = -count % REMAP_ROW
    maps = [np.pad(np.mod(values, size).astype(np.float32), (0, padded)).reshape(-1, REMAP_ROW)
            for values, size in ((columns, texture.shape[1]), (rows, texture.shape[0]))]
    texels = cv2.remap(texture, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return texels.reshape(-1, 3)[:count]


def window(rect: Rect, origin_x: float, shape: tuple[int, int]) -> tuple[slice, slice] | None:
    """The rows and columns of an H x W grid of rays (``rays``) that can see ``rect`` from (origin_x, 0, 0): its
    corners' bounding box, the whole grid where a corner is less than 1 m ahead; None where it is outside."""
    corners = np.zeros((4, 3))
    corners[:, rect.axis] = rect.at
    first, second = ALONG[rect.axis]
    corners[:, first] = np.repeat(rect.first, 2)
    corners[:, second] = np.tile(rect.second, 2)
    if corners[:, 2].min() < 1.0:
        return slice(0, shape[0]), slice(0, shape[1])
    scale = FOCAL * SUPERSAMPLING
    columns = scale * (corners[:, 0] - origin_x) / corners[:, 2] + SUPERSAMPLING * (FRAME_CENTRE[0] - CROP_ORIGIN[0])
    rows = scale * corners[:, 1] / corners[:, 2] + SUPERSAMPLING * (FRAME_CENTRE[1] - CROP_ORIGIN[1])
    left, right = max(int(columns.min()) - 2, 0), min(int(columns.max()) + 3, shape[1])
    top, bottom = max(int(rows.min()) - 2, 0), min(int(rows.max()) + 3, shape[0])
    return (slice(top, bottom), slice(left, right)) if left < right and top < bottom else None


def cast(rects: list[Rect], origin_x: float, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The scene seen from (origin_x, 0, 0) along float32 3 x H x W directions -> (float32 H x W x 3 colour in
    about [0, 1], float32 H x W depth in m, inf where no rectangle is hit)."""
    origin = (origin_x, 0.0, 0.0)
    depth = np.full(direction.shape[1:], np.inf, np.float32)
    colour = np.zeros(direction.shape[1:] + (3,), np.float32)
    for rect in rects:
        seen = window(rect, origin_x, depth.shape)
        if seen is None:
            continue
        ray, near, paint = direction[(slice(None),) + seen], depth[seen], colour[seen]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (rect.at - origin[rect.axis]) / ray[rect.axis]
        first, second = (origin[axis] + t * ray[axis] for axis in ALONG[rect.axis])
        hit = ((t > 0) & (t < near) & (first > rect.first[0]) & (first < rect.first[1])
               & (second > rect.second[0]) & (second < rect.second[1]))
        if not hit.any():
            continue
        texels = bilinear(rect.texture, (first[hit] - rect.first[0]) * rect.per_metre,
                          (second[hit] - rect.second[0]) * rect.per_metre)
        paint[hit] = texels * rect.light
        near[hit] = t[hit]
    return colour, depth


def camera(colour: np.ndarray, rng: np.random.Generator, blur: float, grain: float) -> np.ndarray:
    """float32 (H * S) x (W * S) x 3 radiance in about [0, 1] -> uint8 H x W x 3 RGB: each pixel the mean of its
    S x S rays, a Gaussian blur of ``blur`` px, sensor noise of std ``grain`` (of 255) and rounding."""
    height, width = colour.shape[0] // SUPERSAMPLING, colour.shape[1] // SUPERSAMPLING
    image = cv2.resize(colour, (width, height), interpolation=cv2.INTER_AREA)
    if blur:
        image = cv2.GaussianBlur(image, (0, 0), blur)
    image = 255 * image + grain * rng.standard_normal(image.shape).astype(np.float32)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def render_street_pair(width: int = 1224, height: int = 200, seed: int = 0, blur: float = 0.5,
                       grain: float = 1.5, plan: Layout = Layout()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """-> (left uint8 H x W x 3 RGB, right uint8 H x W x 3 RGB, left disparity float32 H x W in px)."""
    rng = np.random.default_rng(seed)
    rects = street(rng, plan)
    direction = rays(width, height)
    left, depth = cast(rects, 0.0, direction)
    right, _ = cast(rects, BASELINE, direction)
    centre = SUPERSAMPLING // 2
    disparity = (FOCAL * BASELINE / depth[centre::SUPERSAMPLING, centre::SUPERSAMPLING]).astype(np.float32)
    return camera(left, rng, blur, grain), camera(right, rng, blur, grain), disparity


def main() -> None:
    """``python -m tests.street FOLDER``: the bundled sample (left.png, right.png, disparity.pfm) into FOLDER."""
    import argparse
    from pathlib import Path

    from dmn_runtime.io.formats import write_pfm
    from dmn_runtime.io.images import write_image

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("folder", type=Path)
    folder = parser.parse_args().folder
    left, right, disparity = render_street_pair()
    write_image(folder / "left.png", left)
    write_image(folder / "right.png", right)
    write_pfm(folder / "disparity.pfm", disparity)


if __name__ == "__main__":
    main()
