"""The two programs ``psd bench``'s end-to-end table runs, each in a process of its own so that start-up, imports and
the file read are counted as a user meets them:

    python -m viewer.commands.bench_processes ours RIG POSE_JSON OUT.npy    # psd pose, as the command line runs it
    python -m viewer.commands.bench_processes peer RIG POSE_JSON OUT.npy    # load + scipy RBFInterpolator + LBS
    python -m viewer.commands.bench_processes read RIG POSE_JSON OUT.npy    # read it as cat does, one numpy pass
    python -m viewer.commands.bench_processes floor RIG POSE_JSON OUT.npy   # map it, one numpy pass over it

Each prints one JSON line: ``seconds`` (from the process's first line to the written result) and
``peak_rss_bytes``.
"""

import time

_T0 = time.perf_counter()  # before any import of ours: a user's process pays for them too

import json  # noqa: E402
import sys  # noqa: E402


def peak_rss() -> int:
    """The process's peak resident memory, bytes (``VmHWM``; ``ru_maxrss`` where /proc is not there)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def ours(path: str, pose: dict, out: str) -> dict:
    """``psd pose RIG --pose ... --vertices OUT`` through the command line's own entry point."""
    from viewer.commands.main import main

    code = main(["pose", path, *sum((["--pose", f"{k}={v}"] for k, v in pose.items()), []), "--vertices", out])
    return {"code": code}


def peer(path: str, pose: dict, out: str) -> dict:
    """The same pose through scipy: load the rig, build ``RBFInterpolator`` over the examples' deltas (Gaussian, the
    rig's sigma, the default pose as an example of zero), call it once, skin the result (LBS, float64)."""
    import numpy as np
    from scipy.interpolate import RBFInterpolator

    from viewer.core import skeleton
    from viewer.io.rigs import load_rig

    rig = load_rig(path)
    ps = rig.pose_space
    centers = ps.example_centers()
    n, v = len(centers), rig.vertex_count
    values = np.zeros((n + 1, 3 * v))
    for k, e in enumerate(ps.examples):
        values[k + 1] = rig.geometry.targets[e.target].reshape(-1)
    centers = np.vstack([np.zeros((1, centers.shape[1])), centers])
    sigma = float(ps.solver.sigma)
    interp = RBFInterpolator(centers, values, kernel="gaussian", epsilon=1.0 / (2.0 ** 0.5 * sigma), degree=-1)
    d = interp(ps.normalise(pose)[None])[0].reshape(v, 3)
    rest = rig.geometry.positions.astype(np.float64) + d
    node_pose, _ = rig.node_pose(pose)
    world = skeleton.world_matrices(rig.scene, skeleton.local_matrices(rig.scene, node_pose))
    bones = skeleton.skin_joint_matrices(rig.scene, rig.skin_index, world)
    g = rig.geometry
    m = np.einsum("vk,vkij->vij", g.weights.astype(np.float64), bones[g.joints.astype(np.int64)])
    p = np.einsum("vij,vj->vi", m[:, :3, :3], rest) + m[:, :3, 3]
    np.save(out, p)
    return {}


def floor(path: str, pose: dict, out: str) -> dict:
    """The read floor: the file's bytes in memory and one numpy pass over them (their sum as 64-bit words), the
    fastest way there is to have read it (mapped, its pages mapped in one go where the system can, as the loader
    maps a large file); writes nothing. What ``psd pose`` must do at least, besides deforming."""
    import mmap

    import numpy as np

    with open(path, "rb") as fh:
        if hasattr(mmap, "MAP_POPULATE"):
            data = mmap.mmap(fh.fileno(), 0, flags=mmap.MAP_SHARED | mmap.MAP_POPULATE, prot=mmap.PROT_READ)
        else:
            data = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
    words = np.frombuffer(data, np.uint64, count=len(data) // 8)
    return {"sum": int(words.sum()) & 0xFFFF}


#: Bytes per read of :func:`read`: what GNU cat reads at a time.
READ_BYTES = 1 << 17


def read(path: str, pose: dict, out: str) -> dict:
    """The read floor as issue 19 words it, "reading the file and making one pass over it" (there: ``cat`` of
    the file, then one numpy pass over its bytes): the file read the way ``cat`` reads it, into one buffer again
    and again, and each buffer's bytes summed as 64-bit words while it is in cache; writes nothing. Slower than
    :func:`floor` by the copy into the buffer that a mapping does not make."""
    import numpy as np

    buffer = np.empty(READ_BYTES // 8, np.uint64)
    view = memoryview(buffer).cast("B")
    total = 0
    with open(path, "rb", buffering=0) as fh:
        while n := fh.readinto(view):
            total += int(buffer[:n // 8].sum())
    return {"sum": total & 0xFFFF}


PROGRAMS = {"ours": ours, "peer": peer, "read": read, "floor": floor}


def main(argv: list[str]) -> None:
    which, path, pose, out = argv
    result = PROGRAMS[which](path, json.loads(pose), out)
    print(json.dumps({**result, "seconds": time.perf_counter() - _T0, "peak_rss_bytes": peak_rss()}))


if __name__ == "__main__":
    main(sys.argv[1:])
