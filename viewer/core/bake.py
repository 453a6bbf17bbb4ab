"""Baking pose-space deformation into keyed clips that any morph-target player can play (``psd export``).

In the Lagrange form a PSD frame is a morph-target frame: the corrective is ``Σ_k ℓ_k(pose) D_k`` and the cardinal
weights ``ℓ_k`` are the morph weights of the examples' targets (``Rig.frame_inputs(...).activations``: every
driver's weights on its examples' targets, and the file's own blend shapes at their weights). So a bake samples
those activations over a clip, and a player that interpolates them linearly between keys shows PSD up to the error
of that interpolation. This module chooses the keys:

- the clip's own key times (the union of its channels' keys; :func:`animation_key_times`), and
- keys inserted wherever the player's interpolation would leave true PSD (``Rig.deform``) by more than the
  tolerance, measured on the deformed vertices (:func:`refine_keys`: chosen from a dense grid of true frames by
  splitting each interval at its worst probe, then every grid point and every midpoint between grid points
  checked).

What the player interpolates is the format's business: glTF keeps the file's animation channels as they are and
interpolates only the baked weights; UsdSkel resamples every joint too. So :func:`refine_keys` takes the state to
interpolate and the player as functions, and this module gives glTF's (:func:`bake_weights`).

A rig without animations has nothing to key by; :func:`sweep` makes the clip a user exporting it most likely wants
to see: each axis in turn from its default to its minimum, to its maximum and back, joint axes turning their joints.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np

from viewer.core.geometry import bbox_diagonal
from viewer.core.model import Scene
from viewer.core.skinning import bone_matrix
from viewer.errors import PsdError

#: The default tolerance of a bake, as a fraction of the bounding-box diagonal of the mesh at rest: 0.1 mm on a
#: 1 m character, far below a pixel at any framing that shows the whole mesh.
DEFAULT_TOLERANCE = 1e-4
#: The dense grid the keys are chosen from has at least this many points per second (finer than any display rate).
GRID_RATE = 60.0
#: ... and at least this many intervals between two of the clip's own keys (however close those are).
GRID_MIN_SPLIT = 4
#: After the keys fit every grid point, the midpoints between grid points are checked too; where one fails, the grid
#: is refined there and the keys chosen again, at most this many times (a STEP channel's jump never fits: its
#: error stays, reported).
REFINE_ROUNDS = 6
#: How many grid points of an interval are probed to choose where to split it (all of them are checked after).
PROBES = 3
#: Key times closer than this (seconds) are one key: float32 seconds resolve about 1e-7 s over a minute's clip.
KEY_MERGE = 1e-6
#: The generated sweep of an unanimated rig: seconds per full axis range.
SWEEP_SECONDS_PER_RANGE = 1.0
#: The largest turn of a joint between two keys of the sweep, degrees: a player slerps between keys along the
#: shorter arc, which is the sweep's own only below 180 degrees.
SWEEP_MAX_STEP_DEG = 90.0
#: The true frames a bake keeps to compare against (bytes of deformed vertices, where it keeps those): every time is
#: compared several times while its interval is split.
FRAME_CACHE_BYTES = 256e6
#: ... and how many frames of weights and bone matrices (small) it keeps.
FRAME_CACHE_ENTRIES = 20000
#: The name of the generated sweep clip.
SWEEP_NAME = "psd_sweep"


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A generated clip: axis values at key times, linear in between.

    times : (K,) float64, seconds, increasing
    values : (K, A) float64, every axis's value at each key, in ``axis_names`` order (degrees for joint axes)
    axis_names : A str
    """

    times: np.ndarray
    values: np.ndarray
    axis_names: tuple[str, ...]

    def pose(self, t: float) -> dict[str, float]:
        """The axis values at time ``t`` (seconds; clamped to the clip)."""
        return {name: float(np.interp(t, self.times, self.values[:, a])) for a, name in enumerate(self.axis_names)}


@dataclasses.dataclass(frozen=True)
class Clip:
    """A clip to bake: one of the file's animations (``animation`` its index) or a generated :class:`Sweep`.

    key_times : (K,) float64, the clip's own key times (K >= 1)
    """

    name: str
    key_times: np.ndarray
    animation: int | None = None
    sweep: Sweep | None = None

    def request(self, t: float) -> dict:
        """``Rig.deform`` / ``Rig.frame_inputs`` keywords for the frame at ``t`` seconds."""
        if self.sweep is not None:
            return {"pose": self.sweep.pose(t)}
        return {"animation": self.animation, "time": float(t)}

    @property
    def duration(self) -> float:
        return float(self.key_times[-1] - self.key_times[0])


@dataclasses.dataclass
class Refined:
    """Keys chosen by :func:`refine_keys`.

    times : (K,) float64 key times; states : (K, M) float64 the state at each key
    source_keys : how many of the keys are the clip's own (the rest were inserted)
    max_error : the largest vertex error found between the keys (scene units), at ``worst_time``
    checked : how many times between the keys were checked
    floor : the largest error at the clip's own keys (scene units): what the format's storage precision leaves
        where nothing is interpolated (float32 keys, half-precision scales); keys are inserted where interpolation
        adds more than the tolerance to it
    """

    times: np.ndarray
    states: np.ndarray
    source_keys: int
    max_error: float
    worst_time: float
    checked: int
    floor: float = 0.0

    @property
    def inserted(self) -> int:
        return len(self.times) - self.source_keys


@dataclasses.dataclass
class WeightBake:
    """A clip's morph weights baked for a player that keeps the file's own animation channels (glTF).

    times : (K,) float64; weights : (K, T) float64, every morph target's weight at each key
    nodes : node index → ``(K, 4)`` rotations (xyzw) at the keys, for joints the clip turns that no channel of the
        file's animation drives (the sweep's joint axes) and for helper joints
    translations : node index → ``(K, 3)`` translations at the keys, for helper joints
    """

    clip: Clip
    times: np.ndarray
    weights: np.ndarray
    nodes: dict[int, np.ndarray]
    refined: Refined
    tolerance: float  # scene units
    diagonal: float  # the bounding-box diagonal the tolerance is relative to
    translations: dict[int, np.ndarray] = dataclasses.field(default_factory=dict)

    def summary(self) -> str:
        """One line for the user: keys, inserted keys, the error measured and where."""
        r = self.refined
        rel = r.max_error / self.diagonal if self.diagonal > 0 else 0.0
        d = self.diagonal if self.diagonal > 0 else 1.0
        text = (f"clip {self.clip.name!r}: {len(self.times)} keys ({r.source_keys} of the clip, {r.inserted} "
                f"inserted), largest error {rel:.2g} of the bounding-box diagonal ({r.max_error:.3g} scene units, "
                f"tolerance {self.tolerance / d:.2g}) over {r.checked} times between the keys")
        if r.floor > 1e-3 * self.tolerance:
            text += f" ({r.floor / d:.2g} of it at the keys themselves: the stored precision)"
        return text


# ------------------------------------------------------------------------------------------------------ clips
def animation_key_times(scene: Scene, index: int) -> np.ndarray:
    """The union of the key times of every channel of animation ``index``, ``(K,) float64`` increasing (keys
    closer than :data:`KEY_MERGE` merged); ``[0]`` for an animation without keys."""
    channels = scene.animations[index].channels
    times = np.concatenate([np.asarray(c.times, np.float64) for c in channels] or [np.zeros(0)])
    return merge_times(times) if len(times) else np.zeros(1)


def merge_times(times) -> np.ndarray:
    """Sorted times with those closer than :data:`KEY_MERGE` to the previous kept one dropped."""
    t = np.sort(np.asarray(times, np.float64).ravel())
    keep = [0] if len(t) else []
    for i in range(1, len(t)):
        if t[i] - t[keep[-1]] > KEY_MERGE:
            keep.append(i)
    return t[keep]


def sweep(pose_space) -> Sweep:
    """The clip of an unanimated rig: each axis in turn from its default to its minimum, to its maximum and back to
    its default, :data:`SWEEP_SECONDS_PER_RANGE` seconds per full range, the other axes at their defaults; a key
    wherever the motion turns and at most :data:`SWEEP_MAX_STEP_DEG` apart on joint axes.

    Parameters
    ----------
    pose_space : viewer.core.posespace.PoseSpace with at least one axis
    """
    axes = list(pose_space.axes)
    if not axes:
        raise PsdError("the pose space has no axes, so there is nothing to sweep", field=("axes",))
    default = np.array([a.default for a in axes], np.float64)
    times, values = [0.0], [default.copy()]
    for i, a in enumerate(axes):
        for goal in (a.min, a.max, a.default):
            start = values[-1][i]
            travel = abs(goal - start)
            if travel == 0:
                continue
            steps = max(1, math.ceil(travel / SWEEP_MAX_STEP_DEG)) if a.joint is not None else 1
            for s in range(1, steps + 1):
                v = values[-1].copy()
                v[i] = start + (goal - start) * s / steps
                values.append(v)
                times.append(times[-1] + SWEEP_SECONDS_PER_RANGE * travel / a.span / steps)
    return Sweep(np.array(times), np.array(values), tuple(a.name for a in axes))


def sweep_clip(pose_space, name: str = SWEEP_NAME) -> Clip:
    """:func:`sweep` as a :class:`Clip`."""
    s = sweep(pose_space)
    return Clip(name, s.times, sweep=s)


def animation_clip(scene: Scene, index: int) -> Clip:
    """Animation ``index`` of the file as a :class:`Clip`."""
    return Clip(scene.animations[index].name or f"animation_{index}", animation_key_times(scene, index),
                animation=index)


# ------------------------------------------------------------------------------------------------------ keys
def dense_grid(key_times: np.ndarray, *, rate: float = GRID_RATE, min_split: int = GRID_MIN_SPLIT) -> np.ndarray:
    """The times keys are chosen from: every key time, and each interval between two split into
    ``max(min_split, ceil(rate · length))`` equal parts. ``(G,) float64``."""
    keys = np.asarray(key_times, np.float64)
    parts = [keys[:1]]
    for a, b in zip(keys[:-1], keys[1:]):
        n = max(min_split, int(math.ceil(rate * (b - a))))
        parts.append(np.linspace(a, b, n + 1)[1:])
    return np.concatenate(parts)


def lerp_states(s0: np.ndarray, s1: np.ndarray, alpha: float) -> np.ndarray:
    """Linear interpolation of two states (morph weights, translations): what a LINEAR sampler does."""
    return (1.0 - alpha) * s0 + alpha * s1


def refine_keys(key_times: np.ndarray, *, state: Callable[[float], np.ndarray],
                error: Callable[[np.ndarray, float], float], tolerance: float,
                interpolate: Callable[[np.ndarray, np.ndarray, float], np.ndarray] = lerp_states,
                rate: float = GRID_RATE, key_error: Callable[[np.ndarray, float], float] | None = None) -> Refined:
    """Keys at ``key_times`` plus those needed for the player's interpolation to stay within ``tolerance``.

    Parameters
    ----------
    key_times : (K,) float64, the clip's own keys (always kept)
    state : ``t -> (M,) float64``, what the player interpolates, sampled from true PSD at ``t``
    error : ``(interpolated state, t) -> float``, the largest vertex distance (scene units) between what the player
        shows with that state at ``t`` and true PSD at ``t``
    tolerance : scene units
    interpolate : ``(s0, s1, alpha) -> s``, the player's interpolation (:func:`lerp_states`; a format that slerps
        rotations passes its own)
    key_error : like ``error``, for the floor at the clip's own keys (default ``error``): a format whose ``error``
        leaves out what its storage precision costs (an estimate between keys) measures it fully here

    Returns
    -------
    Refined
        The largest error over every grid point and every midpoint between grid points of the final keys; above
        ``tolerance`` plus the floor (the error at the clip's own keys, where nothing is interpolated) only where
        refining :data:`REFINE_ROUNDS` times did not help (a discontinuity).
    """
    keys = merge_times(key_times)
    grid = dense_grid(keys, rate=rate)
    is_key = np.isin(grid, keys)
    states = [state(float(t)) for t in grid]
    worst = (0.0, float(keys[0]))
    checked = 0
    floor = max((key_error or error)(states[i], float(grid[i])) for i in np.flatnonzero(is_key))
    tolerance = tolerance + floor

    def interval_errors(i0: int, i1: int, times) -> np.ndarray:
        out = np.empty(len(times))
        for j, t in enumerate(times):
            alpha = (t - grid[i0]) / (grid[i1] - grid[i0])
            out[j] = error(interpolate(states[i0], states[i1], alpha), float(t))
        return out

    verified: dict[tuple[float, float], tuple] = {}  # (t_a, t_b) → the check of that interval, while it is one
    for _round in range(REFINE_ROUNDS + 1):
        # Split each interval at the worst of a few probes while that exceeds the tolerance (bisection-like: few
        # evaluations per key) ...
        key_index = np.flatnonzero(is_key)
        todo = [(a, b) for a, b in zip(key_index[:-1], key_index[1:]) if b - a > 1
                and (grid[a], grid[b]) not in verified]
        while todo:
            a, b = todo.pop()
            inner = np.arange(a + 1, b)
            probes = inner if len(inner) <= PROBES else inner[np.round(np.linspace(0, len(inner) - 1, PROBES))
                                                              .astype(int)]
            errs = interval_errors(a, b, grid[probes])
            k = int(np.argmax(errs))
            if errs[k] > tolerance:
                is_key[probes[k]] = True
                todo += [(x, y) for x, y in ((a, probes[k]), (probes[k], b)) if y - x > 1]
        # ... then check every grid point and every midpoint between two grid points against the final keys.
        key_index = np.flatnonzero(is_key)
        worst, checked, failing, split = (0.0, float(keys[0])), 0, [], False
        for a, b in zip(key_index[:-1], key_index[1:]):
            span = (grid[a], grid[b])
            if span not in verified:
                times = np.concatenate([grid[a + 1:b], 0.5 * (grid[a:b] + grid[a + 1:b + 1])])
                errs = interval_errors(a, b, times)
                verified[span] = (times, errs, b - a - 1)
            times, errs, inner = verified[span]
            checked += len(times)
            k = int(np.argmax(errs)) if len(errs) else 0
            if len(errs) and errs[k] > worst[0]:
                worst = (float(errs[k]), float(times[k]))
            if inner and errs[:inner].max() > tolerance:  # a grid point between the keys fails: key it
                is_key[a + 1 + int(np.argmax(errs[:inner]))] = True
                del verified[span]
                split = True
            else:
                failing += [t for t, e in zip(times[inner:], errs[inner:]) if e > tolerance]
        if split:
            continue
        if not failing or _round == REFINE_ROUNDS:
            break
        # Refine the grid at the failing midpoints (their states sampled too) and choose the keys again.
        new = np.array(sorted(failing))
        times_all = np.concatenate([grid, new])
        states_all = states + [state(float(t)) for t in new]
        keys_all = np.concatenate([is_key, np.zeros(len(new), bool)])
        order = np.argsort(times_all, kind="stable")
        grid, is_key, states = times_all[order], keys_all[order], [states_all[i] for i in order]
        verified = {span: v for span, v in verified.items() if not np.any((new > span[0]) & (new < span[1]))}
    key_index = np.flatnonzero(is_key)
    return Refined(grid[key_index], np.array([states[i] for i in key_index]), len(keys), worst[0], worst[1],
                   checked, floor)


# ------------------------------------------------------------------------------------------------------ glTF's bake
def check_bakeable(rig) -> None:
    """Refuse what morph weights cannot carry: weighted PSD (a weight per vertex and example, where a player
    applies one per target). Raises :class:`PsdError` keyed by the field ``("solver", "weighted")`` (a version-2
    rig: ``("drivers", d, "solver", "weighted")``)."""
    if rig.pose_space is None:
        return
    weighted = [d for d, s in enumerate(rig.solvers) if s.weighted and s.method == "rbf"]
    if weighted:
        v2 = getattr(rig.pose_space, "version", 1) >= 2
        raise PsdError("weighted PSD gives every vertex its own weight for each example, and morph-target players "
                       "apply one weight per target, so it cannot be baked; expected solver.weighted false (set it "
                       "in the file's extras.psd to export plain PSD, whose correctives differ)",
                       field=("drivers", weighted[0], "solver", "weighted") if v2 else ("solver", "weighted"))


def rest_diagonal(rig) -> float:
    """The bounding-box diagonal of the deformed mesh at the rest pose, world units (what tolerances are relative
    to); 1 for a degenerate mesh."""
    d = bbox_diagonal(rig.deform(mode="ssd" if rig.is_skinned else "blend"))
    return float(d) if d > 0 and np.isfinite(d) else 1.0


def helper_joints(rig) -> list[int]:
    """The helper joints of the rig's examples (docs/rig-format.md), in node order."""
    if rig.pose_space is None:
        return []
    return sorted({int(h.joint) for e in rig.pose_space.examples for h in e.helpers})


def bake_weights(rig, clip: Clip, *, tolerance: float, mode: str = "psd", turned: Sequence[int] = ()) -> WeightBake:
    """The morph weights of ``clip`` at its keys and the keys linear interpolation needs (glTF's player: the file's
    animation channels as they are, the weights interpolated linearly between keys).

    Helper joints (:func:`helper_joints`) are baked beside the weights: their rotations and translations at the
    keys (the animation's, with the offsets their examples interpolate to), slerped and interpolated linearly by
    the player; the error between keys is then measured on the fully deformed mesh, the helpers' interpolation
    included.

    Parameters
    ----------
    rig : viewer.core.rig.Rig
    clip : Clip
    tolerance : float, a fraction of the rest mesh's bounding-box diagonal (:data:`DEFAULT_TOLERANCE`)
    mode : the deformation whose activations are baked
    turned : nodes the clip turns that none of its channels drive (a sweep's joints): their rotations at the keys
        are returned too, for the player to slerp (the sweep keys them at most :data:`SWEEP_MAX_STEP_DEG` apart, so
        slerp follows the sweep exactly)
    """
    check_bakeable(rig)
    diagonal = rest_diagonal(rig)
    limit = tolerance * diagonal
    helpers = helper_joints(rig)
    response = (_HelperResponse(rig, mode, helpers) if helpers else _WeightResponse(rig, mode))
    refined = refine_keys(clip.key_times, state=lambda t: response.state(clip.request(t), t),
                          error=lambda s, t: response.error(s, clip.request(t), t), tolerance=limit,
                          interpolate=response.interpolate)
    count = rig.geometry.target_count
    rotations: dict[int, np.ndarray] = {}
    translations: dict[int, np.ndarray] = {}
    for n in sorted(set(turned) - set(helpers)):
        rotations[int(n)] = _continuous_quaternions(
            np.array([rig.node_pose(**clip.request(float(t)))[0].rotation[n] for t in refined.times]))
    for i, n in enumerate(helpers):
        rotations[n] = _continuous_quaternions(refined.states[:, count + 7 * i:count + 7 * i + 4])
        translations[n] = refined.states[:, count + 7 * i + 4:count + 7 * i + 7]
    return WeightBake(clip, refined.times, refined.states[:, :count], rotations, refined, limit, diagonal,
                      translations)


def frame_from_nodes(rig, node_pose, activations: np.ndarray):
    """The frame a player shows with the local transforms ``node_pose`` and the morph weights ``activations``
    (:func:`frame_from_world` of their world matrices)."""
    from viewer.core import skeleton

    return frame_from_world(rig, skeleton.world_matrices(rig.scene, skeleton.local_matrices(rig.scene, node_pose)),
                            activations)


def frame_from_world(rig, world: np.ndarray, activations: np.ndarray):
    """The frame a player shows with the nodes' world matrices ``world`` ``(n_nodes, 4, 4)`` and the morph weights
    ``activations``: the bone texels (or the model matrix), as :meth:`Rig.frame_inputs` makes them from a pose."""
    from viewer.core import skeleton
    from viewer.core.frame import ACTIVATION_UNIFORM, FrameInputs
    from viewer.core.skinning import bone_texture_data

    texels, model = None, np.eye(4, dtype=np.float32)
    if rig.palette is not None:
        texels = bone_texture_data(rig.palette.matrices(world))
    elif rig.is_skinned:
        texels = bone_texture_data(skeleton.skin_joint_matrices(rig.scene, rig.skin_index, world))
    else:
        model = np.asarray(world[rig.mesh_node], np.float32)
    return FrameInputs(activations=np.asarray(activations, np.float32), activation_mode=ACTIVATION_UNIFORM,
                       bone_texels=texels, model_matrix=model)


class _HelperResponse:
    """The state a player interpolates when helper joints move too: the morph weights, then per helper joint its
    local rotation (4, slerped) and translation (3, linear); the error is measured on the fully deformed mesh (every
    other node as the clip poses it, the helpers as interpolated)."""

    def __init__(self, rig, mode: str, helpers: Sequence[int]):
        self.rig, self.mode, self.helpers = rig, mode, list(helpers)
        self.count = rig.geometry.target_count
        self.static = rig.static_inputs(mode, normals=False)
        self.frames: dict[float, tuple] = {}
        self.budget = max(16, int(FRAME_CACHE_BYTES // max(1, 12 * rig.vertex_count)))

    def frame(self, request: dict, t: float):
        if t not in self.frames:
            if len(self.frames) >= self.budget:
                self.frames.clear()
            from viewer.core.deform import deform_cpu

            node_pose, _ = self.rig.node_pose(**request)
            f = self.rig.frame_inputs(mode=self.mode, **request)
            state = np.concatenate([np.asarray(f.activations, np.float64)] + [
                np.concatenate([node_pose.rotation[n], node_pose.translation[n]]) for n in self.helpers])
            self.frames[t] = (state, node_pose, deform_cpu(self.static, f, normals=False)[0])
        return self.frames[t]

    def state(self, request: dict, t: float) -> np.ndarray:
        return self.frame(request, t)[0]

    def interpolate(self, s0: np.ndarray, s1: np.ndarray, alpha: float) -> np.ndarray:
        from viewer.core.transforms import slerp

        out = lerp_states(s0, s1, alpha)
        for i in range(len(self.helpers)):
            q = slice(self.count + 7 * i, self.count + 7 * i + 4)
            out[q] = slerp(s0[q], s1[q], alpha)
        return out

    def error(self, state: np.ndarray, request: dict, t: float) -> float:
        from viewer.core.deform import deform_cpu

        _, node_pose, truth = self.frame(request, t)
        played = node_pose.copy()
        for i, n in enumerate(self.helpers):
            played.rotation[n] = state[self.count + 7 * i:self.count + 7 * i + 4]
            played.translation[n] = state[self.count + 7 * i + 4:self.count + 7 * i + 7]
        positions = deform_cpu(self.static, frame_from_nodes(self.rig, played, state[:self.count]),
                               normals=False)[0]
        d = positions.astype(np.float64) - truth
        return float(np.sqrt(np.max(np.einsum("vi,vi->v", d, d), initial=0.0)))


class _WeightResponse:
    """How far the deformed vertices move when a frame's morph weights change, exactly: the vertices skin their
    rest-space corrective ``Σ_k a_k D_k`` through the blended skin matrix (an unskinned mesh through its node's
    matrix), so weights ``w`` instead of the true ``a`` move vertex v by ``L_v(t) Σ_k (w_k − a_k) D_kv``, with
    ``L_v(t) = Σ_i s_vi B_i(t)`` the upper 3×3 of its blended skin matrix at the frame (``s`` its skin weights,
    ``B_i`` its bones'). Only the vertices some target moves count. The frames' true weights and bones are kept."""

    def __init__(self, rig, mode: str):
        self.rig, self.mode = rig, mode
        static = rig.static_inputs(mode, normals=False)
        vertices = (np.arange(static.vertex_count) if static.slots is None
                    else np.flatnonzero(np.asarray(static.slots) >= 0))
        rows = vertices if static.slots is None else np.asarray(static.slots)[vertices]
        # target-major (T, 3n): a change of the weights moves the rows by one matrix-vector product
        self.by_target = np.ascontiguousarray(np.asarray(static.coefficients)[rows].astype(np.float32)
                                              .transpose(1, 0, 2).reshape(static.coefficients.shape[1], -1))
        # the influences that weigh anything, per influence slot: its vertex rows sorted by bone, their weights, and
        # each bone's run of them (a rigid part is one run: one 3x3 product, no per-vertex matrices)
        self.influences = []
        if static.joints is not None:
            joints, weights = np.asarray(static.joints)[vertices], np.asarray(static.weights)[vertices]
            for k in range(joints.shape[1]):
                used = np.flatnonzero(weights[:, k] != 0)
                if not len(used):
                    continue
                order = np.argsort(joints[used, k], kind="stable")
                used, bones = used[order], joints[used[order], k].astype(np.int64)
                starts = np.flatnonzero(np.r_[True, bones[1:] != bones[:-1]])
                runs = [(int(b), int(a), int(e)) for b, a, e in zip(bones[starts], starts, np.r_[starts[1:], len(used)])]
                self.influences.append((used, weights[used, k].astype(np.float32)[:, None], runs))
        self.whole = (len(self.influences) == 1 and len(self.influences[0][0]) == len(vertices))
        self.frames: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def frame(self, request: dict, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The true weights ``(T,) float64`` at the frame and the bones' linear parts ``(J, 3, 3) float32`` (one
        ``(3, 3)`` for an unskinned mesh)."""
        if t not in self.frames:
            if len(self.frames) >= FRAME_CACHE_ENTRIES:
                self.frames.clear()
            f = self.rig.frame_inputs(mode=self.mode, **request)
            if self.influences and f.bone_texels is not None:
                linear = bone_matrix(np.arange(len(f.bone_texels) // 4), f.bone_texels)[:, :3, :3]
            else:
                linear = np.asarray(f.model_matrix, np.float32)[:3, :3]
            self.frames[t] = (np.asarray(f.activations, np.float64), np.asarray(linear, np.float32))
        return self.frames[t]

    interpolate = staticmethod(lerp_states)

    def state(self, request: dict, t: float) -> np.ndarray:
        return self.frame(request, t)[0]

    def error(self, weights: np.ndarray, request: dict, t: float) -> float:
        """The largest vertex distance (scene units) between the frame with ``weights`` and the true one."""
        truth, linear = self.frame(request, t)
        if not self.by_target.size:
            return 0.0
        # float32 throughout: the error is compared with tolerances of 1e-4 of the mesh, 1e3 times float32's step
        delta = ((np.asarray(weights) - truth).astype(np.float32) @ self.by_target).reshape(-1, 3)
        if linear.ndim == 2:
            moved = delta @ linear.T
        else:
            moved = None if self.whole else np.zeros_like(delta)
            for rows, w, runs in self.influences:
                part = delta[rows]
                for bone, a, e in runs:
                    part[a:e] = part[a:e] @ linear[bone].T
                part *= w
                if moved is None:
                    moved = part  # one slot over every row: the rows' order does not change the largest distance
                else:
                    moved[rows] += part
        return float(np.sqrt(np.max(np.einsum("vi,vi->v", moved, moved), initial=0.0)))


def _continuous_quaternions(q: np.ndarray) -> np.ndarray:
    """Quaternions with each one's sign chosen next to the previous one's (the same rotations; players slerp the
    short way either way, but a continuous track reads better)."""
    q = np.array(q, np.float64)
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    return q


def joints_turned_by(rig, clip: Clip) -> list[int]:
    """The joints a sweep turns: those of its joint axes (a file animation drives its own)."""
    if clip.sweep is None or rig.pose_space is None:
        return []
    return sorted({a.joint for a in rig.pose_space.axes if a.joint is not None})
