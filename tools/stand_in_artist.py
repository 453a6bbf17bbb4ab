"""The artist, scripted: read an OBJ exported by ``psd pose --obj``, push the vertices near a point along a
direction with a smooth falloff (a sculpting brush stroke), write the OBJ back with its faces and vertex order.

    python tools/stand_in_artist.py posed.obj sculpt.obj --at X,Y,Z --radius R --push DX,DY,DZ

Used by the README's rigger workflow (``tools/rigger_workflow.sh``) in place of Blender or ZBrush.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from viewer.commands.arguments import parse_triple  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("source")
    p.add_argument("out")
    p.add_argument("--at", required=True, help="the stroke's centre X,Y,Z (world units)")
    p.add_argument("--radius", type=float, required=True, help="its falloff radius (world units)")
    p.add_argument("--push", required=True, help="the displacement DX,DY,DZ at the centre")
    a = p.parse_args(argv)
    centre, push = np.array(parse_triple(a.at, "--at")), np.array(parse_triple(a.push, "--push"))
    lines = Path(a.source).read_text().splitlines()
    out = []
    for line in lines:
        if line.startswith("v "):
            v = np.array([float(x) for x in line.split()[1:4]])
            w = np.exp(-((v - centre) ** 2).sum() / a.radius ** 2)
            v = v + w * push
            line = f"v {v[0]:.9g} {v[1]:.9g} {v[2]:.9g}"
        out.append(line)
    Path(a.out).write_text("\n".join(out) + "\n")
    print(f"wrote {a.out}: a stroke of {np.linalg.norm(push):.3g} at {a.at}, radius {a.radius:g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
