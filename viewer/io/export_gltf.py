"""Writing a baked rig as glTF (``psd export RIG -o OUT.glb|OUT.gltf``): the file as it is, plus morph-weight
channels that any glTF player applies.

Each baked clip (``viewer.core.bake.WeightBake``) becomes, in its animation (a new one for a generated sweep), one
``weights`` channel per deformed mesh node, LINEAR, sampled at the bake's keys: every morph target's weight, the
examples' cardinal weights and the file's own blend shapes at theirs (glTF has one weights channel per node, so a
weights channel the animation had is replaced by the merged one, which carries its values). Joints the clip turns
that no channel drove (the sweep's) get rotation channels, helper joints rotation and translation channels (the
animation's with their interpolated offsets; they replace the animation's own channels of those joints, whose
samplers stay, named by the mark). Every channel written carries ``"extras": {"psd_baked": {"kind": K}}``, K
``weights``, ``sweep`` or ``helper`` (then ``"original": S``, the sampler of the joint's own channel, when it had
one): a later export undoes the helper channels first (:func:`unbake_helpers`), so exporting again changes nothing.
Everything else is kept, ``extras.psd`` included, so the file stays a rig ``psd`` edits and plays live; the edit goes
through :class:`viewer.io.gltf_document.GltfDocument`, the lossless editor, and is read back as a rig before it
replaces anything.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from viewer.errors import PsdError
from viewer.io.gltf_document import GltfDocument

#: Marks the channels an export wrote (``channels[i].extras``).
BAKED_MARK = "psd_baked"
#: Rest weights that differ from the file's default morph weights by more than this are written as the mesh's
#: ``weights`` (an example at the default pose): what a player shows with no clip playing.
REST_WEIGHT_CHANGE = 1e-7


def mesh_target_slices(rig) -> list[tuple[int, slice]]:
    """The deformed mesh nodes and, for each, its morph targets' positions in the rig's activations."""
    parts = getattr(rig, "parts", None)
    if parts is not None and not rig.whole_scene:
        return [(int(n), sl) for n, sl in zip(parts.nodes, parts.target_slices)]
    return [(int(rig.mesh_node), slice(0, int(rig.geometry.target_count)))]


def _float32_keys(times: np.ndarray) -> np.ndarray:
    """Which key times stay distinct as float32 (glTF sampler inputs must increase strictly)."""
    t32 = np.asarray(times, np.float32)
    keep = np.ones(len(t32), bool)
    last = None
    for i, t in enumerate(t32):
        if last is not None and not t > last:
            keep[i] = False
        else:
            last = t
    return keep


def _mark(channel) -> dict | None:
    """The export's mark on a channel (``extras.psd_baked``), None for the file's own channels."""
    mark = (channel.get("extras") or {}).get(BAKED_MARK) if isinstance(channel, dict) else None
    return mark if isinstance(mark, dict) else ({"kind": "weights"} if mark else None)


def _set_channel(doc: GltfDocument, anim: dict, node: int, path: str, sampler: dict, kind: str) -> None:
    """Make ``sampler`` the one channel of ``anim`` that drives ``node``'s ``path``, marked ``{"kind": kind}``: the
    channels it replaces are dropped, and so are samplers nothing uses any more (their accessors released: ours are
    dropped on writing). A helper joint's own channel keeps its sampler, named by the mark's ``original`` (psd
    offsets the helper on top of the animation, so that is what a later export or psd itself must play)."""
    channels = anim.setdefault("channels", [])
    samplers = anim.setdefault("samplers", [])

    def drives(c) -> bool:
        return (isinstance(c, dict) and isinstance(c.get("target"), dict) and c["target"].get("node") == node
                and c["target"].get("path") == path)

    mark: dict = {"kind": kind}
    if kind == "helper":
        for c in filter(drives, channels):
            old = _mark(c)
            original = c.get("sampler") if old is None else old.get("original")
            if isinstance(original, int):
                mark["original"] = original
    channels[:] = [c for c in channels if not drives(c)]
    samplers.append(sampler)
    channels.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": path},
                     "extras": {BAKED_MARK: mark}})
    originals = [m for m in map(_mark, channels) if m is not None and isinstance(m.get("original"), int)]
    used = {c.get("sampler") for c in channels if isinstance(c, dict)} | {m["original"] for m in originals}
    renumber, kept = {}, []
    for i, s in enumerate(samplers):
        if i in used:
            renumber[i] = len(kept)
            kept.append(s)
        elif isinstance(s, dict):
            for k in ("input", "output"):
                if isinstance(s.get(k), int):
                    doc.release(s[k])
    samplers[:] = kept
    for c in channels:
        if isinstance(c, dict) and c.get("sampler") in renumber:
            c["sampler"] = renumber[c["sampler"]]
    for m in originals:
        m["original"] = renumber[m["original"]]


def has_baked_helpers(doc: GltfDocument) -> bool:
    """Whether an earlier export baked helper joints into the file's animations."""
    return any((_mark(c) or {}).get("kind") == "helper" for a in doc.doc.get("animations", []) if isinstance(a, dict)
               for c in a.get("channels", []))


def unbake_helpers(doc: GltfDocument) -> None:
    """Undo an earlier export's helper-joint channels in ``doc``: each helper joint plays its own channel again
    (the mark's ``original``), or none where it had none, so that psd offsets it once (a second export, psd)."""
    for anim in doc.doc.get("animations", []):
        if not isinstance(anim, dict):
            continue
        kept = []
        for c in anim.get("channels", []):
            mark = _mark(c)
            if mark is None or mark.get("kind") != "helper":
                kept.append(c)
            elif isinstance(mark.get("original"), int):
                kept.append({k: v for k, v in c.items() if k != "extras"} | {"sampler": mark["original"]})
        anim["channels"] = kept


def _animation(doc: GltfDocument, bake) -> dict:
    animations = doc.doc.setdefault("animations", [])
    if bake.clip.animation is not None:
        return animations[bake.clip.animation]
    names = {a.get("name") for a in animations if isinstance(a, dict)}
    name, k = bake.clip.name, 2
    while name in names:
        name, k = f"{bake.clip.name}_{k}", k + 1
    anim = {"name": name, "channels": [], "samplers": []}
    animations.append(anim)
    return anim


def add_bakes(doc: GltfDocument, rig, bakes: Sequence) -> None:
    """Write each bake's channels into ``doc`` (see the module's docstring)."""
    meshes = mesh_target_slices(rig)
    for bake in bakes:
        keep = _float32_keys(bake.times)
        times = np.asarray(bake.times, np.float32)[keep]
        anim = _animation(doc, bake)
        label = f"{bake.clip.name} baked"
        source = doc.append_accessor(times.reshape(-1, 1), target=None, name=f"{label} times")
        for node, targets in meshes:
            weights = np.asarray(bake.weights, np.float32)[keep][:, targets]
            if weights.shape[1] == 0:
                continue
            out = doc.append_accessor(weights.reshape(-1, 1), target=None, name=f"{label} weights")
            _set_channel(doc, anim, node, "weights", {"input": source, "output": out, "interpolation": "LINEAR"},
                         "weights")
        helpers = set(bake.translations)
        for path, tracks in (("rotation", bake.nodes), ("translation", bake.translations)):
            for node, values in tracks.items():
                out = doc.append_accessor(np.asarray(values, np.float32)[keep], target=None, name=f"{label} {path}")
                _set_channel(doc, anim, int(node), path, {"input": source, "output": out, "interpolation": "LINEAR"},
                             "helper" if node in helpers else "sweep")


def set_rest_weights(doc: GltfDocument, rig, activations: np.ndarray) -> bool:
    """Give the deformed meshes the rest pose's weights as their default ``weights`` where those differ from the
    file's (an example at the default pose: a player with no clip playing then shows PSD's rest). Returns whether
    anything changed."""
    changed = False
    for node, targets in mesh_target_slices(rig):
        want = np.asarray(activations, np.float64)[targets]
        n = rig.scene.nodes[node]
        have = n.weights if n.weights is not None else rig.scene.meshes[n.mesh].weights
        if len(want) and (len(have) != len(want) or np.max(np.abs(np.asarray(have) - want)) > REST_WEIGHT_CHANGE):
            doc.doc["nodes"][node]["weights"] = [float(w) for w in want]
            changed = True
    return changed


def write_baked_gltf(source: str | os.PathLike, out: str | os.PathLike, rig, bakes: Sequence, *,
                     rest_activations: np.ndarray | None = None) -> Path:
    """The rig file ``source`` with ``bakes`` written into it, as ``out`` (``.glb`` or ``.gltf``, atomically; read back
    as a rig first, so a file that would not load is never written).

    Parameters
    ----------
    source : the rig's file
    out : the file to write
    rig : viewer.core.rig.Rig loaded from ``source``
    bakes : viewer.core.bake.WeightBake, one per clip
    rest_activations : (T,) float, the weights at the rest pose (:func:`set_rest_weights`), optional
    """
    out = Path(out)
    if out.suffix.lower() not in (".glb", ".gltf"):
        raise PsdError(f"{out.name}: expected a .glb or .gltf file name", file=str(out))
    doc = GltfDocument(source)
    unbake_helpers(doc)
    if rest_activations is not None:
        set_rest_weights(doc, rig, rest_activations)
    add_bakes(doc, rig, bakes)

    def check(probe: Path) -> None:
        from viewer.io.rigs import load_rig

        load_rig(probe).solve()

    return doc.save(out, check=check)
