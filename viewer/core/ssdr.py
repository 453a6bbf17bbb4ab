"""Smooth skinning decomposition with rigid bones: a mesh sequence approximated by linear blend skinning.

James & Twigg's *Skinning Mesh Animations* (2005) and its modern form, SSDR (Le & Deng 2012), approximate F frames
of a mesh ``A`` (``(F, V, 3)``, one vertex order) from a rest mesh ``r`` by B rigid proxy bones and sparse convex
weights::

    A'_fv = Σ_j w_vj (R_fj r_v + t_fj),   w_vj ≥ 0,  Σ_j w_vj = 1,  at most K nonzero w_vj per vertex

found by alternating the two convex halves of the problem:

- **Bones, weights fixed.** Each bone's transform in each frame is the weighted absolute orientation (Kabsch) of
  the rest positions onto what the other bones leave of the frame. Everything it needs is a sum over vertices
  that the weights fix: ``Y_j(f) = Σ_v w_vj r̃_v a_fvᵀ`` (one sparse product with the frames, once per weight
  update) and ``Z_jk = Σ_v w_vj w_vk r̃_v r̃_vᵀ`` (``r̃ = [r, 1]``), so a pass over all bones and frames costs
  ``O(B² F)``, independent of the vertex count. Bones that share no vertex (``Z_jk = 0``) are independent, so the
  bones are coloured and each colour is one batched SVD over its bones × all frames (exact block coordinate
  descent; during the rigid initialisation every bone has its own vertices, so one SVD call fits them all).
- **Weights, bones fixed.** Per vertex, a quadratic over its candidate bones: ``wᵀ G_v w − 2 h_vᵀ w`` with
  ``G_v[j, k] = r̃_vᵀ Q_jk r̃_v``, ``Q_jk = Σ_f M_fjᵀ M_fk`` (``M = [R | t]``) and ``h_v = r̃_vᵀ Σ_f M_fjᵀ a_fv`` (one
  dense product of the frames with the bones), again independent of the frame count once formed. It is solved
  on the probability simplex, batched over vertices: accelerated projected gradient over the best
  :data:`CANDIDATES` bones, then the exact optimum over the K largest (every active set of the K, at most 15 for
  K = 4). A Laplacian term ``λ ‖w_v − mean of the neighbours' w‖²`` over the mesh's edges keeps the weights smooth.

The initialisation is rigid clustering grown by splitting (as Dem Bones does): one bone for the whole mesh, then
the clusters with the largest error are split at their worst vertex, with Lloyd iterations (assign each vertex to
the bone that moves it best, refit every bone) after each split, until there are exactly B clusters. A cluster
that empties is reseeded, so B ≤ V always gives B bones; B > V is refused.

All of it runs on the rest mesh normalised to a bounding-box half-diagonal of 1 (the literature's E_RMS units);
the transforms are returned in the caller's units.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
from collections.abc import Callable

import numpy as np
import scipy.sparse

from viewer.core import parallel  # the process's worker threads and BLAS limit, shared
from viewer.errors import PsdError

#: The weight solve first optimises over this many candidate bones per vertex (the best single-bone fits and the
#: bones it already uses), then keeps the K largest.
CANDIDATES = 8
#: Accelerated projected-gradient steps of the candidate stage: enough to rank the candidates (the K kept are then
#: solved exactly for K ≤ :data:`EXACT_INFLUENCES`).
GRADIENT_STEPS = 30
#: The candidate stage runs in the first iterations, then every few (in between, the bones in use and the best
#: single fits are re-solved exactly: the support rarely changes once found).
EXPLORE_FIRST = 3
EXPLORE_EVERY = 3
#: Up to this many influences the final weights are the exact optimum found by trying every active set.
EXACT_INFLUENCES = 4
#: Lloyd iterations (assign, refit) after each split of the initial clustering, and after the last.
LLOYD_ITERATIONS = 4
#: Bone passes after each weight update (each pass is exact per colour; more passes converge the bones).
BONE_PASSES = 5
#: Default Laplacian weight, relative to the per-frame scale of the vertex's least-squares system (the rest mesh
#: normalised to half-diagonal 1): small enough to cost little E_RMS, large enough to fill weights across joints
#: that the sequence never bends.
SMOOTHNESS = 1e-5
#: A proximal ridge ``ε ‖w − w_current‖²`` added to every per-vertex system, ε relative to its largest diagonal entry:
#: makes the systems of vertices whose candidate bones move alike solvable, and leaves a vertex where it is when the
#: data cannot tell (a plain ridge would spread its weight over bones that barely differ there).
RIDGE = 1e-10
#: Weights below this are dropped after the solve (a convex combination's round-off, not an influence).
WEIGHT_FLOOR = 1e-6
#: Convergence: stop when E_RMS improves by less than TOLERANCE (relative) in PATIENCE consecutive iterations, the
#: defaults of Dem Bones' own stopping rule.
TOLERANCE = 1e-3
PATIENCE = 3
#: Vertex chunk of the per-vertex solves: bounds their (chunk, C, C, 4, 4) temporaries to tens of MiB.
VERTEX_CHUNK = 4096
MAX_INFLUENCES = 8


@dataclasses.dataclass(frozen=True)
class SkinningFit:
    """A linear-blend-skinning approximation of a sequence, in the caller's units.

    Attributes
    ----------
    joints : (V, K) int64, the bone of each influence (an unused slot repeats a used bone with weight 0)
    weights : (V, K) float64, non-negative, rows sum to 1, sorted descending
    rotations : (F, B, 3, 3) float64
    translations : (F, B, 3) float64; frame f moves rest vertex r by ``Σ_k w_k (R_fj r + t_fj)``
    history : E_RMS after the initialisation and after each iteration
    """

    joints: np.ndarray
    weights: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    history: tuple[float, ...] = ()

    @property
    def bone_count(self) -> int:
        return self.rotations.shape[1]

    @property
    def frame_count(self) -> int:
        return self.rotations.shape[0]

    def matrices(self) -> np.ndarray:
        """The bones' 4×4 matrices for column vectors, ``(F, B, 4, 4) float64``."""
        return rigid_matrices(self.rotations, self.translations)

    def reconstruct(self, rest: np.ndarray, frames: slice | None = None) -> np.ndarray:
        """The skinned rest mesh in every frame (or ``frames``), ``(F, V, 3) float64``."""
        sel = slice(None) if frames is None else frames
        return blend(rest, self.joints, self.weights, self.rotations[sel], self.translations[sel])


def rigid_matrices(rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """``[[R, t], [0, 1]]`` of ``(..., 3, 3)`` rotations and ``(..., 3)`` translations, ``(..., 4, 4) float64``."""
    r = np.asarray(rotations, np.float64)
    out = np.zeros(r.shape[:-2] + (4, 4))
    out[..., :3, :3] = r
    out[..., :3, 3] = translations
    out[..., 3, 3] = 1.0
    return out


def blend(rest: np.ndarray, joints: np.ndarray, weights: np.ndarray, rotations: np.ndarray,
          translations: np.ndarray) -> np.ndarray:
    """Linear blend skinning of ``rest`` by rigid bones, frame by frame.

    Parameters
    ----------
    rest : (V, 3) float
    joints, weights : (V, K) int and float
    rotations : (F, B, 3, 3) float
    translations : (F, B, 3) float

    Returns
    -------
    (F, V, 3) float64
    """
    rest = np.asarray(rest, np.float64)
    rot = np.asarray(rotations, np.float64)
    w = influence_matrix(joints, weights, rot.shape[1])
    m = np.concatenate([rot, np.asarray(translations, np.float64)[..., None]], axis=-1)  # (F, B, 3, 4)
    f, b = m.shape[:2]
    out = np.empty((f, len(rest), 3))
    step = max(1, (1 << 24) // max(1, 12 * len(rest)))  # frames per chunk: ~128 MiB of blended matrices at most
    for lo in range(0, f, step):
        hi = min(f, lo + step)
        blended = (w @ m[lo:hi].transpose(1, 0, 2, 3).reshape(b, -1)).reshape(len(rest), hi - lo, 3, 4)
        out[lo:hi] = (np.einsum("vfij,vj->fvi", blended[..., :3], rest) + blended[..., 3].transpose(1, 0, 2))
    return out


def influence_matrix(joints: np.ndarray, weights: np.ndarray, bone_count: int) -> scipy.sparse.csr_matrix:
    """The weights as a sparse ``(V, B) float64`` matrix (duplicate joints of a vertex add up)."""
    joints = np.asarray(joints, np.int64)
    v, k = joints.shape
    return scipy.sparse.csr_matrix((np.asarray(weights, np.float64).ravel(), joints.ravel(),
                                    np.arange(0, v * k + 1, k)), shape=(v, bone_count))


# --------------------------------------------------------------------------------------------- error measures
def normalisation(rest: np.ndarray) -> tuple[np.ndarray, float]:
    """The literature's frame: ``(centre, scale)`` with ``scale · (p − centre)`` putting the rest mesh's bounding box
    at the origin with a half-diagonal of 1. A rest mesh of zero size is refused."""
    rest = np.asarray(rest, np.float64)
    lo, hi = rest.min(axis=0), rest.max(axis=0)
    half = 0.5 * float(np.linalg.norm(hi - lo))
    if not half > 0:
        raise PsdError("every vertex of the rest mesh is at the same point: nothing to fit")
    return 0.5 * (lo + hi), 1.0 / half


def e_rms(rest: np.ndarray, frames: np.ndarray, approximation: np.ndarray) -> float:
    """E_RMS of the skinning-decomposition literature (Kavan et al. 2010): with the rest mesh scaled to a
    bounding-box half-diagonal of 1, ``1000 · ‖A − A′‖_F / √(3 · V · F)``.

    Parameters
    ----------
    rest : (V, 3) float, sets the scale
    frames, approximation : (F, V, 3) float
    """
    _, scale = normalisation(rest)
    a = np.asarray(frames, np.float64)
    d = a - np.asarray(approximation, np.float64)
    return float(1000.0 * scale * np.sqrt(np.einsum("fvi,fvi->", d, d) / max(1, d.size)))


@dataclasses.dataclass(frozen=True)
class FitError:
    """How far an approximation is from a sequence.

    ``e_rms`` as :func:`e_rms`; ``max_error`` the largest vertex distance as a fraction of the rest mesh's
    bounding-box diagonal, reached in frame ``worst_frame`` at ``worst_vertex``; ``frame_e_rms`` per frame ``(F,)``.
    """

    e_rms: float
    max_error: float
    worst_frame: int
    worst_vertex: int
    frame_e_rms: tuple[float, ...]

    def as_dict(self) -> dict:
        return {"e_rms": self.e_rms, "max_error": self.max_error, "worst_frame": self.worst_frame,
                "worst_vertex": self.worst_vertex, "frame_e_rms": list(self.frame_e_rms)}


def fit_error(rest: np.ndarray, frames: np.ndarray, approximation: np.ndarray) -> FitError:
    """E_RMS, the maximum vertex error over the bounding-box diagonal, and where it is (:class:`FitError`)."""
    _, scale = normalisation(rest)
    d = vertex_distances(approximation, frames)  # (F, V)
    f, v = d.shape
    worst = int(np.argmax(d)) if d.size else 0
    per_frame = 1000.0 * scale * np.sqrt((d * d).sum(axis=1) / max(1, 3 * v))
    total = 1000.0 * scale * float(np.sqrt((d * d).sum() / max(1, 3 * v * f)))
    return FitError(total, float(d.max(initial=0.0) * scale / 2.0), worst // max(1, v), worst % max(1, v),
                    tuple(float(x) for x in per_frame))


def vertex_distances(deformed: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Per-vertex distance of a deformed mesh to a reference with the same vertex order, in its units: what the
    ``--reference`` heat map shows. ``(..., V, 3)`` each, returns ``(..., V) float64``."""
    d = np.asarray(deformed, np.float64) - np.asarray(reference, np.float64)
    return np.sqrt(np.einsum("...i,...i->...", d, d))


# --------------------------------------------------------------------------------------------- Kabsch
def kabsch_rotations(covariance: np.ndarray) -> np.ndarray:
    """The rotations ``R`` maximising ``tr(R H)`` for each cross-covariance ``H = Σ w (source)(target)ᵀ`` of
    centred points: the proper orthogonal polar factor, one batched SVD. ``(..., 3, 3)`` in, ``(..., 3, 3)`` out."""
    u, _, vt = np.linalg.svd(np.asarray(covariance, np.float64))
    v = np.swapaxes(vt, -1, -2)
    ut = np.swapaxes(u, -1, -2)
    d = np.sign(np.linalg.det(v @ ut))
    d = np.where(d == 0, 1.0, d)
    v = v.copy()
    v[..., :, 2] *= d[..., None]
    return v @ ut


def kabsch(source: np.ndarray, target: np.ndarray, weights: np.ndarray | None = None
           ) -> tuple[np.ndarray, np.ndarray]:
    """The rigid motion taking ``source`` onto ``target`` in the weighted least-squares sense, batched.

    Parameters
    ----------
    source, target : (..., N, 3) float
    weights : (..., N) float ≥ 0, optional (default 1)

    Returns
    -------
    rotation : (..., 3, 3) float64, proper (det +1)
    translation : (..., 3) float64, ``target ≈ source @ Rᵀ + t``
    """
    s = np.asarray(source, np.float64)
    t = np.asarray(target, np.float64)
    w = np.ones(s.shape[:-1]) if weights is None else np.asarray(weights, np.float64)
    total = w.sum(axis=-1, keepdims=True)
    total = np.where(total > 0, total, 1.0)
    cs = (w[..., None] * s).sum(axis=-2) / total
    ct = (w[..., None] * t).sum(axis=-2) / total
    h = np.einsum("...n,...ni,...nj->...ij", w, s - cs[..., None, :], t - ct[..., None, :])
    r = kabsch_rotations(h)
    return r, ct - np.einsum("...ij,...j->...i", r, cs)


# --------------------------------------------------------------------------------------------- the solver
_PAIRS = [(a, c) for a in range(4) for c in range(a, 4)]


class _Problem:
    """The normalised sequence and the products the solver reuses."""

    def __init__(self, rest: np.ndarray, frames: np.ndarray, bone_count: int, influences: int):
        self.centre, self.scale = normalisation(rest)
        self.rest = (np.asarray(rest, np.float64) - self.centre) * self.scale
        self.rt = np.concatenate([self.rest, np.ones((len(self.rest), 1))], axis=1)  # (V, 4)
        f = len(frames)
        self.frame_count, self.vertex_count = f, len(self.rest)
        # (V, 3F): a vertex's trajectory, frame-major, matching the rows of the bones' (3F, 4B) matrix.
        flat = np.empty((self.vertex_count, 3 * f))
        for i in range(f):
            flat[:, 3 * i:3 * i + 3] = (np.asarray(frames[i], np.float64) - self.centre) * self.scale
        self.frames = flat
        self.norms = np.einsum("vi,vi->v", flat, flat)  # Σ_f ‖a_fv‖²
        self.total = float(self.norms.sum())
        self.bones = bone_count
        self.influences = influences

    def e_rms(self, sq_error: float) -> float:
        return float(1000.0 * np.sqrt(max(sq_error, 0.0) / (3 * self.vertex_count * self.frame_count)))

    # --- bones, weights fixed
    def frame_moments(self, w: scipy.sparse.csr_matrix) -> np.ndarray:
        """``Y_j(f) = Σ_v w_vj r̃_v a_fvᵀ``, ``(B, F, 4, 3)``: one sparse product with the frames."""
        coo = w.tocoo()
        rows = (4 * coo.col[:, None] + np.arange(4)).ravel()
        cols = np.repeat(coo.row, 4)
        vals = (coo.data[:, None] * self.rt[coo.row]).ravel()
        wr = scipy.sparse.csr_matrix((vals, (rows, cols)), shape=(4 * self.bones, self.vertex_count))
        y = np.asarray(wr @ self.frames)  # (4B, 3F)
        return y.reshape(self.bones, 4, self.frame_count, 3).transpose(0, 2, 1, 3)

    def rest_moments(self, joints: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """``Z_jk = Σ_v w_vj w_vk r̃_v r̃_vᵀ``, ``(B, B, 4, 4)``: ten sparse products ``Wᵀ diag(r̃_a r̃_b) W``."""
        b = self.bones
        w = influence_matrix(joints, weights, b)
        wt = w.T.tocsr()
        z = np.empty((b, b, 4, 4))
        for a, c in _PAIRS:
            zc = (wt @ w.multiply(self.rt[:, a:a + 1] * self.rt[:, c:c + 1]).tocsr()).toarray()
            z[:, :, a, c] = zc
            z[:, :, c, a] = zc
        return z

    def update_bones(self, m: np.ndarray, y: np.ndarray, z: np.ndarray, colours: list[np.ndarray]) -> np.ndarray:
        """One pass of exact per-bone updates, a colour at a time. ``m`` ``(F, B, 3, 4)`` is updated and returned."""
        mass = z[np.arange(self.bones), np.arange(self.bones), 3, 3]  # Σ_v w_vj²
        for bones in colours:
            bones = bones[mass[bones] > 0]
            if not len(bones):
                continue
            # What the other bones leave: G_j(f) = Y_j(f) − Σ_{k≠j} Z_jk M_fkᵀ, (nc, F, 4, 3).
            g = y[bones] - np.einsum("jkab,fkcb->jfac", z[bones], m)
            g += np.einsum("jab,fjcb->jfac", z[bones, bones], m[:, bones])
            zjj = z[bones, bones]  # (nc, 4, 4)
            centre = zjj[:, :3, 3] / mass[bones, None]  # r̄_j, (nc, 3)
            h = g[:, :, :3, :] - centre[:, None, :, None] * g[:, :, 3:, :]  # D G: Σ w (r − r̄) qᵀ
            r = kabsch_rotations(h)  # (nc, F, 3, 3)
            target = g[:, :, 3, :] / mass[bones, None, None]  # q̄, (nc, F, 3)
            t = target - np.einsum("jfab,jb->jfa", r, centre)
            m[:, bones, :, :3] = r.transpose(1, 0, 2, 3)
            m[:, bones, :, 3:] = t.transpose(1, 0, 2)[..., None]
        return m

    def squared_error(self, m: np.ndarray, y: np.ndarray, z: np.ndarray) -> float:
        """``Σ_f Σ_v ‖a − Σ_j w_vj M_fj r̃_v‖²`` from the moments (no reconstruction)."""
        linear = np.einsum("fjca,jfac->", m, y)
        quad = np.einsum("fjca,jkab,fkcb->", m, z, m)
        return self.total - 2.0 * linear + quad

    # --- weights, bones fixed
    def vertex_terms(self, m: np.ndarray, lo: int, hi: int) -> np.ndarray:
        """``h_vj = r̃_vᵀ Σ_f M_fjᵀ a_fv`` for vertices lo..hi and every bone of ``m`` ``(F, B, 3, 4)``: ``(hi − lo, B)``."""
        b = m.shape[1]
        flat = m.transpose(0, 2, 1, 3).reshape(3 * self.frame_count, 4 * b)  # (3F, 4B)
        return np.einsum("vja,va->vj", (self.frames[lo:hi] @ flat).reshape(hi - lo, b, 4), self.rt[lo:hi])

    def gram(self, m: np.ndarray) -> np.ndarray:
        """``Q_jk = Σ_f M_fjᵀ M_fk``, ``(B, B, 4, 4)``."""
        b = m.shape[1]
        flat = m.transpose(0, 2, 1, 3).reshape(3 * self.frame_count, 4 * b)
        return (flat.T @ flat).reshape(b, 4, b, 4).transpose(0, 2, 1, 3)

    def single_bone_costs(self, q: np.ndarray, h: np.ndarray, lo: int, hi: int) -> np.ndarray:
        """``Σ_f ‖M_fj r̃_v − a_fv‖²`` minus ``‖a_v‖²`` for every vertex and bone, ``(hi − lo, B)``."""
        b = len(q)
        diag = q[np.arange(b), np.arange(b)]  # (B, 4, 4)
        return self.products(lo, hi) @ _pair_matrix(diag) - 2.0 * h

    def products(self, lo: int, hi: int) -> np.ndarray:
        """The ten distinct products ``r̃_a r̃_b`` (off-diagonal ones doubled) of vertices lo..hi, ``(n, 10)``."""
        rt = self.rt[lo:hi]
        return np.stack([rt[:, a] * rt[:, c] * (1.0 if a == c else 2.0) for a, c in _PAIRS], axis=1)


def _pair_matrix(q: np.ndarray) -> np.ndarray:
    """``(..., 4, 4)`` symmetric-in-use matrices as ``(10, ...)`` rows matching :meth:`_Problem.products`:
    ``r̃ᵀ Q r̃ = products @ _pair_matrix(Q)``."""
    sym = 0.5 * (q + np.swapaxes(q, -1, -2))
    return np.stack([sym[..., a, c] for a, c in _PAIRS], axis=0)


def _colour(z: np.ndarray) -> list[np.ndarray]:
    """Groups of bones that share no vertex (greedy colouring of the bones' overlap graph, busiest first)."""
    b = len(z)
    overlap = z[:, :, 3, 3] > 0
    np.fill_diagonal(overlap, False)
    colour = -np.ones(b, np.int64)
    for j in np.argsort(-overlap.sum(axis=1), kind="stable"):
        used = set(colour[overlap[j]].tolist())
        colour[j] = next(c for c in itertools.count() if c not in used)
    return [np.flatnonzero(colour == c) for c in range(int(colour.max()) + 1)]


def _project_simplex(x: np.ndarray) -> np.ndarray:
    """Euclidean projection of each row onto the probability simplex (sort-based), ``(N, C)``."""
    c = x.shape[1]
    s = -np.sort(-x, axis=1)
    cum = np.cumsum(s, axis=1) - 1.0
    idx = np.arange(1, c + 1)
    cond = s - cum / idx > 0
    rho = c - 1 - np.argmax(cond[:, ::-1], axis=1)
    theta = cum[np.arange(len(x)), rho] / (rho + 1)
    return np.maximum(x - theta[:, None], 0.0)


def _simplex_gradient(g: np.ndarray, h: np.ndarray, w0: np.ndarray, steps: int) -> np.ndarray:
    """Accelerated projected gradient (FISTA) for ``min wᵀGw − 2hᵀw`` on the simplex, per row."""
    lip = 2.0 * np.abs(g).sum(axis=2).max(axis=1)  # ≥ 2 λ_max(G) (Gershgorin)
    step = 1.0 / np.where(lip > 0, lip, 1.0)
    w = _project_simplex(w0)
    y, t = w, 1.0
    for _ in range(steps):
        grad = 2.0 * (np.matmul(g, y[..., None])[..., 0] - h)
        w_next = _project_simplex(y - step[:, None] * grad)
        t_next = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * t * t))
        y = w_next + ((t - 1.0) / t_next) * (w_next - w)
        w, t = w_next, t_next
    return w


def _support_solve(g: np.ndarray, h: np.ndarray, support: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The equality-constrained minimiser on each row's ``support`` (a boolean mask, others held at 0), and whether it
    is the optimum on the whole simplex (primal and dual feasible: the KKT conditions of a convex problem)."""
    n, c = h.shape
    kkt = np.zeros((n, c + 1, c + 1))
    both = support[:, :, None] & support[:, None, :]
    kkt[:, :c, :c] = np.where(both, g, 0.0)
    idx = np.arange(c)
    kkt[:, idx, idx] = np.where(support, kkt[:, idx, idx], 1.0)
    kkt[:, :c, c] = np.where(support, -1.0, 0.0)
    kkt[:, c, :c] = support
    rhs = np.concatenate([np.where(support, h, 0.0), np.ones((n, 1))], axis=1)
    with np.errstate(all="ignore"):
        try:
            sol = np.linalg.solve(kkt, rhs[..., None])[..., 0]
        except np.linalg.LinAlgError:
            return np.zeros((n, c)), np.zeros(n, bool)
    w, mu = sol[:, :c], sol[:, c]
    gradient = np.einsum("vij,vj->vi", g, w) - h  # (Gw − h)_i; equal to μ on the support
    scale = np.abs(h).max(axis=1) + np.abs(g).max(axis=(1, 2)) + 1e-300
    optimal = (np.isfinite(sol).all(axis=1) & (np.where(support, w, 0.0) >= -1e-12).all(axis=1)
               & (np.where(support, 0.0, gradient - mu[:, None]) >= -1e-9 * scale[:, None]).all(axis=1))
    return np.where(support, np.clip(w, 0.0, None), 0.0), optimal


def _simplex_exact(g: np.ndarray, h: np.ndarray, w0: np.ndarray | None = None) -> np.ndarray:
    """The exact minimiser of ``wᵀGw − 2hᵀw`` on the simplex for small C: the best feasible solution among every
    active set (the optimum is the equality-constrained solution on its own support), ``(N, C)``.

    Rows whose current support (``w0 > 0``) is still optimal are settled by one solve on it (most rows, once the
    weights have settled); the others try every active set, those of one size in one batched KKT solve."""
    n, c = h.shape
    if w0 is not None:
        w, optimal = _support_solve(g, h, w0 > 0)
        if optimal.all():
            return w / w.sum(axis=1, keepdims=True)
        rest = ~optimal
        w[rest] = _simplex_exact(g[rest], h[rest])
        return w / w.sum(axis=1, keepdims=True)
    best = np.full(n, np.inf)
    out = np.zeros((n, c))
    out[:, 0] = 1.0
    for size in range(1, c + 1):
        subsets = np.array(list(itertools.combinations(range(c), size)))  # (S, size)
        count = len(subsets)
        if size == 1:
            w = np.ones((n, count, 1))
        else:
            gs = g[:, subsets[:, :, None], subsets[:, None, :]]  # (n, S, size, size)
            kkt = np.zeros((n, count, size + 1, size + 1))
            kkt[..., :size, :size] = gs
            kkt[..., :size, size] = 0.5
            kkt[..., size, :size] = 1.0
            rhs = np.concatenate([h[:, subsets], np.ones((n, count, 1))], axis=2)
            with np.errstate(all="ignore"):
                try:
                    w = np.linalg.solve(kkt, rhs[..., None])[..., :size, 0]
                except np.linalg.LinAlgError:  # a singular system: solve one by one, dropping the singular ones
                    w = np.full((n, count, size), np.nan)
                    for i in range(n):
                        for j in range(count):
                            try:
                                w[i, j] = np.linalg.solve(kkt[i, j], rhs[i, j])[:size]
                            except np.linalg.LinAlgError:
                                pass
        ok = np.isfinite(w).all(axis=2) & (w >= -1e-12).all(axis=2)  # (n, S)
        w = np.where(ok[..., None], np.clip(w, 0.0, None), 0.0)
        total = w.sum(axis=2, keepdims=True)
        w = w / np.where(total > 0, total, 1.0)
        full = np.zeros((n, count, c))
        np.put_along_axis(full, np.broadcast_to(subsets, (n, count, size)), w, axis=2)
        cost = np.einsum("vsi,vij,vsj->vs", full, g, full) - 2.0 * np.einsum("vi,vsi->vs", h, full)
        cost = np.where(ok, cost, np.inf)
        pick = np.argmin(cost, axis=1)
        low = cost[np.arange(n), pick]
        better = low < best
        best[better] = low[better]
        out[better] = full[np.arange(n), pick][better]
    return out


def _update_weights(p: _Problem, m: np.ndarray, joints: np.ndarray, weights: np.ndarray,
                    neighbours: scipy.sparse.csr_matrix | None, smoothness: float, *, explore: bool
                    ) -> tuple[np.ndarray, np.ndarray]:
    """New weights: over :data:`CANDIDATES` bones when ``explore``, else over the bones in use and the best single
    fits up to K (the exact solve only). Vertex chunks run on the worker threads."""
    b, k = p.bones, p.influences
    q = p.gram(m)
    q10 = _pair_matrix(q).reshape(10, b * b)
    c = min(b, max(CANDIDATES, k)) if explore else k
    lam = smoothness * p.frame_count
    mean = None
    if neighbours is not None and lam > 0:
        mean = np.asarray(neighbours @ influence_matrix(joints, weights, b).toarray())  # (V, B)
    new_j = np.empty_like(joints)
    new_w = np.empty_like(weights)

    def chunk(lo: int, hi: int) -> None:
        n = hi - lo
        h = p.vertex_terms(m, lo, hi)
        products = p.products(lo, hi)
        cost = products @ q10[:, ::b + 1] - 2.0 * h  # single-bone costs (the diagonal of G_v)
        rows = np.arange(n)
        current = joints[lo:hi]
        for i in range(k):  # slot by slot: an unused slot repeats a used bone, which must stay a candidate
            cost[rows, current[:, i]] = np.where(weights[lo:hi, i] > 0, -np.inf, cost[rows, current[:, i]])
        cand = np.argpartition(cost, c - 1, axis=1)[:, :c] if c < b else np.tile(np.arange(b), (n, 1))
        pairs = (cand[:, :, None] * b + cand[:, None, :]).reshape(n, c * c)
        gc = np.einsum("vp,pvk->vk", products, q10[:, pairs]).reshape(n, c, c)
        hc = np.take_along_axis(h, cand, axis=1)
        w0 = np.zeros((n, c))  # the current weights on the candidates: the warm start, and where the ridge pulls
        for i in range(k):
            w0 += (cand == current[:, i:i + 1]) * weights[lo:hi, i:i + 1]
        ridge = RIDGE * np.einsum("vii->vi", gc).max(axis=1)
        if mean is not None:
            gc = gc + lam * np.eye(c)
            hc = hc + lam * np.take_along_axis(mean[lo:hi], cand, axis=1)
        gc = gc + ridge[:, None, None] * np.eye(c)
        hc = hc + ridge[:, None] * w0
        if c > k:
            w = _simplex_gradient(gc, hc, w0, GRADIENT_STEPS)
            keep = np.argsort(-w, axis=1, kind="stable")[:, :k]
            cand = np.take_along_axis(cand, keep, axis=1)
            gc = gc[rows[:, None, None], keep[:, :, None], keep[:, None, :]]
            hc = np.take_along_axis(hc, keep, axis=1)
            w0 = np.take_along_axis(w, keep, axis=1)
        w = _simplex_exact(gc, hc, w0) if k <= EXACT_INFLUENCES else _simplex_gradient(gc, hc, w0, 4 * GRADIENT_STEPS)
        w[w < WEIGHT_FLOOR] = 0.0
        w /= w.sum(axis=1, keepdims=True)
        order = np.argsort(-w, axis=1, kind="stable")
        w = np.take_along_axis(w, order, axis=1)
        cand = np.take_along_axis(cand, order, axis=1)
        new_j[lo:hi] = np.where(w > 0, cand, cand[:, :1])
        new_w[lo:hi] = w

    _parallel(chunk, p.vertex_count)
    return new_j, new_w


def _parallel(work: Callable[[int, int], None], count: int) -> None:
    """``work(lo, hi)`` over vertex ranges covering ``0..count``, on the worker threads (numpy releases the GIL in
    its array loops and LAPACK calls), with BLAS held to one thread meanwhile so the two do not oversubscribe."""
    workers = _WORKERS
    size = min(VERTEX_CHUNK, max(PARALLEL_MIN_VERTICES, -(-count // workers)))
    ranges = [(lo, min(count, lo + size)) for lo in range(0, count, size)]
    if workers == 1 or len(ranges) == 1:
        for lo, hi in ranges:
            work(lo, hi)
        return
    with parallel.one_blas_thread():
        for future in [parallel.pool().submit(work, lo, hi) for lo, hi in ranges]:
            future.result()


_WORKERS = max(1, min(4, os.cpu_count() or 1))  # the size of the CPU deform's pool, which the fit shares
#: Below this many vertices per range the threads' overhead outweighs them.
PARALLEL_MIN_VERTICES = 1024


def _rigid_costs(p: _Problem, m: np.ndarray) -> np.ndarray:
    """``Σ_f ‖M_fj r̃_v − a_fv‖²`` for every vertex and bone ``(V, B)``."""
    q = p.gram(m)
    out = np.empty((p.vertex_count, m.shape[1]))
    for lo in range(0, p.vertex_count, VERTEX_CHUNK):
        hi = min(p.vertex_count, lo + VERTEX_CHUNK)
        out[lo:hi] = p.single_bone_costs(q, p.vertex_terms(m, lo, hi), lo, hi) + p.norms[lo:hi, None]
    return np.maximum(out, 0.0)


def _fit_clusters(p: _Problem, labels: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Every cluster's rigid motion (one batched SVD over all bones × frames)."""
    one = np.ones((p.vertex_count, 1))
    joints = labels[:, None]
    z = p.rest_moments(joints, one)
    y = p.frame_moments(influence_matrix(joints, one, p.bones))
    return p.update_bones(m, y, z, [np.arange(p.bones)])


def _initial_clusters(p: _Problem, rng: np.random.Generator, progress) -> tuple[np.ndarray, np.ndarray]:
    """Rigid clustering into exactly ``p.bones`` clusters by splitting and Lloyd iterations: labels and bones."""
    v, b = p.vertex_count, p.bones
    labels = np.zeros(v, np.int64)
    m = np.zeros((p.frame_count, b, 3, 4))
    m[:, :, :, :3] = np.eye(3)
    count = 1
    m = _fit_clusters(p, labels, m)
    while True:
        for _ in range(LLOYD_ITERATIONS):
            cost = _rigid_costs(p, m[:, :count])
            labels = np.argmin(cost, axis=1)
            labels = _fill_empty(p, labels, cost, count, rng)
            m = _fit_clusters(p, labels, m)
        if progress is not None:
            progress("initialise", count, b, None)
        if count == b:
            return labels, m
        cost = _rigid_costs(p, m[:, :count])
        error = cost[np.arange(v), labels]
        sizes = np.bincount(labels, minlength=count)
        totals = np.bincount(labels, weights=error, minlength=count)
        totals[sizes < 2] = -1.0
        splits = [c for c in np.argsort(-totals, kind="stable")[:min(count, b - count)] if totals[c] >= 0]
        for c in splits:
            labels = _split(p, labels, c, count, error, rng)
            count += 1
        m = _fit_clusters(p, labels, m)


def _split(p: _Problem, labels: np.ndarray, cluster: int, new: int, error: np.ndarray,
           rng: np.random.Generator) -> np.ndarray:
    """Cluster ``cluster`` in two: the members nearer (in the rest pose) its worst-fitted vertex than the member
    farthest from it go to bone ``new``. The seed's choice among near-worst vertices is the random part."""
    members = np.flatnonzero(labels == cluster)
    jitter = 1.0 + 0.05 * rng.random(len(members))
    seed = members[np.argmax(error[members] * jitter)]
    d_seed = np.linalg.norm(p.rest[members] - p.rest[seed], axis=1)
    far = members[np.argmax(d_seed)]
    d_far = np.linalg.norm(p.rest[members] - p.rest[far], axis=1)
    moved = members[d_seed < d_far]
    if not len(moved):
        moved = np.array([seed])
    out = labels.copy()
    out[moved] = new
    return out


def _fill_empty(p: _Problem, labels: np.ndarray, cost: np.ndarray, count: int,
                rng: np.random.Generator) -> np.ndarray:
    """Give every empty cluster below ``count`` a part of the worst-fitted cluster, so none is ever lost."""
    for _ in range(count):
        sizes = np.bincount(labels, minlength=count)
        empty = np.flatnonzero(sizes[:count] == 0)
        if not len(empty):
            return labels
        error = cost[np.arange(len(labels)), labels]
        totals = np.bincount(labels, weights=error, minlength=count)
        totals[sizes < 2] = -1.0
        labels = _split(p, labels, int(np.argmax(totals)), int(empty[0]), error, rng)
    return labels


def mesh_neighbours(triangles: np.ndarray, vertex_count: int) -> scipy.sparse.csr_matrix:
    """The mean over each vertex's edge neighbours as a sparse ``(V, V)`` operator (rows of isolated vertices are 0).

    Parameters
    ----------
    triangles : (T, 3) int
    """
    tri = np.asarray(triangles, np.int64).reshape(-1, 3)
    i = np.concatenate([tri[:, 0], tri[:, 1], tri[:, 2], tri[:, 1], tri[:, 2], tri[:, 0]])
    j = np.concatenate([tri[:, 1], tri[:, 2], tri[:, 0], tri[:, 0], tri[:, 1], tri[:, 2]])
    a = scipy.sparse.csr_matrix((np.ones(len(i)), (i, j)), shape=(vertex_count, vertex_count))
    a.data[:] = 1.0  # duplicate edges counted once
    deg = np.asarray(a.sum(axis=1)).ravel()
    inv = np.where(deg > 0, 1.0 / np.where(deg > 0, deg, 1.0), 0.0)
    return scipy.sparse.diags(inv) @ a


ProgressFn = Callable[[str, int, int, float | None], None]


def fit_skinning(rest: np.ndarray, frames: np.ndarray, bone_count: int, *, influences: int = 4,
                 iterations: int = 30, triangles: np.ndarray | None = None, smoothness: float = SMOOTHNESS,
                 tolerance: float = TOLERANCE, seed: int = 0, progress: ProgressFn | None = None) -> SkinningFit:
    """Fit B rigid bones and sparse convex weights to a mesh sequence (see the module docstring).

    Parameters
    ----------
    rest : (V, 3) float
    frames : (F, V, 3) float (any array-like of frames; read frame by frame)
    bone_count : B, 1 ≤ B ≤ V
    influences : K, at most this many bones per vertex (1..:data:`MAX_INFLUENCES`)
    iterations : at most this many alternations of the weight and bone updates after the initialisation
    triangles : (T, 3) int, optional; the Laplacian smoothness term uses its edges
    smoothness : the Laplacian weight (:data:`SMOOTHNESS`); 0 turns it off
    tolerance : stop once E_RMS has improved by less than this fraction in each of :data:`PATIENCE` consecutive
        iterations; 0 runs every iteration
    seed : the initialisation's random choices; the same seed gives the same fit
    progress : called as ``progress(stage, done, total, e_rms)``

    Returns
    -------
    SkinningFit
        Exactly ``bone_count`` bones, each with at least one vertex of its own after the initialisation.
    """
    v = len(rest)
    if not 1 <= bone_count <= v:
        raise PsdError(f"{bone_count} bones for {v} vertices: expected 1 to {v} (each bone needs a vertex)")
    if not 1 <= influences <= MAX_INFLUENCES:
        raise PsdError(f"{influences} influences per vertex: expected 1 to {MAX_INFLUENCES}")
    if iterations < 0:
        raise PsdError(f"{iterations} iterations: expected 0 or more")
    k = min(influences, bone_count)
    p = _Problem(rest, frames, bone_count, k)
    rng = np.random.default_rng(seed)
    labels, m = _initial_clusters(p, rng, progress)
    joints = np.repeat(labels[:, None], k, axis=1)
    weights = np.zeros((v, k))
    weights[:, 0] = 1.0
    neighbours = mesh_neighbours(triangles, v) if triangles is not None and len(triangles) else None
    z = p.rest_moments(joints, weights)
    y = p.frame_moments(influence_matrix(joints, weights, bone_count))
    history = [p.e_rms(p.squared_error(m, y, z))]
    if progress is not None:
        progress("fit", 0, iterations, history[-1])
    for it in range(iterations):
        if k > 1:
            explore = it < EXPLORE_FIRST or it % EXPLORE_EVERY == 0 or it == iterations - 1
            joints, weights = _update_weights(p, m, joints, weights, neighbours, smoothness, explore=explore)
            z = p.rest_moments(joints, weights)
            y = p.frame_moments(influence_matrix(joints, weights, bone_count))
        colours = _colour(z)
        for _ in range(BONE_PASSES):
            m = p.update_bones(m, y, z, colours)
        history.append(p.e_rms(p.squared_error(m, y, z)))
        if progress is not None:
            progress("fit", it + 1, iterations, history[-1])
        recent = np.array(history[-PATIENCE - 1:])
        if tolerance > 0 and len(recent) > PATIENCE and np.all(recent[:-1] - recent[1:] < tolerance * recent[:-1]):
            break
    rot = m[..., :3].copy()
    trans = m[..., 3] / p.scale + p.centre - np.einsum("fjab,b->fja", rot, p.centre)
    return SkinningFit(joints, weights, rot, trans, tuple(history))


def fit_bones(rest: np.ndarray, frames: np.ndarray, joints: np.ndarray, weights: np.ndarray, bone_count: int, *,
              passes: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """The bones' rigid transforms that best skin ``rest`` onto each frame with the weights fixed: how frames the
    fit never saw (held-out poses) are posed through the fitted rig.

    Starts from each bone's weighted Kabsch fit, then ``passes`` exact block updates.

    Parameters
    ----------
    rest : (V, 3) float
    frames : (F, V, 3) float
    joints, weights : (V, K) the fixed weights
    bone_count : B

    Returns
    -------
    rotations : (F, B, 3, 3) float64
    translations : (F, B, 3) float64
    """
    p = _Problem(rest, frames, bone_count, joints.shape[1])
    w = influence_matrix(joints, weights, bone_count)
    z = p.rest_moments(joints, weights)
    y = p.frame_moments(w)
    m = np.zeros((p.frame_count, bone_count, 3, 4))
    m[..., :3] = np.eye(3)
    # Each bone alone first: its Kabsch fit weighted by w_vj (moments of √w, cross terms dropped), then the coupled
    # updates.
    diagonal = np.arange(bone_count)
    alone = np.zeros_like(z)
    alone[diagonal, diagonal] = p.rest_moments(joints, np.sqrt(weights))[diagonal, diagonal]
    m = p.update_bones(m, y, alone, [np.arange(bone_count)])
    colours = _colour(z)
    for _ in range(passes):
        m = p.update_bones(m, y, z, colours)
    rot = m[..., :3].copy()
    return rot, m[..., 3] / p.scale + p.centre - np.einsum("fjab,b->fja", rot, p.centre)
