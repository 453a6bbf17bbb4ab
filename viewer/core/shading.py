"""The shading model: CPU twins of ``shaders/shading.glsl`` and the colour path of ``shaders/mesh.frag``.

Same names, same argument order, same operations, so a pixel of a rendered frame can be predicted on the CPU
(``tests/test_gpu_shading.py``). Colours are sRGB at the boundary and lit in linear light (gamma 2.2); vectors are
world space, unit length, pointing away from the surface (``n`` the normal, ``v`` towards the eye, ``l`` towards
the light).
"""

from __future__ import annotations

import numpy as np

_RAMP = np.array([[0.05, 0.05, 0.35], [0.00, 0.45, 0.90], [0.10, 0.80, 0.60], [0.95, 0.85, 0.10],
                  [0.85, 0.10, 0.05]])

#: The lighting presets, in the order of ``uniform int u_lighting`` in mesh.frag (0 studio, 1 headlight, 2 normals).
LIGHTING_PRESETS = ("studio", "headlight", "normals")

# The automatic heat-map scale (``heatmap_scale``): this percentile of the moving vertices' |corrective|, so one spike
# does not turn the rest of the map blue; at least HEATMAP_FLOOR x the rest bounding-box diagonal; over a regular
# sample of at most HEATMAP_SAMPLE vertices.
HEATMAP_PERCENTILE = 98.0
HEATMAP_FLOOR = 1e-3
HEATMAP_SAMPLE = 4096

KEY_RADIANCE = np.array([1.45, 1.36, 1.24])
FILL_RADIANCE = np.array([0.26, 0.30, 0.40])
RIM_COLOR = np.array([0.30, 0.33, 0.40])
SKY = np.array([0.11, 0.12, 0.15])
GROUND = np.array([0.035, 0.03, 0.025])


def _dot(a, b):
    return np.sum(np.asarray(a, np.float64) * np.asarray(b, np.float64), axis=-1, keepdims=True)


def _normalize(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def srgb_to_linear(c):
    """GLSL twin: ``srgb_to_linear`` (gamma 2.2)."""
    return np.power(np.maximum(np.asarray(c, dtype=np.float64), 0.0), 2.2)


def linear_to_srgb(c):
    """GLSL twin: ``linear_to_srgb`` (gamma 2.2)."""
    return np.power(np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0), 1.0 / 2.2)


def heat_ramp(t) -> np.ndarray:
    """sRGB colour of the displacement heat map at ``t`` in [0, 1].  GLSL twin: ``heat_ramp``.

    Dark blue (0) → blue → teal → yellow → red (1), piecewise linear in sRGB.

    Parameters
    ----------
    t : float or (...) array

    Returns
    -------
    (..., 3) float64
    """
    x = np.clip(np.asarray(t, dtype=np.float64), 0.0, 1.0) * 4.0
    i = np.minimum(np.floor(x).astype(int), 3)
    f = (x - i)[..., None]
    return _RAMP[i] * (1.0 - f) + _RAMP[i + 1] * f


def heatmap_sample(vertex_count: int) -> np.ndarray:
    """The vertices the automatic heat-map scale looks at: a regular sample of at most :data:`HEATMAP_SAMPLE`."""
    return np.arange(0, vertex_count, max(1, vertex_count // HEATMAP_SAMPLE))


def heatmap_scale(magnitudes, diagonal: float) -> float:
    """The displacement that maps to the top of the heat ramp: the :data:`HEATMAP_PERCENTILE` percentile of the
    magnitudes above the floor ``HEATMAP_FLOOR * diagonal``, else the floor.

    Parameters
    ----------
    magnitudes : (n,) float, |corrective| of (a sample of) the vertices, rest-space units
    diagonal : float, the rest bounding-box diagonal
    """
    floor = HEATMAP_FLOOR * float(diagonal)
    m = np.asarray(magnitudes, dtype=np.float64).ravel()
    moving = m[m > floor]
    return float(np.percentile(moving, HEATMAP_PERCENTILE)) if len(moving) else floor


def tone_map(color) -> np.ndarray:
    """Soft shoulder instead of a hard clip on highlights.  GLSL twin: ``tone_map`` in shading.glsl."""
    color = np.asarray(color, np.float64)
    return color / (1.0 + 0.25 * color)


def wire_coverage(edge_distance, width: float) -> np.ndarray:
    """Coverage of a wireframe line at fragments ``edge_distance`` pixels from the three edges, lines ``width``
    pixels from the edge at half coverage.  GLSL twin: ``wire_coverage`` in shading.glsl.

    Parameters
    ----------
    edge_distance : (..., 3) float

    Returns
    -------
    (...) float64 in [0, 1]
    """
    edge = np.min(np.asarray(edge_distance, np.float64), axis=-1)
    t = np.clip((edge - (width - 0.5)) / 1.0, 0.0, 1.0)
    return 1.0 - t * t * (3.0 - 2.0 * t)  # GLSL smoothstep


def directional(n, v, l, radiance, albedo, shininess: float, specular: float) -> np.ndarray:
    """One directional light: wrapped Lambert diffuse plus a normalised Blinn–Phong highlight.
    GLSL twin: ``directional``.

    Parameters
    ----------
    n, v, l : (..., 3) unit vectors
    radiance, albedo : (..., 3) linear RGB

    Returns
    -------
    (..., 3) float64 linear RGB
    """
    ndl = _dot(n, l)
    diffuse = np.maximum((ndl + 0.15) / 1.15, 0.0)
    h = _normalize(np.asarray(l, np.float64) + np.asarray(v, np.float64))
    spec = np.where(ndl > 0.0, specular * (shininess + 8.0) / 25.13 * np.power(np.maximum(_dot(n, h), 0.0),
                                                                                shininess), 0.0)
    return np.asarray(radiance) * (np.asarray(albedo) * diffuse + spec * np.maximum(ndl, 0.0))


def studio_lighting(n, v, albedo, key_dir, fill_dir, rim_dir) -> np.ndarray:
    """Key + fill + rim lights over a sky/ground hemisphere ambient.  GLSL twin: ``studio_lighting``."""
    n = np.asarray(n, np.float64)
    albedo = np.asarray(albedo, np.float64)
    color = albedo * (GROUND + (SKY - GROUND) * (0.5 + 0.5 * n[..., 1:2]))
    color = color + directional(n, v, key_dir, KEY_RADIANCE, albedo, 48.0, 0.25)
    color = color + directional(n, v, fill_dir, FILL_RADIANCE, albedo, 16.0, 0.05)
    rim = np.power(1.0 - np.maximum(_dot(n, v), 0.0), 3.0) * np.maximum(_dot(n, rim_dir) + 0.3, 0.0)
    return color + RIM_COLOR * rim


def headlight_lighting(n, v, albedo) -> np.ndarray:
    """A single light at the eye over a flat ambient.  GLSL twin: ``headlight_lighting``."""
    albedo = np.asarray(albedo, np.float64)
    return albedo * 0.15 + directional(n, v, v, np.full(3, 1.15), albedo, 32.0, 0.15)


def shade(n, v, srgb, *, lighting: str = "studio", key_dir=None, fill_dir=None, rim_dir=None,
          texel=None) -> np.ndarray:
    """Final sRGB colour of a fragment, as ``mesh.frag`` computes it (no heat map, no wireframe).
    GLSL twin: ``main`` of mesh.frag.

    Parameters
    ----------
    n, v : (..., 3) unit normal (already flipped for back faces) and direction to the eye
    srgb : (..., 3) base colour
    lighting : "studio" | "headlight" | "normals"
    key_dir, fill_dir, rim_dir : (3,) studio light directions (``viewer.gpu.renderer.light_directions``)
    texel : (..., 3) sRGB base-colour texture sample (``u_base_texture`` at the fragment's uv), optional

    Returns
    -------
    (..., 3) float64 sRGB in [0, 1]
    """
    albedo = srgb_to_linear(srgb)
    if texel is not None:
        albedo = albedo * srgb_to_linear(np.asarray(texel, np.float64)[..., :3])
    if lighting == "normals":
        color = srgb_to_linear(0.5 + 0.5 * np.asarray(n, np.float64))
    elif lighting == "headlight":
        color = headlight_lighting(n, v, albedo)
    else:
        color = studio_lighting(n, v, albedo, key_dir, fill_dir, rim_dir)
    return linear_to_srgb(tone_map(color))
