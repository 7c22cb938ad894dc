"""A strong magenta cast taken out of the picture before the tray is analysed.

Red-and-blue LED grow lights, and a camera's white balance under them, turn a tray magenta. The green channel falls,
excess green turns negative on every leaf, and the CNN, trained on casts of up to about a quarter a channel, sees no
seedling: the real photographs of shared/data/real under a grow-light cast (B x 1.4, G x 0.55, R x 1.1) had 63 of
their 89 clear cells right. So the picture's light is estimated by shades of grey: the Minkowski 6-norm of each
channel, which the brightest surfaces (foam, labels, perlite, the bench) dominate, as they reflect the light's own
colour. Only where green lies below `GREEN_MIN` of the three channels' mean is each channel scaled to make that
estimate grey. That is beyond every rendered training picture (144 rendered trays of every look: lowest 0.86, a
warm-magenta white balance), so a picture the CNN was trained for is left exactly as it was. The other way, a green
picture, is never corrected: a tray covered by large leaves is green for a good reason. The tray is held for review,
because the correction is an estimate.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

GREEN_MIN = 0.8
_NORM_P = 6
_SAMPLE_PX = 40_000  # the estimate reads about this many pixels, evenly spread: the light's colour needs no more


@dataclass(frozen=True)
class CastCorrection:
    """The picture's light as estimated (B, G, R over their mean) and the gains applied to it ((1, 1, 1): none)."""

    light_bgr: tuple[float, float, float] = (1.0, 1.0, 1.0)
    gains_bgr: tuple[float, float, float] = (1.0, 1.0, 1.0)

    @property
    def applied(self) -> bool:
        return self.gains_bgr != (1.0, 1.0, 1.0)

    def words(self) -> str:
        """What was done, for the operator ("" when nothing was)."""
        if not self.applied:
            return ""
        light = " / ".join(f"{v:.2f}" for v in self.light_bgr)
        gains = " / ".join(f"{v:.2f}" for v in self.gains_bgr)
        return (f"the picture had a strong magenta cast (grow lights? its light B / G / R {light} of their mean): it was "
                f"taken out by gains {gains} before the cells were classified; check the classes")

    def to_dict(self) -> dict:
        return {"corrected": self.applied, "light_bgr": [round(v, 3) for v in self.light_bgr],
                "gains_bgr": [round(v, 3) for v in self.gains_bgr]}


NO_CORRECTION = CastCorrection()


def light_bgr(image_bgr: np.ndarray) -> np.ndarray:
    """The colour of the light on the picture (shades of grey), each channel over the three channels' mean."""
    step = max(1, round(np.sqrt(image_bgr.shape[0] * image_bgr.shape[1] / _SAMPLE_PX)))
    sample = image_bgr[::step, ::step].reshape(-1, 3).astype(np.float32) / 255.0
    norm = np.power(np.mean(sample**_NORM_P, axis=0), 1.0 / _NORM_P)
    mean = float(norm.mean())
    return norm / mean if mean > 0 else np.ones(3, np.float32)


def remove_strong_cast(image_bgr: np.ndarray) -> tuple[np.ndarray, CastCorrection]:
    """The picture with a magenta cast beyond the training pictures' taken out (else the picture itself, unchanged)."""
    light = light_bgr(image_bgr)
    estimate = tuple(round(float(v), 4) for v in light)
    if light[1] >= GREEN_MIN:
        return image_bgr, CastCorrection(estimate)
    gains = 1.0 / np.maximum(light, 1e-3)
    table = np.clip(np.arange(256, dtype=np.float32)[:, None] * gains[None, :], 0, 255).round().astype(np.uint8)
    corrected = cv2.LUT(image_bgr, table.reshape(256, 1, 3))
    return corrected, CastCorrection(estimate, tuple(round(float(v), 4) for v in gains))
