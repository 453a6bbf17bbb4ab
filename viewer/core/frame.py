"""What one frame of deformation needs: the contract between the rig (CPU) and the renderer (GPU).

Per-vertex corrective data are *rows*: dense (row v is vertex v, ``slots`` None) or sparse (only the vertices some
shape moves have a row; ``slots[v]`` is the row, −1 for none), float32 or float16 (``viewer.core.storage``).

``StaticInputs`` change only when a file is loaded or the solver is re-solved (they are uploaded once);
``FrameInputs`` change with the pose (uploaded every frame: bone matrices and activations, a few KB).

``viewer.core.rig.Rig`` produces both; ``viewer.core.deform.deform_cpu`` evaluates them on the CPU (the reference);
``viewer.gpu.renderer`` evaluates them in the vertex shader. Same arrays, same order of operations.
"""

from __future__ import annotations

import dataclasses

import numpy as np

# Activation modes. The shader is compiled for one (the WEIGHTED define of viewer.gpu.shader_plan).
ACTIVATION_UNIFORM = 0  # a_k is the same for every vertex: uploaded as a vec4-packed uniform array
ACTIVATION_WEIGHTED = 1  # weighted PSD: a_vk evaluated per vertex from axis weights (viewer.core.corrective)

@dataclasses.dataclass
class WeightedParams:
    """Everything the per-vertex kernel of weighted PSD needs (``viewer.core.wpsd`` solves it,
    ``viewer.core.corrective.weighted_activations`` evaluates it).

    The per-vertex activations are ``[ψ(r_vk; σ_k) for k < N] + polynomial basis``, with
    ``r_vk² = Σ_a M[k, a] W[v, a] (u_a − c_ka)²``: the mask ``M`` keeps each basis function to its driver's axes
    (all ones for a rig of one driver), and each has its driver's σ.
    """

    centers: np.ndarray  # (N, A) float32 example poses in normalised units
    axis_weights: np.ndarray  # (S, A) float32 weight of each axis, per stored row (StaticInputs.slots)
    kernel: str
    sigma: float | np.ndarray  # one σ, or (N,) float32: each basis function's
    polynomial: int  # −1, 0, 1: basis [1] or [1, u_1..u_A] appended after the N kernel values
    masks: np.ndarray | None = None  # (N, A) float32 in {0, 1}; None: every axis counts for every basis function

    def sigmas(self) -> np.ndarray:
        """``(N,) float32``: each basis function's σ."""
        return np.broadcast_to(np.asarray(self.sigma, np.float32), (len(self.centers),)).astype(np.float32)

    def mask(self) -> np.ndarray:
        """``(N, A) float32``: :attr:`masks`, or ones."""
        if self.masks is None:
            return np.ones(np.shape(self.centers), np.float32)
        return np.asarray(self.masks, np.float32)


@dataclasses.dataclass
class StaticInputs:
    """Per-solve data of one deformable mesh (primitives concatenated in file order)."""

    rest_positions: np.ndarray  # (V, 3) float32
    rest_normals: np.ndarray  # (V, 3) float32 (derived when the file has none)
    indices: np.ndarray  # (T, 3) uint32 into the concatenated vertices
    joints: np.ndarray | None  # (V, K) uint16/int, None for an unskinned mesh
    weights: np.ndarray | None  # (V, K) float32
    coefficients: np.ndarray  # (S, C, 3) float32 or float16 rows, C basis functions (C may be 0)
    normal_coefficients: np.ndarray | None  # (S, C, 3) normal deltas blended the same way, or None
    weighted: WeightedParams | None = None
    base_color: np.ndarray | None = None  # (V, 4) float32 per-vertex colour from materials, optional
    slots: np.ndarray | None = None  # (V,) int32 row of each vertex in the coefficients, −1 for none; None: row v
    uv: np.ndarray | None = None  # (V, 2) float32 base-colour texture coordinates (None: nothing textured)
    texture_ids: np.ndarray | None = None  # (V,) int16 into ``textures``, −1 untextured
    textures: list | None = None  # viewer.core.model.Texture: (H, W, 4) uint8 sRGB images and their samplers

    @property
    def vertex_count(self) -> int:
        return int(len(self.rest_positions))

    @property
    def row_count(self) -> int:
        """S, the stored rows (V when dense)."""
        return int(len(self.coefficients))


@dataclasses.dataclass
class FrameInputs:
    """Per-pose data."""

    activations: np.ndarray  # (C,) float32 for ACTIVATION_UNIFORM; for weighted PSD the normalised pose (A,)
    activation_mode: int  # ACTIVATION_UNIFORM or ACTIVATION_WEIGHTED
    bone_texels: np.ndarray | None  # (J * 4, 4) float32, viewer.core.skinning.bone_texture_data; None if unskinned
    model_matrix: np.ndarray  # (4, 4) float32 world matrix for an unskinned mesh (identity when skinned)
