"""sRGB and linear colour, as images and the materials' base colours need.
"""

import numpy as np


def srgb_to_linear(c):
    """Linear values (any shape) of sRGB-encoded ones in 0..1."""
    c = np.asarray(c, float)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c):
    """sRGB-encoded values (any shape) of linear ones, clipped to 0..1."""
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)
