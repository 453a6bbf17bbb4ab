"""``psd joints``: the node tree a rigger picks joints from."""

from __future__ import annotations

import numpy as np

from viewer.authoring.document import read_scene


def joints_text(path) -> str:
    """``psd joints``: the node tree, each joint with index, name, parent, skins, rest rotation (quaternion and XYZ
    Euler degrees, the ``--joint`` convention) and world position."""
    from scipy.spatial.transform import Rotation

    from viewer.core import skeleton

    scene = read_scene(path)
    world = skeleton.world_matrices(scene, skeleton.local_matrices(scene))
    skins_of: dict[int, list[int]] = {}
    for s, skin in enumerate(scene.skins):
        for j in skin.joints:
            skins_of.setdefault(j, []).append(s)
    lines = [f"file: {scene.source}", f"{len(scene.nodes)} nodes, {len(skins_of)} joints in {len(scene.skins)} "
             f"skin(s); rotations: quaternion (x, y, z, w) and XYZ Euler degrees (X applied first: q = qz qy qx, as "
             "--joint)"]

    for i, depth, p in skeleton.tree_rows(scene):
        node = scene.nodes[i]
        q = np.asarray(node.rotation, np.float64)
        euler = Rotation.from_quat(q).as_euler("xyz", degrees=True) if np.linalg.norm(q) > 0 else np.zeros(3)
        pos = world[i][:3, 3]
        kind = f"joint of skin {','.join(map(str, skins_of[i]))}" if i in skins_of else \
            ("mesh" if node.mesh is not None else "node")
        lines.append(f"{'  ' * depth}[{i}] {node.name or '(unnamed)'}  {kind}  parent {p if p >= 0 else '-'}  "
                     f"rotation ({', '.join(f'{x:.4g}' for x in q)}) = XYZ ({', '.join(f'{x:.4g}' for x in euler)})"
                     f" deg  world ({', '.join(f'{x:.4g}' for x in pos)})")
    return "\n".join(lines)

