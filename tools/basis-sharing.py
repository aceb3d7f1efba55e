"""Would a basis shared by all clusters make the per-cluster bases cheaper? (issue 3, pcow)

An experiment, not part of the codec: clusters the trajectories (k-means, L1, medians), takes
each cluster's PCA down to the equation-3 error THRESHOLD, then asks how much a global basis G
(the top g directions of all clusters' bases weighted by their coefficients' RMS) would save if
each basis vector were coded as its projection on G plus a residual. The saving is estimated as
half the log2 of the energy ratio of the best order-1/order-2 temporal residuals (what the basis
coder codes), per sample; the cost is G's own samples and g coefficients per basis vector.

    tools/venv/bin/python tools/basis-sharing.py ../shared/data/pcow/pcow.glb 12 0.0028

Prints the number of basis vectors, samples and coefficients, then per g the estimated saving
beside the extra values. The figures are in docs/codec-experiments.md.
"""

import json
import struct
import sys

import numpy as np


def load(path):
    """Frames (F × V × 3, float64) and triangles of mesh 0's first primitive: POSITION plus each morph target."""
    b = open(path, "rb").read()
    if b[:4] != b"glTF":
        sys.exit(f"{path}: not a GLB file")
    json_len = struct.unpack("<I", b[12:16])[0]
    doc = json.loads(b[20 : 20 + json_len])
    blob = b[20 + json_len + 8 :]

    def accessor(i):
        a = doc["accessors"][i]
        view = doc["bufferViews"][a["bufferView"]]
        comps = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[a["type"]]
        dtype = {5126: np.float32, 5125: np.uint32, 5123: np.uint16}[a["componentType"]]
        offset = view.get("byteOffset", 0) + a.get("byteOffset", 0)
        return np.frombuffer(blob, dtype=dtype, count=a["count"] * comps, offset=offset).reshape(a["count"], comps)

    prim = doc["meshes"][0]["primitives"][0]
    base = accessor(prim["attributes"]["POSITION"]).astype(np.float64)
    frames = np.array([base + accessor(t["POSITION"]) for t in prim["targets"]])
    return frames, accessor(prim["indices"]).reshape(-1, 3)


def kmeans_l1(x, k, iterations=30, seed=1):
    rng = np.random.default_rng(seed)
    centres = x[rng.choice(len(x), k, replace=False)]
    for _ in range(iterations):
        labels = np.concatenate([np.abs(c[:, None, :] - centres[None]).sum(2).argmin(1) for c in np.array_split(x, max(1, len(x) // 512))])
        centres = np.array([np.median(x[labels == j], 0) if (labels == j).any() else centres[j] for j in range(k)])
    return labels


def temporal_residual_energy(v, frames):
    x = v.reshape(frames, 3)
    order1 = np.sum((x[1:] - x[:-1]) ** 2) + np.sum(x[0] ** 2)
    order2 = np.sum((x[2:] - 2 * x[1:-1] + x[:-2]) ** 2) + np.sum((x[1] - x[0]) ** 2) + np.sum(x[0] ** 2)
    return min(order1, order2)


def main():
    path, k, threshold = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    frames, triangles = load(path)
    f, v = frames.shape[0], frames.shape[1]
    x = frames.transpose(1, 0, 2).reshape(v, 3 * f)
    edges = np.unique(np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), 1), axis=0)
    edge_length = np.mean(np.linalg.norm(frames[:, edges[:, 0]] - frames[:, edges[:, 1]], axis=2))
    labels = kmeans_l1(x, k)
    bases = []
    for j in range(k):
        y = x[labels == j]
        s = y - y.mean(0)
        _, sv, vt = np.linalg.svd(s, full_matrices=False)
        n = 0
        while n < len(sv):
            r = s - (s @ vt[:n].T) @ vt[:n]
            if np.linalg.norm(r.reshape(len(y), f, 3), axis=2).mean() / edge_length <= threshold:
                break
            n += 1
        bases.append((vt[:n].T, sv[:n] / np.sqrt(len(y)), len(y)))
    total = sum(b.shape[1] for b, _, _ in bases)
    print(f"{path}: V {v}, F {f}, K {k}: {total} basis vectors, {total * 3 * f} samples, {sum(b.shape[1] * n for b, _, n in bases)} coefficients")
    weighted = np.concatenate([b * rms for b, rms, _ in bases], 1)
    u, _, _ = np.linalg.svd(weighted, full_matrices=False)
    for g in (10, 20, 40, 80):
        shared = u[:, :g]
        saved = 0.0
        for b, _, _ in bases:
            for col in b.T:
                before = temporal_residual_energy(col, f)
                after = temporal_residual_energy(col - shared @ (shared.T @ col), f)
                if after < before:
                    saved += 0.5 * np.log2(before / max(after, 1e-300)) * 3 * f
        print(f"g = {g}: about {saved / 8 / 1024:.1f} KiB fewer basis bits, for {g * 3 * f} more samples (G) and {g * total} coefficients")


if __name__ == "__main__":
    main()
