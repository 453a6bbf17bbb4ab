"""The safe glTF 2.0 / GLB reader: a file in, a validated :class:`viewer.core.model.Scene` out.

The promise (docs/reliability.md): every input either loads, possibly with named warnings in ``Scene.warnings``, or
raises one :class:`~viewer.errors.PsdError` naming the file and the JSON pointer (or byte offset). Nothing else
escapes; no traceback, no recursion, no read outside the asset's folder, no allocation before the bytes are known
to exist (sizes are checked against :class:`Limits` and the real data first).

What is read: nodes (TRS or matrix), meshes (triangles, strips and fans triangulated; points and lines kept with no
triangles), skins, morph targets, animations, the base colour factor, COLOR_0, and the base-colour texture with its
sampler and uv set (``viewer.io.gltf_images``; an image that cannot be used is a TEXTURE_IGNORED warning). Other
material textures (normal, metallic-roughness, emissive) are not read.

Choices where the spec leaves room or files are commonly broken:

- Weights rows not summing to 1 (``|sum - 1| > WEIGHT_SUM_TOLERANCE``) are renormalised; one
  ``WEIGHTS_RENORMALISED`` warning counts the vertices. Rows summing to 0 get weight 1 on skin joint 0
  (``WEIGHTS_ZERO`` warning counting them). Negative weights are an error.
- More than 4 influences (several ``JOINTS_n`` sets) are reduced to the 4 largest and renormalised
  (``INFLUENCES_REDUCED``).
- A node ``matrix`` is kept and also decomposed into TRS; non-unit node rotations are normalised
  (``ROTATION_NORMALISED``).
- An inverse-bind-matrix accessor without data (no bufferView, no sparse: all zeros by the spec) is replaced by
  identities with ``IBM_NO_DATA``; an IBM whose last row is not ``[0, 0, 0, 1]`` is an error.
- Roots are the nodes of ``scenes[scene]`` (``scenes[0]`` when ``scene`` is absent), else every parentless node.
- Accessor *data* is decoded (and checked finite) only when geometry, a skin or an animation uses it; the structure
  of every bufferView and accessor is checked up front.
- Unknown ``extensionsRequired`` give ``EXTENSION_REQUIRED_IGNORED``; mesh compression extensions are an error.
"""

from __future__ import annotations

import os
import re

import numpy as np

from viewer.core.geometry import column_extent, value_range
from viewer.core.model import Animation, Channel, Mesh, MorphTarget, Node, Primitive, Scene, Skin
from viewer.core.transforms import decompose_matrix
from viewer.errors import InternalError, PsdError, PsdWarning, json_pointer
from viewer.io.gltf_accessors import FLOAT, INDEX_COMPONENTS, AccessorReader, Json, dequantize
from viewer.io.gltf_images import TextureReader
from viewer.io.gltf_container import ContainerReader, Limits, resolve_uri

__all__ = ["Limits", "load_scene", "resolve_uri", "WEIGHT_SUM_TOLERANCE"]

# Float32 sums of up to 8 weights are exact to ~1e-6 and 16-bit normalised weights to 4 * 0.5 / 65535 = 3e-5;
# a row off by more than 1e-4 was not meant to sum to 1 (RobotExpressive: 752 rows, all off by > 1e-3).
WEIGHT_SUM_TOLERANCE = 1e-4
# Node rotations within this of unit length are normalised silently (float32 round-off), beyond it with a warning.
ROTATION_UNIT_TOLERANCE = 1e-5
#: What a rotation beyond MAGNITUDE_LIMIT was expected to be (refused: its length overflows, normalised it is lost).
QUATERNION_EXPECTED = "a unit quaternion [x, y, z, w]"
# Inverse bind matrices: last row must be [0, 0, 0, 1] to this absolute tolerance (float32 exporters write 0/1).
IBM_ROW_TOLERANCE = 1e-5
COMPRESSION_EXTENSIONS = ("KHR_draco_mesh_compression", "EXT_meshopt_compression")
# Positions, translations, scales and matrix entries beyond this many scene units (1e6 km in metres) are not a
# model: float32 keeps no sub-unit detail there and products of two overflow float32 (a translation of -1e308 made
# every vertex NaN). Refused at load, naming the field.
MAGNITUDE_LIMIT = 1e9
#: A node scale whose largest axis is more than this many times its smallest (non-zero) is reported.
SCALE_RATIO_LIMIT = 1e4
# A morph target moving a vertex more than this many bounding-box diagonals of its primitive is not a corrective
# (a delta of 1e38 overflowed the float32 blend to NaN).
DELTA_LIMIT = 1e3
# Vertices this many times the size of the bulk of a mesh outside it are reported (POSITION_OUTLIERS).
OUTLIER_FACTOR = 1e3
#: The most vertices whose 5th-95th percentile box that check measures the mesh's bulk by (every k-th vertex).
OUTLIER_SAMPLE = 65536
#: Vertices per step of the per-vertex checks (normals, skin weights and their renormalisation: 2 MiB of float64;
#: docs/performance.md trap 9).
VERTEX_CHUNK = 65536

MODE_POINTS, MODE_LINES, MODE_LINE_LOOP, MODE_LINE_STRIP, MODE_TRIANGLES, MODE_STRIP, MODE_FAN = range(7)
_TARGET_PATHS = {"translation": 3, "rotation": 4, "scale": 3}
_INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")


def load_scene(path: str | os.PathLike, *, limits: Limits | None = None, editable: bool = False) -> Scene:
    """Load a ``.gltf`` or ``.glb`` file.

    Parameters
    ----------
    path : the file; a GLB is recognised by its magic bytes, whatever its extension.
    limits : caps on sizes (:class:`Limits` defaults when None).
    editable : a large file is mapped copy-on-write, so that its morph targets can be replaced in memory
        (``MeshGeometry.replace_target``: the viewer's live link); see ``gltf_container.read_file_bytes``.

    Returns
    -------
    Scene
        Validated arrays (finite, in range, consistent counts); what was fixed is listed in ``Scene.warnings``.

    Raises
    ------
    PsdError
        For every fault, naming the file and the JSON pointer or byte offset. No other exception escapes.
    """
    loader = _Loader(os.fspath(path), limits or Limits(), editable=editable)
    try:
        return loader.load()
    except PsdError:
        raise
    except RecursionError:
        raise PsdError("JSON nesting too deep to parse", file=loader.file, pointer=loader.pointer()) from None
    except MemoryError:
        raise PsdError("out of memory while decoding: the file declares more data than fits here", file=loader.file,
                       pointer=loader.pointer()) from None
    except Exception as exc:  # noqa: BLE001 - the promise: only PsdError leaves the loader
        raise InternalError(f"internal error reading glTF (a bug: please report it with the file): "
                            f"{type(exc).__name__}: {exc}"[:500], file=loader.file, pointer=loader.pointer()) from exc


class _Loader:
    def __init__(self, file: str, limits: Limits, *, editable: bool = False) -> None:
        self.file = file
        self.limits = limits
        self.editable = editable
        self.where = ""  # JSON pointer of the part being read, for wrapped unexpected exceptions
        self.warnings: list[PsdWarning] = []
        self.js: Json
        self.acc: AccessorReader

    def warn(self, code: str, message: str, pointer: str | None = None) -> None:
        self.warnings.append(PsdWarning(code, message, pointer))

    def pointer(self) -> str:
        """Where the loader was when something unexpected happened."""
        container = getattr(self, "container", None)
        return self.where or (container.where if container is not None else "")

    def error(self, message: str, *parts: object) -> PsdError:
        return PsdError(message, file=self.file, pointer=json_pointer(*parts) if parts else None)

    # ------------------------------------------------------------------ container
    def load(self) -> Scene:
        self.container = ContainerReader(self.file, self.limits, self.warnings, editable=self.editable)
        doc, bin_chunk, is_glb = self.container.read_document()
        self.js = self.container.js
        self._check_root(doc)
        buffers = self.container.read_buffers(bin_chunk, is_glb=is_glb)
        self.where = "/accessors"
        self.acc = AccessorReader(self.js, buffers, max_elements=self.limits.max_accessor_elements,
                                  max_unbacked_elements=self.limits.max_unbacked_elements,
                                  max_referenced_elements=self.limits.max_referenced_elements)
        self.acc.validate_all()
        self.textures = TextureReader(self.js, self.acc, self.file, self.limits.max_file_bytes, self.warnings)
        meshes = self._read_meshes()
        nodes = self._read_nodes(meshes)
        skins = self._read_skins(nodes)
        self._check_skinned_nodes(nodes, meshes, skins)
        roots = self._read_roots(nodes)
        animations = self._read_animations(nodes, meshes)
        extras = doc.get("extras", {})
        scene_index, scene_extras = _default_scene_extras(doc)
        return Scene(source=self.file, nodes=nodes, meshes=meshes, skins=skins, animations=animations, roots=roots,
                     extras=extras if isinstance(extras, dict) else {}, warnings=self.warnings,
                     textures=self.textures.textures, scene_extras=scene_extras, scene_index=scene_index)

    def _check_root(self, doc: dict) -> None:
        js = self.js
        asset = js.obj(doc, "asset", required=True)
        version = js.str(asset, "version", "asset", required=True)
        m = re.fullmatch(r"(\d+)\.(\d+)", version)
        if not m:
            raise self.error(f"asset version {version!r} is not of the form MAJOR.MINOR", "asset", "version")
        if m.group(1) != "2":
            raise self.error(f"asset version is {version}, expected 2.x (glTF 1.0 is not supported)",
                             "asset", "version")
        required = doc.get("extensionsRequired", [])
        if not isinstance(required, list) or not all(isinstance(e, str) for e in required):
            raise self.error("extensionsRequired must be an array of strings", "extensionsRequired")
        for i, ext in enumerate(required):
            if ext in COMPRESSION_EXTENSIONS:
                raise self.error(f"the file requires {ext}, a mesh compression extension this reader does not "
                                 "decode; export it uncompressed", "extensionsRequired", i)
            if ext != "KHR_mesh_quantization":  # quantized attributes are decoded
                self.warn("EXTENSION_REQUIRED_IGNORED", f"required extension {ext} is not supported; "
                          "geometry is read without it", json_pointer("extensionsRequired", i))
        limits = {"nodes": self.limits.max_nodes, "meshes": self.limits.max_meshes,
                  "accessors": self.limits.max_accessors, "bufferViews": self.limits.max_accessors,
                  "animations": self.limits.max_animations}
        for name, cap in limits.items():
            n = len(js.array(name))
            if n > cap:
                raise self.error(f"{n} {name}, over the limit of {cap}", name)
        for name in ("buffers", "skins", "materials", "scenes"):
            js.array(name)

    # ------------------------------------------------------------------ meshes
    def _read_meshes(self) -> list[Mesh]:
        js = self.js
        meshes = []
        for m, mesh in enumerate(js.array("meshes")):
            p = ("meshes", m)
            self.where = json_pointer(*p)
            prims_json = mesh.get("primitives")
            if not isinstance(prims_json, list) or not prims_json:
                raise self.error(f"mesh {m} needs a non-empty 'primitives' array", *p, "primitives")
            prims = []
            for k, prim in enumerate(prims_json):
                if not isinstance(prim, dict):
                    raise self.error("primitives must be objects", *p, "primitives", k)
                self.where = json_pointer(*p, "primitives", k)
                prims.append(self._read_primitive(prim, (*p, "primitives", k)))
            counts = [len(pr.targets) for pr in prims]
            for k, c in enumerate(counts):
                if c != counts[0]:
                    raise self.error(f"mesh {m} primitive {k} has {c} morph targets but primitive 0 has "
                                     f"{counts[0]}; every primitive needs the same number", *p, "primitives", k,
                                     "targets")
            t = counts[0]
            weights = js.numbers(mesh, "weights", *p)
            if weights is None:
                weights = np.zeros(t)
            elif len(weights) != t:
                raise self.error(f"mesh {m} has {len(weights)} default weights but {t} morph targets", *p, "weights")
            meshes.append(Mesh(name=_name(mesh, f"mesh_{m}"), primitives=prims, weights=weights,
                               target_names=self._target_names(mesh, t, p)))
        return meshes

    def _target_names(self, mesh: dict, t: int, p: tuple) -> list[str]:
        default = [f"target_{i}" for i in range(t)]
        extras = mesh.get("extras")
        names = extras.get("targetNames") if isinstance(extras, dict) else None
        if names is None:
            return default
        if not isinstance(names, list) or len(names) != t or not all(isinstance(n, str) for n in names):
            self.warn("TARGET_NAMES_IGNORED", f"extras.targetNames is not a list of {t} strings; "
                      "using target_<i>", json_pointer(*p, "extras", "targetNames"))
            return default
        return list(names)

    def _attr(self, attrs: dict, name: str, p: tuple) -> int | None:
        return self.js.index(attrs, name, "accessors", *p)

    def _read_primitive(self, prim: dict, p: tuple) -> Primitive:
        js = self.js
        attrs = js.obj(prim, "attributes", *p, required=True)
        ap = (*p, "attributes")
        for key in attrs:
            self._attr(attrs, key, ap)
        if "POSITION" not in attrs:
            raise self.error("primitive has no POSITION attribute", *ap)
        pos_i = self._attr(attrs, "POSITION", ap)
        v = self.acc.count(pos_i)
        for key in attrs:
            c = self.acc.count(int(attrs[key]))
            if c != v:
                raise self.error(f"attribute {key} has {c} elements but POSITION has {v}", *ap, key)
        positions = self._vec3(pos_i, json_pointer(*ap, "POSITION"))
        self._check_magnitude(positions, f"POSITION accessor {pos_i}", json_pointer(*ap, "POSITION"),
                              extent=self.acc.value_range(pos_i))
        self._check_outliers(positions, pos_i, json_pointer(*ap, "POSITION"))
        normals = None
        if "NORMAL" in attrs:
            normals = self._normals(self._vec3(int(attrs["NORMAL"]), json_pointer(*ap, "NORMAL")),
                                    json_pointer(*ap, "NORMAL"))
        joints, weights = self._skin_attributes(attrs, v, ap)
        mode = js.int(prim, "mode", *p, default=MODE_TRIANGLES, maximum=MODE_FAN)
        indices = self._indices(prim, v, mode, p)
        targets = self._targets(prim, attrs, v, p, positions)
        material = js.index(prim, "material", "materials", *p)
        base_color = (0.8, 0.8, 0.8, 1.0)
        texture = texcoords = None
        if material is not None:
            base_color = self._base_color(material)
            texture, texcoords = self._base_texture(material, attrs, v, ap)
        colors = self._colors(attrs, ap) if "COLOR_0" in attrs else None
        return Primitive(positions=positions, normals=normals, indices=indices, joints=joints, weights=weights,
                         targets=targets, material=material, base_color=base_color, colors=colors,
                         texcoords=texcoords, texture=texture)

    def _base_texture(self, m: int, attrs: dict, v: int, ap: tuple) -> tuple[int | None, np.ndarray | None]:
        """The material's base-colour texture (an index into the scene's textures) and the UV set it reads."""
        js = self.js
        pbr = js.obj(js.doc["materials"][m], "pbrMetallicRoughness", "materials", m)
        info = pbr.get("baseColorTexture") if pbr is not None else None
        if not isinstance(info, dict):
            return None, None
        tp = ("materials", m, "pbrMetallicRoughness", "baseColorTexture")
        index = info.get("index")
        if isinstance(index, bool) or not isinstance(index, int):
            self.warn("TEXTURE_IGNORED", f"material {m} baseColorTexture has no integer index", json_pointer(*tp))
            return None, None
        uv_set = info.get("texCoord", 0)
        key = f"TEXCOORD_{uv_set}" if isinstance(uv_set, int) and not isinstance(uv_set, bool) else None
        if key is None or key not in attrs:
            self.warn("TEXTURE_IGNORED", f"material {m} reads {key or uv_set!r}, which the primitive does not have; "
                      "its colour alone is used", json_pointer(*tp, "texCoord"))
            return None, None
        ti = int(attrs[key])
        typ, comp, norm = self.acc.describe(ti)
        if typ != "VEC2" or not (comp == FLOAT or norm):
            raise PsdError(f"accessor {ti} is {typ} componentType {comp}, expected VEC2 floats (or normalized "
                           "integers) for texture coordinates", file=self.file, pointer=json_pointer(*ap, key))
        texture = self.textures.texture(index)
        if texture is None:
            return None, None
        return texture, self.acc.floats32(ti, json_pointer(*ap, key))

    def _colors(self, attrs: dict, ap: tuple) -> np.ndarray:
        """COLOR_0 as ``(V, 4) float32`` (VEC3 gets alpha 1)."""
        ci = int(attrs["COLOR_0"])
        typ, comp, norm = self.acc.describe(ci)
        if typ not in ("VEC3", "VEC4") or not (comp == FLOAT or norm):
            raise PsdError(f"accessor {ci} is {typ} componentType {comp}, expected VEC3/VEC4 floats (or normalized "
                           "integers) for COLOR_0", file=self.file, pointer=json_pointer(*ap, "COLOR_0"))
        c = np.asarray(self.acc.floats32(ci, json_pointer(*ap, "COLOR_0")), dtype=np.float32)
        if c.shape[1] == 3:
            c = np.concatenate([c, np.ones((len(c), 1), np.float32)], axis=1)
        return np.clip(c, 0.0, 1.0)

    def _vec3(self, i: int, used_by: str) -> np.ndarray:
        typ, _, _ = self.acc.describe(i)
        if typ != "VEC3":
            raise PsdError(f"accessor {i} is {typ}, expected VEC3", file=self.file, pointer=used_by)
        return self.acc.floats32(i, used_by)

    def _check_magnitude(self, values: np.ndarray, what: str, pointer: str, limit: float = MAGNITUDE_LIMIT,
                         unit: str = "scene units", expected: str = "a model's size", *,
                         extent: tuple[float, float] | None = None) -> None:
        """Refuse values beyond ``limit`` (:data:`MAGNITUDE_LIMIT`), naming the largest and its element (row).
        Vertex data is scanned in one pass (``geometry.value_range``; no temporary), or not at all when ``extent``
        (its smallest and largest value, ``AccessorReader.value_range``) is known; only a failure looks further."""
        values = np.asarray(values)
        if not values.size:
            return
        lo, hi = extent if extent is not None else value_range(values)
        if lo >= -limit and hi <= limit:  # (NaN fails both and is looked at below)
            return
        rows = values.reshape(len(values), -1) if values.ndim > 1 else values.reshape(-1, 1)
        flat = np.abs(rows.astype(np.float64)).reshape(-1)
        k = int(np.argmax(flat))
        element = f" (element {k // rows.shape[1]})" if len(rows) > 1 else ""
        units = f" {unit}" if unit else ""
        raise PsdError(f"{what} holds {float(rows.reshape(-1)[k]):.6g}{element}, beyond {limit:.3g}{units}: "
                       f"expected {expected}", file=self.file, pointer=pointer)

    def _check_outliers(self, positions: np.ndarray, index: int, pointer: str) -> None:
        """Warn when a few vertices lie far outside the rest of the mesh (its 5th-95th percentile box grown by
        :data:`OUTLIER_FACTOR`): a corrupted value, or geometry that will make every picture of the mesh tiny.
        The box is that of every k-th vertex, at most :data:`OUTLIER_SAMPLE` of them (a few outliers move neither
        percentile, and the sort behind them cost 0.03-0.13 s at 1M vertices); the outliers are counted over all."""
        if len(positions) < 100:
            return
        sample = positions[::-(-len(positions) // OUTLIER_SAMPLE)]  # (a step of 1 up to OUTLIER_SAMPLE)
        lo, hi = np.percentile(sample, [5.0, 95.0], axis=0)
        size = float(np.linalg.norm(hi - lo))
        if size <= 0:
            return
        reach = OUTLIER_FACTOR * size
        low, high = column_extent(positions)
        if np.all(low >= lo - reach) and np.all(high <= hi + reach):  # (the common case, without a pass per vertex)
            return
        far = np.count_nonzero(((positions < lo - reach) | (positions > hi + reach)).any(axis=1))
        if far:
            self.warn("POSITION_OUTLIERS", f"{far} of {len(positions)} vertices of accessor {index} lie more than "
                      f"{OUTLIER_FACTOR:g} x the mesh's size ({size:.3g}) outside it: corrupted data?", pointer)

    def _normals(self, n: np.ndarray, pointer: str) -> np.ndarray:
        if not _any_off_unit(n):
            return n  # (unit normals, the common case: checked a chunk at a time, without a float64 copy of all)
        length = np.linalg.norm(n.astype(np.float64), axis=1)
        off = _off_unit(length)
        if off.any():
            fix = off & (length > 0)
            n = n.copy()
            n[fix] = (n[fix] / length[fix, None]).astype(np.float32)  # in float64: a length past float32's range
            self.warn("NORMALS_RENORMALISED", f"{int(off.sum())} normals were not unit length "
                      f"({int((length == 0).sum())} zero, kept zero)", pointer)
        return n

    def _skin_attributes(self, attrs: dict, v: int, ap: tuple) -> tuple[np.ndarray | None, np.ndarray | None]:
        sets = []
        n = 0
        while f"JOINTS_{n}" in attrs or f"WEIGHTS_{n}" in attrs:
            jname, wname = f"JOINTS_{n}", f"WEIGHTS_{n}"
            if jname not in attrs or wname not in attrs:
                missing = wname if jname in attrs else jname
                raise self.error(f"{jname if jname in attrs else wname} has no matching {missing}", *ap)
            ji, wi = int(attrs[jname]), int(attrs[wname])
            jt, jc, _ = self.acc.describe(ji)
            wt, wc, wnorm = self.acc.describe(wi)
            if jt != "VEC4" or jc not in (5121, 5123):
                raise self.error(f"{jname} must be VEC4 of unsigned bytes or shorts, got {jt} componentType {jc}",
                                 *ap, jname)
            if wt != "VEC4" or not (wc == FLOAT or (wnorm and wc in (5121, 5123))):
                raise self.error(f"{wname} must be VEC4 of floats or normalized unsigned bytes/shorts", *ap, wname)
            sets.append((self.acc.raw(ji, json_pointer(*ap, jname)),
                         self.acc.raw(wi, json_pointer(*ap, wname)), wc if wnorm else FLOAT))
            n += 1
        if not sets:
            return None, None
        wp = json_pointer(*ap, "WEIGHTS_0")
        if len(sets) == 1:  # as the file has them: decoded to float64 a chunk at a time (_normalise_weights)
            joints, raw, component = sets[0]

            def rows(a: int, b: int) -> np.ndarray:
                return _weights_float64(raw[a:b], component)
        else:
            joints = np.concatenate([s[0].astype(np.int64) for s in sets], axis=1)
            weights = np.concatenate([_weights_float64(s[1], s[2]) for s in sets], axis=1)
            self._refuse_negative_weights(weights, wp)
            order = np.argsort(-weights, axis=1, kind="stable")
            lost = np.take_along_axis(weights, order[:, 4:], axis=1).sum(1)
            joints = np.take_along_axis(joints, order[:, :4], axis=1)
            weights = np.take_along_axis(weights, order[:, :4], axis=1)
            self.warn("INFLUENCES_REDUCED", f"{len(sets) * 4} influences per vertex reduced to the 4 largest; "
                      f"{int((lost > 0).sum())} vertices lost weight and were renormalised", wp)

            def rows(a: int, b: int) -> np.ndarray:
                return weights[a:b]
        return self._normalise_weights(joints, rows, wp)

    def _refuse_negative_weights(self, weights: np.ndarray, wp: str) -> None:
        neg = np.argwhere(weights < 0)
        if len(neg):
            vtx, slot = (int(x) for x in neg[0])
            raise PsdError(f"weight {weights[vtx, slot]} of vertex {vtx} (influence {slot}) is negative; "
                           f"{len(np.unique(neg[:, 0]))} vertices have negative weights", file=self.file, pointer=wp)

    def _normalise_weights(self, joints: np.ndarray, rows, wp: str) -> tuple[np.ndarray, np.ndarray]:
        """``(V, 4)`` uint16 joints and float32 weights, each row divided by its sum in float64 (rows off by more
        than :data:`WEIGHT_SUM_TOLERANCE` counted in a ``WEIGHTS_RENORMALISED`` warning; rows summing to 0 bound to
        joint 0, ``WEIGHTS_ZERO``). ``rows(a, b)``: float64 weights of vertices ``a .. b - 1``. Chunks of
        :data:`VERTEX_CHUNK` vertices keep the float64 temporaries in cache (a 1M-vertex mesh allocated 200 MB of
        them at once, and paid for every fresh page)."""
        v = len(joints)
        out_j = joints if joints.dtype == np.uint16 else joints.astype(np.uint16)  # (copied below if it must change)
        out_w = np.empty(joints.shape, np.float32)
        off_count = zero_count = 0
        worst, worst_error, worst_sum = -1, 0.0, 0.0
        for a in range(0, v, VERTEX_CHUNK):
            w = rows(a, a + VERTEX_CHUNK)
            if (w < 0).any():
                self._refuse_negative_weights(rows(0, v), wp)
            sums = w[:, 0] + w[:, 1]  # each row's sum in add.reduce's order (bit for bit), 5x faster than
            for k in range(2, w.shape[1]):  # its axis-1 reduction of 4 columns
                sums += w[:, k]
            zero = sums <= 0
            error = np.abs(sums - 1.0)
            off = ~zero & (error > WEIGHT_SUM_TOLERANCE)
            if off.any():
                k = int(np.argmax(error * off))
                if error[k] > worst_error:  # (strictly: the first vertex of the largest error, as one argmax)
                    worst, worst_error, worst_sum = a + k, float(error[k]), float(sums[k])
                off_count += int(off.sum())
            if not zero.any():  # (the common case: no temporaries)
                np.divide(w, sums[:, None], out=out_w[a:a + VERTEX_CHUNK], casting="unsafe")
            else:
                out_w[a:a + VERTEX_CHUNK] = np.where(zero[:, None], 0.0, w / np.where(zero, 1.0, sums)[:, None])
                out_w[a:a + VERTEX_CHUNK][zero, 0] = 1.0
                if out_j is joints:  # the file's own indices (a read-only view): changed in a copy
                    out_j = joints.copy()
                out_j[a:a + VERTEX_CHUNK][zero] = 0
                zero_count += int(zero.sum())
        if off_count:
            self.warn("WEIGHTS_RENORMALISED", f"weights of {off_count} vertices did not sum to 1 "
                      f"(worst: vertex {worst} sums to {worst_sum:.6g}); renormalised", wp)
        if zero_count:
            self.warn("WEIGHTS_ZERO", f"weights of {zero_count} vertices sum to 0; bound to skin joint 0 "
                      "with weight 1", wp)
        return out_j, out_w

    def _indices(self, prim: dict, v: int, mode: int, p: tuple) -> np.ndarray:
        js = self.js
        ii = js.index(prim, "indices", "accessors", *p)
        ip = json_pointer(*p, "indices")
        if ii is None:
            idx = np.arange(v, dtype=np.int64)
        else:
            typ, comp, _ = self.acc.describe(ii)
            if typ != "SCALAR" or comp not in INDEX_COMPONENTS:
                raise PsdError(f"index accessor {ii} must be SCALAR of unsigned byte/short/int, got {typ} "
                               f"componentType {comp}", file=self.file, pointer=ip)
            idx = self.acc.raw(ii, ip)[:, 0]  # as the file has them (no int64 copy: 48 MB for 2M triangles)
            restart = int(np.iinfo(idx.dtype).max)
            top = int(idx.max())  # one pass decides both checks
            if top >= v:
                bad = np.flatnonzero(idx.astype(np.int64) >= v)
                k = int(bad[0])
                why = " (the primitive-restart value, which glTF forbids)" if int(idx[k]) == restart else ""
                raise PsdError(f"index {k} is {int(idx[k])}{why}, expected < vertex count {v}; "
                               f"{len(bad)} indices are out of range", file=self.file, pointer=ip)
            if top == restart:
                raise PsdError(f"index buffer holds the primitive-restart value {restart}, which glTF forbids",
                               file=self.file, pointer=ip)
        if mode < MODE_TRIANGLES:
            return np.zeros((0, 3), dtype=np.uint32)
        n = len(idx)
        if mode == MODE_TRIANGLES:
            if n % 3:
                raise PsdError(f"triangle list has {n} indices, not a multiple of 3", file=self.file,
                               pointer=ip if ii is not None else json_pointer(*p))
            tris = idx.reshape(-1, 3)
        elif n < 3:
            tris = np.zeros((0, 3), dtype=np.int64)
        elif mode == MODE_STRIP:  # glTF 2.0 3.7.2.1: p_i = {v_i, v_{i+(1+i%2)}, v_{i+(2-i%2)}}
            i = np.arange(n - 2)
            tris = np.stack([idx[i], idx[i + 1 + i % 2], idx[i + 2 - i % 2]], axis=1)
        else:  # fan: p_i = {v_{i+1}, v_{i+2}, v_0}
            i = np.arange(n - 2)
            tris = np.stack([idx[i + 1], idx[i + 2], np.full(n - 2, idx[0])], axis=1)
        return np.ascontiguousarray(tris, dtype=np.uint32)

    def _targets(self, prim: dict, attrs: dict, v: int, p: tuple, positions: np.ndarray) -> list[MorphTarget]:
        js = self.js
        targets_json = prim.get("targets", [])
        if not isinstance(targets_json, list):
            raise self.error("'targets' must be an array", *p, "targets")
        out = []
        diagonal = None  # of the primitive's positions, when the first POSITION target needs it
        for key in ("POSITION", "NORMAL"):  # their finiteness and ranges in one pass, where they are laid out so
            self.acc.measure_ranges([t.get(key) for t in targets_json if isinstance(t, dict) and key in attrs])
        for t, target in enumerate(targets_json):
            tp = (*p, "targets", t)
            if not isinstance(target, dict):
                raise self.error("morph targets must be objects", *tp)
            deltas = {}
            for key in target:
                ti = js.index(target, key, "accessors", *tp)
                if key not in ("POSITION", "NORMAL"):
                    continue  # TANGENT and others are not used
                if key not in attrs:
                    self.warn("TARGET_ATTRIBUTE_IGNORED", f"morph target {t} has {key} deltas but the primitive has "
                              f"no {key}; ignored", json_pointer(*tp, key))
                    continue
                c = self.acc.count(ti)
                if c != v:
                    raise self.error(f"morph target {t} {key} has {c} elements but POSITION has {v}", *tp, key)
                deltas[key] = self._vec3(ti, json_pointer(*tp, key))
                if key == "POSITION":
                    if diagonal is None:
                        lo, hi = column_extent(positions)
                        diagonal = float(np.linalg.norm(np.asarray(hi, np.float64) - lo))
                    limit = DELTA_LIMIT * diagonal if diagonal > 0 else MAGNITUDE_LIMIT
                    self._check_magnitude(deltas[key], f"morph target {t} POSITION deltas",
                                          json_pointer(*tp, key), limit=limit,
                                          unit=f"scene units ({DELTA_LIMIT:g} x the primitive's size)"
                                          if diagonal > 0 else "scene units", extent=self.acc.value_range(ti))
            position = deltas["POSITION"] if "POSITION" in deltas else np.zeros((v, 3), dtype=np.float32)
            extent = self.acc.value_range(int(target["POSITION"])) if "POSITION" in deltas else (0.0, 0.0)
            out.append(MorphTarget(position=position, normal=deltas.get("NORMAL"),
                                   largest=None if extent is None else max(-extent[0], extent[1])))
        return out

    def _base_color(self, m: int) -> tuple[float, float, float, float]:
        js = self.js
        mat = js.doc["materials"][m]
        pbr = js.obj(mat, "pbrMetallicRoughness", "materials", m)
        if pbr is None:
            return (1.0, 1.0, 1.0, 1.0)
        f = js.numbers(pbr, "baseColorFactor", "materials", m, "pbrMetallicRoughness", length=4)
        return (1.0, 1.0, 1.0, 1.0) if f is None else tuple(float(x) for x in f)  # type: ignore[return-value]

    # ------------------------------------------------------------------ nodes
    def _read_nodes(self, meshes: list[Mesh]) -> list[Node]:
        js = self.js
        nodes_json = js.array("nodes")
        nodes = []
        for i, nj in enumerate(nodes_json):
            p = ("nodes", i)
            self.where = json_pointer(*p)
            node = Node(name=_name(nj, f"node_{i}"))
            node.children = js.index_list(nj, "children", "nodes", *p)
            node.mesh = js.index(nj, "mesh", "meshes", *p)
            node.skin = js.index(nj, "skin", "skins", *p)
            matrix = js.numbers(nj, "matrix", *p, length=16)
            t = js.numbers(nj, "translation", *p, length=3)
            r = js.numbers(nj, "rotation", *p, length=4)
            s = js.numbers(nj, "scale", *p, length=3)
            for key, values in (("matrix", matrix), ("translation", t), ("scale", s)):
                if values is not None:
                    self._check_magnitude(values, f"node {i} {key}", json_pointer(*p, key))
            if r is not None:  # [1e308, 0, 0, 1]: its length overflowed, and "normalised" it became zeros
                self._check_magnitude(r, f"node {i} rotation", json_pointer(*p, "rotation"), unit="",
                                      expected=QUATERNION_EXPECTED)
            if matrix is not None:
                if t is not None or r is not None or s is not None:
                    self.warn("NODE_MATRIX_AND_TRS", f"node {i} has both matrix and TRS; the matrix is used",
                              json_pointer(*p, "matrix"))
                node.matrix = matrix.reshape(4, 4).T.copy()
                if np.any(np.abs(node.matrix[3] - [0.0, 0.0, 0.0, 1.0]) > IBM_ROW_TOLERANCE):
                    raise self.error(f"node {i} matrix last row is {node.matrix[3].tolist()}, expected [0, 0, 0, 1]",
                                     *p, "matrix")
                node.translation, node.rotation, node.scale = decompose_matrix(node.matrix)
            else:
                if t is not None:
                    node.translation = t
                if r is not None:
                    node.rotation = self._unit_quat(r, json_pointer(*p, "rotation"))
                if s is not None:
                    node.scale = s
            scale = np.abs(np.asarray(node.scale, np.float64))
            if scale.min() > 0 and scale.max() > SCALE_RATIO_LIMIT * scale.min():
                self.warn("NODE_SCALE_ANISOTROPIC", f"node {i} scale {[float(x) for x in node.scale]}: its axes differ "
                          f"by {scale.max() / scale.min():.3g}x (a needle or a sheet; an exporter's unit mix-up?)",
                          json_pointer(*p, "matrix" if matrix is not None else "scale"))
            w = js.numbers(nj, "weights", *p)
            if w is not None:
                if node.mesh is None:
                    raise self.error(f"node {i} has morph weights but no mesh", *p, "weights")
                t_count = len(meshes[node.mesh].target_names)
                if len(w) != t_count:
                    raise self.error(f"node {i} has {len(w)} morph weights but mesh {node.mesh} has {t_count} "
                                     "morph targets", *p, "weights")
                node.weights = w
            nodes.append(node)
        self._link_parents(nodes)
        return nodes

    def _unit_quat(self, q: np.ndarray, pointer: str) -> np.ndarray:
        n = float(np.linalg.norm(q))
        if n == 0.0:
            raise PsdError("rotation quaternion is zero, expected unit length", file=self.file, pointer=pointer)
        if abs(n - 1.0) > ROTATION_UNIT_TOLERANCE:
            self.warn("ROTATION_NORMALISED", f"rotation had length {n:.6g}; normalised", pointer)
        return q / n

    def _link_parents(self, nodes: list[Node]) -> None:
        for i, node in enumerate(nodes):
            for k, c in enumerate(node.children):
                if c == i:
                    raise self.error(f"node {i} lists itself as a child", "nodes", i, "children", k)
                if nodes[c].parent != -1:
                    raise self.error(f"node {c} has two parents: node {nodes[c].parent} and node {i}",
                                     "nodes", i, "children", k)
                nodes[c].parent = i
        # With one parent each, a cycle is a parent chain that returns to a node: walk each chain once.
        state = [0] * len(nodes)  # 0 unvisited, 1 on the current chain, 2 known to reach a root
        for start in range(len(nodes)):
            chain = []
            j = start
            while j != -1 and state[j] == 0:
                state[j] = 1
                chain.append(j)
                j = nodes[j].parent
            if j != -1 and state[j] == 1:
                loop = chain[chain.index(j):]
                loop_text = " -> ".join(str(x) for x in reversed(loop + [loop[0]]))
                raise self.error(f"node hierarchy has a cycle: {loop_text}", "nodes", j)
            for x in chain:
                state[x] = 2

    def _read_roots(self, nodes: list[Node]) -> list[int]:
        js = self.js
        scenes = js.array("scenes")
        scene = js.index(js.doc, "scene", "scenes")
        if scene is None and scenes:
            scene = 0
        if scene is None:
            return [i for i, n in enumerate(nodes) if n.parent == -1]
        roots = js.index_list(scenes[scene], "nodes", "nodes", "scenes", scene)
        for k, r in enumerate(roots):
            if nodes[r].parent != -1:
                raise self.error(f"scene {scene} lists node {r} as a root, but it is a child of node "
                                 f"{nodes[r].parent}", "scenes", scene, "nodes", k)
        if len(set(roots)) != len(roots):
            raise self.error(f"scene {scene} lists a node twice", "scenes", scene, "nodes")
        return roots

    # ------------------------------------------------------------------ skins
    def _read_skins(self, nodes: list[Node]) -> list[Skin]:
        js = self.js
        skins = []
        for s, sj in enumerate(js.array("skins")):
            p = ("skins", s)
            self.where = json_pointer(*p)
            joints = js.index_list(sj, "joints", "nodes", *p)
            if not joints:
                raise self.error(f"skin {s} has no joints", *p, "joints")
            seen: dict[int, int] = {}
            for k, j in enumerate(joints):
                if j in seen:
                    raise self.error(f"skin {s} lists node {j} twice (joints {seen[j]} and {k})", *p, "joints", k)
                seen[j] = k
            skeleton = js.index(sj, "skeleton", "nodes", *p)
            ibm = np.broadcast_to(np.eye(4), (len(joints), 4, 4)).copy()
            ii = js.index(sj, "inverseBindMatrices", "accessors", *p)
            ip = json_pointer(*p, "inverseBindMatrices")
            if ii is not None:
                typ, comp, _ = self.acc.describe(ii)
                if typ != "MAT4" or comp != FLOAT:
                    raise PsdError(f"inverse bind matrices accessor {ii} is {typ} componentType {comp}, "
                                   "expected MAT4 of floats", file=self.file, pointer=ip)
                c = self.acc.count(ii)
                if c != len(joints):
                    raise PsdError(f"skin {s} has {len(joints)} joints but {c} inverse bind matrices",
                                   file=self.file, pointer=ip)
                if not self.acc.has_data(ii):
                    self.warn("IBM_NO_DATA", f"inverse bind matrices accessor {ii} has no data (all zeros); "
                              "identity used", ip)
                else:
                    ibm = self.acc.floats(ii, ip).reshape(-1, 4, 4).transpose(0, 2, 1).copy()
                    self._check_magnitude(ibm, f"inverse bind matrices accessor {ii}", ip)
                    bad = np.flatnonzero(np.any(np.abs(ibm[:, 3] - [0.0, 0.0, 0.0, 1.0]) > IBM_ROW_TOLERANCE,
                                                axis=1))
                    if len(bad):
                        j = int(bad[0])
                        raise PsdError(f"inverse bind matrix {j} of skin {s} has last row {ibm[j, 3].tolist()}, "
                                       "expected [0, 0, 0, 1]", file=self.file, pointer=ip)
            self._check_common_root(s, joints, nodes, skeleton)
            skins.append(Skin(name=_name(sj, f"skin_{s}"), joints=joints, inverse_bind_matrices=ibm,
                              skeleton=skeleton))
        return skins

    def _check_common_root(self, s: int, joints: list[int], nodes: list[Node], skeleton: int | None) -> None:
        def root(j: int) -> int:
            while nodes[j].parent != -1:  # parents were checked acyclic
                j = nodes[j].parent
            return j

        roots = {root(j) for j in joints}
        if len(roots) > 1:
            self.warn("SKIN_NO_COMMON_ROOT", f"joints of skin {s} belong to {len(roots)} separate hierarchies "
                      f"(roots {sorted(roots)[:8]})", json_pointer("skins", s, "joints"))
        if skeleton is not None:
            for j in joints:
                k = j
                while k != -1 and k != skeleton:
                    k = nodes[k].parent
                if k == -1:
                    self.warn("SKIN_SKELETON_NOT_ANCESTOR", f"skin {s} skeleton node {skeleton} is not an ancestor "
                              f"of joint node {j}; skeleton is informative only", json_pointer("skins", s, "skeleton"))
                    break

    def _check_skinned_nodes(self, nodes: list[Node], meshes: list[Mesh], skins: list[Skin]) -> None:
        for i, node in enumerate(nodes):
            if node.mesh is None:
                if node.skin is not None:
                    self.warn("NODE_SKIN_IGNORED", f"node {i} has a skin but no mesh", json_pointer("nodes", i, "skin"))
                continue
            mesh = meshes[node.mesh]
            skinned = [k for k, pr in enumerate(mesh.primitives) if pr.joints is not None]
            if node.skin is None:
                if skinned:
                    self.warn("SKINNED_MESH_WITHOUT_SKIN", f"node {i} uses skinned mesh {node.mesh} without a skin; "
                              "drawn unskinned", json_pointer("nodes", i))
                continue
            if not skinned:
                self.warn("NODE_SKIN_IGNORED", f"node {i} has skin {node.skin} but mesh {node.mesh} has no "
                          "JOINTS_0/WEIGHTS_0", json_pointer("nodes", i, "skin"))
                continue
            n_joints = len(skins[node.skin].joints)
            for k in skinned:
                pr = mesh.primitives[k]
                bad = np.argwhere(pr.joints >= n_joints)
                if len(bad):
                    vtx, slot = (int(x) for x in bad[0])
                    raise self.error(f"vertex {vtx} of mesh {node.mesh} primitive {k} uses joint {int(pr.joints[vtx, slot])}"
                                     f", but skin {node.skin} (used by node {i}) has {n_joints} joints; "
                                     f"{len(np.unique(bad[:, 0]))} vertices are out of range",
                                     "meshes", node.mesh, "primitives", k, "attributes", f"JOINTS_{slot // 4}")

    # ------------------------------------------------------------------ animations
    def _read_animations(self, nodes: list[Node], meshes: list[Mesh]) -> list[Animation]:
        js = self.js
        out = []
        root_extras = js.doc.get("extras") if isinstance(js.doc.get("extras"), dict) else {}
        rig = "psd" in root_extras or "psd" in _default_scene_extras(js.doc)[1]
        for a, aj in enumerate(js.array("animations")):
            p = ("animations", a)
            self.where = json_pointer(*p)
            samplers = aj.get("samplers", [])
            channels_json = aj.get("channels", [])
            if not isinstance(samplers, list) or not isinstance(channels_json, list):
                raise self.error("animation samplers and channels must be arrays", *p)
            channels = []
            for c, cj in enumerate(channels_json):
                cp = (*p, "channels", c)
                self.where = json_pointer(*cp)
                if not isinstance(cj, dict):
                    raise self.error("channels must be objects", *cp)
                si = js.int(cj, "sampler", *cp, required=True)
                if si >= len(samplers) or not isinstance(samplers[si], dict):
                    raise self.error(f"channel {c} refers to sampler {si}, which does not exist (the animation has "
                                     f"{len(samplers)})", *cp, "sampler")
                target = js.obj(cj, "target", *cp, required=True)
                tp = (*cp, "target")
                path = js.str(target, "path", *tp, required=True)
                node = js.index(target, "node", "nodes", *tp)
                if node is None or path not in (*_TARGET_PATHS, "weights"):
                    self.warn("CHANNEL_IGNORED", f"channel {c} targets {path!r} of "
                              f"{'no node' if node is None else f'node {node}'}; ignored", json_pointer(*tp))
                    continue
                if rig:  # psd export's baked helper channels: psd adds the offsets itself (docs/export.md)
                    si = _unbaked_sampler(cj, si, samplers)
                    if si is None:
                        continue
                channel = self._channel(samplers[si], (*p, "samplers", si), node, path, nodes, meshes, tp)
                if channel is not None:
                    channels.append(channel)
            out.append(Animation(name=_name(aj, f"animation_{a}"), channels=channels))
        return out

    def _channel(self, sj: dict, sp: tuple, node: int, path: str, nodes: list[Node], meshes: list[Mesh],
                 tp: tuple) -> Channel | None:
        js = self.js
        interp = js.str(sj, "interpolation", *sp, default="LINEAR", choices=_INTERPOLATIONS)
        ii = js.index(sj, "input", "accessors", *sp, required=True)
        oi = js.index(sj, "output", "accessors", *sp, required=True)
        ipp, opp = json_pointer(*sp, "input"), json_pointer(*sp, "output")
        typ, comp, _ = self.acc.describe(ii)
        if typ != "SCALAR" or comp != FLOAT:
            raise PsdError(f"sampler input accessor {ii} is {typ} componentType {comp}, expected SCALAR floats",
                           file=self.file, pointer=ipp)
        if path == "weights":
            mesh = nodes[node].mesh
            t = len(meshes[mesh].target_names) if mesh is not None else 0
            if t == 0:
                raise PsdError(f"channel animates morph weights of node {node}, which has no morph targets",
                               file=self.file, pointer=json_pointer(*tp))
            want_type, width = "SCALAR", t
        else:
            width = _TARGET_PATHS[path]
            want_type = f"VEC{width}"
        otyp, ocomp, onorm = self.acc.describe(oi)
        if otyp != want_type or not (ocomp == FLOAT or onorm):
            raise PsdError(f"sampler output accessor {oi} is {otyp} componentType {ocomp}, expected {want_type} "
                           f"floats (or normalized integers) for {path}", file=self.file, pointer=opp)
        if not self.acc.has_data(ii):
            self.warn("CHANNEL_IGNORED", f"sampler input accessor {ii} has no data (no bufferView: all zeros); "
                      "channel ignored", ipp)
            return None
        times = self.acc.floats(ii, ipp)[:, 0]
        self._check_magnitude(times, f"sampler input accessor {ii} (keyframe times)", ipp, unit="seconds",
                              expected="a clip's length")
        if times[0] < 0:
            raise PsdError(f"keyframe time 0 is {times[0]}, expected >= 0", file=self.file, pointer=ipp)
        step = np.diff(times)
        if np.any(step <= 0):
            k = int(np.flatnonzero(step <= 0)[0]) + 1
            raise PsdError(f"keyframe time {k} is {times[k]} after {times[k - 1]}, expected strictly increasing",
                           file=self.file, pointer=ipp)
        keys = len(times) * (3 if interp == "CUBICSPLINE" else 1)
        values = self.acc.floats(oi, opp)
        if values.size != keys * width:
            raise PsdError(f"sampler output has {values.size // width} values of width {width} but {len(times)} "
                           f"keyframes need {keys}" + (" (CUBICSPLINE: 3 per key)" if interp == "CUBICSPLINE" else ""),
                           file=self.file, pointer=opp)
        values = values.reshape(keys, width).copy()
        if path in ("translation", "scale"):
            self._check_magnitude(values, f"sampler output accessor {oi} ({path})", opp)
        if path == "rotation":
            self._check_magnitude(values, f"sampler output accessor {oi} (rotation)", opp, unit="",
                                  expected=QUATERNION_EXPECTED)
        if path == "rotation":
            rows = np.arange(1, keys, 3) if interp == "CUBICSPLINE" else np.arange(keys)
            norms = np.linalg.norm(values[rows], axis=1)
            if np.any(norms == 0):
                k = int(rows[np.flatnonzero(norms == 0)[0]])
                raise PsdError(f"rotation value {k} is a zero quaternion", file=self.file, pointer=opp)
            values[rows] /= norms[:, None]
        return Channel(node=node, path=path, interpolation=interp, times=times.copy(), values=values)


# ---------------------------------------------------------------------- helpers
def _any_off_unit(normals: np.ndarray) -> bool:
    """Whether any normal's length, in float64, is off 1 by more than 1e-3 (as :func:`_off_unit`), a chunk of
    :data:`VERTEX_CHUNK` at a time through buffers made once: each chunk's float64 temporaries were fresh pages
    (11,000 page faults for 1M normals), and ``np.linalg.norm``'s axis-1 sum of 3 is 3x slower than the einsum."""
    m = min(len(normals), VERTEX_CHUNK)
    x = np.empty((m, 3), np.float64)
    length = np.empty(m, np.float64)
    for a in range(0, len(normals), VERTEX_CHUNK):
        chunk = normals[a:a + VERTEX_CHUNK]
        k = len(chunk)
        x[:k] = chunk
        np.einsum("ij,ij->i", x[:k], x[:k], out=length[:k])
        np.sqrt(length[:k], out=length[:k])
        length[:k] -= 1.0
        np.abs(length[:k], out=length[:k])
        if (length[:k] > 1e-3).any():
            return True
    return False


def _off_unit(length: np.ndarray) -> np.ndarray:
    """Which normals, by their lengths, are off 1 by more than 1e-3."""
    return np.abs(length - 1.0) > 1e-3


def _weights_float64(raw: np.ndarray, component: int) -> np.ndarray:
    """Skin weights as float64: a FLOAT accessor's values, or normalized integers by the glTF formulas."""
    return raw.astype(np.float64) if component == FLOAT else dequantize(raw, component)


def _name(obj: dict, default: str) -> str:
    name = obj.get("name")
    return name if isinstance(name, str) else default


def _unbaked_sampler(channel: dict, sampler: int, samplers: list) -> int | None:
    """The sampler psd plays for a channel of a rig: a helper-joint channel that ``psd export`` baked (marked
    ``extras.psd_baked.kind == "helper"``) holds the animation with the helper offsets already applied, and psd
    applies them itself, so it plays the joint's own sampler the mark names (``original``), or none (the joint at
    rest) where the joint had no channel. Every other channel plays its own sampler."""
    extras = channel.get("extras")
    mark = extras.get("psd_baked") if isinstance(extras, dict) else None
    if not isinstance(mark, dict) or mark.get("kind") != "helper":
        return sampler
    original = mark.get("original")
    if isinstance(original, int) and not isinstance(original, bool) and 0 <= original < len(samplers) \
            and isinstance(samplers[original], dict):
        return original
    return None


def _default_scene_extras(doc: dict) -> tuple[int, dict]:
    """The default scene's index and its ``extras`` object ({} when absent or not an object)."""
    scenes = doc.get("scenes")
    index = doc.get("scene", 0)
    if not isinstance(scenes, list) or isinstance(index, bool) or not isinstance(index, int) \
            or not 0 <= index < len(scenes) or not isinstance(scenes[index], dict):
        return 0, {}
    extras = scenes[index].get("extras", {})
    return index, extras if isinstance(extras, dict) else {}
