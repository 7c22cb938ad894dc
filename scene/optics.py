"""From the lit tray to the camera's JPEG: belt background, projection, uneven light, optics, sensor, codec.

Order follows the light: the tray (already lit by its own shading) casts a shadow on the belt and
is projected by the homography; the lamp's falloff and the lens's vignetting multiply the scene,
stray light (haze) lifts its blacks, the optics blur it, the sensor adds shot and read noise (mostly in luminance, some in colour, as a
demosaiced sensor does), and the JPEG codec has the last word.
"""

from __future__ import annotations

import functools
import math
from statistics import NormalDist

import cv2
import numpy as np

from scene.camera import View
from scene.noise import smooth_noise
from scene.params import SceneParams

# Belts and benches around the tray (BGR, texture strength, streak strength along the belt).
BACKGROUND_TABLE: dict[str, tuple[tuple[float, float, float], float, float]] = {
    "belt_grey": ((92.0, 94.0, 96.0), 0.06, 0.05),
    "belt_black": ((34.0, 35.0, 37.0), 0.10, 0.06),
    "belt_green": ((70.0, 104.0, 52.0), 0.06, 0.05),
    "belt_white": ((206.0, 210.0, 212.0), 0.03, 0.03),
    "bench_steel": ((150.0, 148.0, 144.0), 0.04, 0.10),
}


def background(view: View, params: SceneParams, rng: np.random.Generator) -> np.ndarray:
    """The belt under the tray, BGR uint8, with wear streaks running along it (image x) and the tray's shadow.

    Drawn at half resolution: it is a plain texture, mostly hidden under the tray.
    """
    width, height = view.image_size
    half_w, half_h = max(2, (width + 1) // 2), max(2, (height + 1) // 2)
    colour, texture, streaks = BACKGROUND_TABLE[params.background]
    scale = view.px_per_mm / 2
    tone = smooth_noise(rng, half_w, half_h, max(1.0, 0.6 * scale))
    tone *= np.float32(texture)
    lines = rng.standard_normal((max(2, int(half_h / max(1.0, 1.5 * scale))), max(2, half_w // 64)), dtype=np.float32)
    tone += cv2.resize(lines, (half_w, half_h), interpolation=cv2.INTER_LINEAR) * np.float32(streaks)
    tone += np.float32(1.0)
    shadow = np.zeros((max(2, height // 8), max(2, width // 8)), np.float32)
    angle = math.radians(params.light_dir_deg)
    lift = 12.0 * view.px_per_mm
    shifted = (view.corners_px() - lift * np.array([math.cos(angle), math.sin(angle)])) / 8.0
    cv2.fillPoly(shadow, [np.round(shifted * 16).astype(np.int32)], 1.0, cv2.LINE_AA, 4)
    shadow = cv2.GaussianBlur(shadow, (0, 0), max(1.0, lift / 16.0))
    tone *= 1.0 - 0.45 * cv2.resize(shadow, (half_w, half_h), interpolation=cv2.INTER_LINEAR)
    half = cv2.convertScaleAbs(tone[..., None] * np.asarray(colour, np.float32))
    return cv2.resize(half, (width, height), interpolation=cv2.INTER_LINEAR)


def project(canvas: np.ndarray, alpha: np.ndarray, view: View, backdrop: np.ndarray) -> np.ndarray:
    """Warp the rectified tray (BGR uint8, alpha float32) into the image over the backdrop."""
    flags = dict(flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    warped = cv2.warpPerspective(canvas, view.canvas_to_image, view.image_size, **flags)
    weight = cv2.warpPerspective(alpha, view.canvas_to_image, view.image_size, **flags)
    return cv2.blendLinear(warped, backdrop, weight, np.float32(1.0) - weight)


def lighting(view: View, params: SceneParams) -> np.ndarray:
    """Gain per pixel and channel (float32 BGR): exposure, white balance, a lamp falloff and cos^4-like vignetting."""
    width, height = view.image_size
    small_w, small_h = max(2, width // 16), max(2, height // 16)
    xs = (np.arange(small_w, dtype=np.float32) + 0.5) / small_w - 0.5
    ys = (np.arange(small_h, dtype=np.float32) + 0.5) / small_h - 0.5
    aspect = height / width
    gx, gy = np.meshgrid(xs, ys * aspect)
    angle = math.radians(params.light_dir_deg)
    falloff = 1.0 + params.light_gradient * (gx * math.cos(angle) + gy * math.sin(angle)) / 0.5
    radius2 = (gx**2 + gy**2) / (0.25 * (1 + aspect**2))
    vignette = 1.0 - params.vignetting * radius2**1.5
    gain = falloff * vignette * params.exposure
    if params.shadow > 0:  # a soft-edged cast shadow over the side away from the light
        across = -(gx * math.cos(angle) + gy * math.sin(angle)) - params.shadow_edge
        gain = gain * (1.0 - params.shadow / (1.0 + np.exp(-across / 0.04)))
    gain = gain[..., None] * np.asarray(params.white_balance)
    return cv2.resize(gain.astype(np.float32), (width, height), interpolation=cv2.INTER_LINEAR)


def _glare(view: View, params: SceneParams) -> np.ndarray:
    """A specular hot spot on the light's side of the picture (a lamp mirrored in wet leaves or plastic), BGR uint8."""
    width, height = view.image_size
    small_w, small_h = max(2, width // 16), max(2, height // 16)
    xs = (np.arange(small_w, dtype=np.float32) + 0.5) / small_w - 0.5
    ys = ((np.arange(small_h, dtype=np.float32) + 0.5) / small_h - 0.5) * (height / width)
    gx, gy = np.meshgrid(xs, ys)
    angle = math.radians(params.light_dir_deg)
    cx, cy = 0.28 * math.cos(angle), 0.28 * math.sin(angle) * (height / width)
    spot = np.exp(-((gx - cx) ** 2 + (gy - cy) ** 2) / (2 * 0.12**2)) * (255.0 * params.glare)
    spot = cv2.resize(spot.astype(np.float32), (width, height), interpolation=cv2.INTER_LINEAR)
    return cv2.convertScaleAbs(cv2.merge([spot, spot, spot]))


@functools.lru_cache(maxsize=64)
def _noise_table(sigma: float) -> np.ndarray:
    """Random bytes -> Gaussian sensor noise in grey levels (the 256 quantiles of N(0, sigma))."""
    quantiles = [NormalDist().inv_cdf((i + 0.5) / 256) for i in range(256)]
    return np.round(np.array(quantiles) * sigma).astype(np.int16)


def expose(image: np.ndarray, view: View, params: SceneParams, rng: np.random.Generator) -> tuple[np.ndarray, bytes]:
    """Lighting, optics, sensor and codec on a BGR uint8 image: (BGR uint8 as decoded, JPEG bytes or b"")."""
    image = cv2.multiply(image, lighting(view, params), dtype=cv2.CV_8U)
    if params.glare > 0:
        image = cv2.add(image, _glare(view, params), dtype=cv2.CV_8U)
    if params.haze > 0:  # veiling glare: stray light lifts the blacks towards the scene's mean colour
        mean = np.full_like(image, np.round(cv2.mean(image)[:3]).astype(np.uint8))
        image = cv2.addWeighted(image, 1.0 - params.haze, mean, params.haze, 0.0)
    if params.blur_px > 0.15:
        image = cv2.GaussianBlur(image, (0, 0), params.blur_px)
    if params.sharpen > 0:  # the camera's unsharp mask: haloes along every edge, grit and noise lifted
        soft = cv2.GaussianBlur(image, (0, 0), 1.2)
        image = cv2.addWeighted(image, 1.0 + params.sharpen, soft, -params.sharpen, 0.0)
    if params.noise_sigma > 0:
        raw = np.frombuffer(rng.bytes(image.size), np.uint8).reshape(image.shape)
        image = cv2.add(image, cv2.LUT(raw, _noise_table(round(params.noise_sigma, 2))), dtype=cv2.CV_8U)
    if params.jpeg_quality <= 0:
        return image, b""
    ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, params.jpeg_quality])
    if not ok:  # pragma: no cover - OpenCV refuses only impossible images
        raise RuntimeError("JPEG encoding failed")
    return cv2.imdecode(encoded, cv2.IMREAD_COLOR), encoded.tobytes()
