"""Comparing rendered images with references: the two-knob tolerance of Filament's renderdiff.

A pixel *differs* when any channel differs by more than ``threshold`` (of 255); an image *matches* when at most
``max_fraction`` of its pixels differ. The diff image amplifies the differences so that a one-step change shows.
Pure numpy: the same comparison serves ``psd check``, the ``psd_snapshot`` pytest fixture and this project's tests.
"""

from __future__ import annotations

import dataclasses

import numpy as np

DEFAULT_THRESHOLD = 5  # per-channel difference (of 255) at which a pixel counts as different
DEFAULT_MAX_FRACTION = 0.001  # fraction of different pixels allowed
DIFF_AMPLIFICATION = 10


@dataclasses.dataclass(frozen=True)
class ImageComparison:
    """The numbers of one comparison."""

    same_size: bool
    worst: int  # largest per-channel difference, 0..255 (255 when the sizes differ)
    fraction: float  # fraction of pixels that differ (1.0 when the sizes differ)
    threshold: int
    max_fraction: float

    @property
    def matches(self) -> bool:
        return self.same_size and self.fraction <= self.max_fraction

    def describe(self) -> str:
        if not self.same_size:
            return "image size differs from the reference"
        return (f"{100 * self.fraction:.3f} % of pixels differ by more than {self.threshold}/255 "
                f"(allowed {100 * self.max_fraction:.3g} %), worst channel difference {self.worst}")


def _rgba(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 2:
        image = image[..., None].repeat(3, axis=2)
    if image.shape[2] == 3:
        image = np.concatenate([image, np.full(image.shape[:2] + (1,), 255, image.dtype)], axis=2)
    return image.astype(np.int16)


def compare_images(actual: np.ndarray, expected: np.ndarray, *, threshold: int = DEFAULT_THRESHOLD,
                   max_fraction: float = DEFAULT_MAX_FRACTION) -> ImageComparison:
    """Compare two ``(H, W, 3|4) uint8`` images (RGB and RGBA compare as RGBA with opaque alpha)."""
    a, e = _rgba(actual), _rgba(expected)
    if a.shape != e.shape:
        return ImageComparison(False, 255, 1.0, threshold, max_fraction)
    diff = np.abs(a - e)
    return ImageComparison(True, int(diff.max(initial=0)), float((diff.max(axis=2) > threshold).mean()) if diff.size
                           else 0.0, threshold, max_fraction)


def diff_image(actual: np.ndarray, expected: np.ndarray, *, amplification: int = DIFF_AMPLIFICATION) -> np.ndarray:
    """The per-channel difference × ``amplification``, opaque, ``(H, W, 4) uint8`` (the smaller common area when
    the sizes differ)."""
    a, e = _rgba(actual), _rgba(expected)
    h, w = min(a.shape[0], e.shape[0]), min(a.shape[1], e.shape[1])
    out = np.clip(np.abs(a[:h, :w] - e[:h, :w]) * amplification, 0, 255).astype(np.uint8)
    out[..., 3] = 255
    return out
