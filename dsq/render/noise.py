"""Depth-noise model of a time-of-flight / structured-light depth camera.

Axial noise only: each pixel's depth z (metres, along the optical axis) is perturbed by a
zero-mean Gaussian with standard deviation

    sigma(z) = noise_scale · (0.0012 + 0.0019 · (z − 0.4)²)

(Nguyen, Izadi & Lovell 2012, the axial model fitted to the Kinect). The point moves along its
own pixel's viewing ray, so it still projects to the same pixel and its camera-frame z equals
the noisy depth. ``noise_scale = 0`` gives exact depths and draws no random numbers.
"""

from __future__ import annotations

import numpy as np

#: Constant term of the axial model, metres.
SIGMA_0 = 0.0012
#: Quadratic coefficient of the axial model, 1/metre.
SIGMA_2 = 0.0019
#: Depth of the model's minimum, metres.
Z_0 = 0.4


def axial_sigma(depth: np.ndarray, noise_scale: float) -> np.ndarray:
    """Standard deviation (n,) float64, metres, of the axial noise at depths ``depth`` (n,)."""
    z = np.asarray(depth, dtype=np.float64)
    return noise_scale * (SIGMA_0 + SIGMA_2 * (z - Z_0) ** 2)


def noisy_depth(depth: np.ndarray, noise_scale: float, rng: np.random.Generator) -> np.ndarray:
    """Depths (n,) float64 with axial noise added; one standard normal drawn per pixel, in the
    order given. Returns the input unchanged (and draws nothing) when ``noise_scale == 0``."""
    z = np.asarray(depth, dtype=np.float64)
    if noise_scale == 0.0 or z.size == 0:
        return z
    return z + axial_sigma(z, noise_scale) * rng.standard_normal(z.shape)


def model_description(noise_scale: float, distance: float) -> dict[str, object]:
    """The noise settings as a JSON-ready mapping (written into ``summary.json``);
    ``distance`` is the camera distance, at which the typical sigma is reported."""
    return {
        "model": "axial Gaussian on the camera-frame depth z, along the viewing ray "
        "(Nguyen, Izadi & Lovell 2012)",
        "sigma_m": f"noise_scale * ({SIGMA_0} + {SIGMA_2} * (z - {Z_0})^2)",
        "noise_scale": float(noise_scale),
        "sigma_at_distance_m": float(axial_sigma(np.array(distance), noise_scale)),
        "lateral": "none",
    }
