"""Band-limited noise fields for textures and lighting, cheap at any resolution.

White noise on a coarse grid (one sample per `cell_px`) upsampled once to full size: the cost is
one resize whatever the feature size, and the feature size is set in pixels by the caller from
millimetres, so a texture looks the same whether a cell is 50 or 500 pixels across. Octaves are
summed on the coarse grids before the one full-size resize.
"""

from __future__ import annotations

import cv2
import numpy as np


def smooth_noise(rng: np.random.Generator, width: int, height: int, cell_px: float, channels: int = 1) -> np.ndarray:
    """Zero-mean, unit-variance noise of feature size `cell_px`, float32 (height, width[, channels])."""
    return fractal_noise(rng, width, height, cell_px, octaves=1, channels=channels)


def fractal_noise(
    rng: np.random.Generator,
    width: int,
    height: int,
    cell_px: float,
    octaves: int = 3,
    persistence: float = 0.5,
    channels: int = 1,
) -> np.ndarray:
    """Sum of octaves (each half the feature size, `persistence` times the amplitude), about unit variance."""
    cell_px = max(float(cell_px), 1.0)
    finest = max(cell_px / 2 ** (octaves - 1), 1.0)
    grid_w, grid_h = max(2, int(round(width / finest)) + 1), max(2, int(round(height / finest)) + 1)
    total = np.zeros((grid_h, grid_w, channels), np.float32)
    amplitude, norm = 1.0, 0.0
    for octave in range(octaves):
        cell = max(cell_px / 2**octave, 1.0)
        ow, oh = max(2, int(round(width / cell)) + 1), max(2, int(round(height / cell)) + 1)
        layer = rng.standard_normal((oh, ow, channels), dtype=np.float32)
        if (ow, oh) != (grid_w, grid_h):
            layer = cv2.resize(layer, (grid_w, grid_h), interpolation=cv2.INTER_CUBIC).reshape(grid_h, grid_w, channels)
        total += np.float32(amplitude) * layer
        norm += amplitude**2
        amplitude *= persistence
    if finest <= 1.0 and (grid_w, grid_h) == (width + 1, height + 1):
        field = np.ascontiguousarray(total[:height, :width])
    else:
        interpolation = cv2.INTER_CUBIC if finest > 3.0 else cv2.INTER_LINEAR
        field = cv2.resize(total, (width, height), interpolation=interpolation)
    field = field.reshape(height, width) if channels == 1 else field.reshape(height, width, channels)
    # unit variance after interpolation, so that a threshold means the same coverage at any scale
    step = max(1, int(min(width, height) // 200))
    field *= np.float32(1.0) / (field[::step, ::step].std(axis=(0, 1)) + np.float32(1e-6))
    return field


def ramp(x: np.ndarray, edge0: float, edge1: float) -> np.ndarray:
    """Linear 0..1 between the edges, clipped: a cheap smoothstep for textures."""
    out = x - np.float32(edge0)
    out *= np.float32(1.0 / (edge1 - edge0))
    np.clip(out, 0.0, 1.0, out=out)
    return out


def smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    t = ramp(x, edge0, edge1)
    return t * t * (3.0 - 2.0 * t)
