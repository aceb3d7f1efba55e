"""Two other representations of pcow's trajectories, estimated before building either (issue 3).

An experiment, not part of the codec. Clusters the trajectories as tools/basis-sharing.py does
(k-means, L1, medians), then estimates the bytes each representation needs for an equation-3
error, at BASIS_BITS bits per basis sample and COEFFICIENT_BITS per coefficient (what the
rate-controlled pcow stream spends: about 4.5 and 7):

- "trajectory" is the codec's: one basis of 3F-sample trajectories per cluster, one coefficient
  per vertex and vector; "separable" gives x, y and z their own rows over one basis of F-sample
  vectors (a third of the basis samples per vector, three coefficients per vertex). Vectors are
  added where they take the most error off per bit, across clusters.
- "hybrid": N vectors per cluster, then each vertex-frame's residual quantised with the step that
  meets the error, its bytes estimated by the zeroth-order entropy of the quantised values (or of
  their differences in time, whichever is smaller).

    tools/venv/bin/python tools/representation-estimates.py ../shared/data/pcow/pcow.glb 12

The figures are in docs/codec-experiments.md.
"""

import importlib.util
import pathlib
import sys

import numpy as np

BASIS_BITS, COEFFICIENT_BITS = 4.5, 7.0
ERRORS = [0.005, 0.004, 0.0035, 0.003, 0.0028, 0.0025, 0.002]

spec = importlib.util.spec_from_file_location("basis_sharing", pathlib.Path(__file__).with_name("basis-sharing.py"))
basis_sharing = importlib.util.module_from_spec(spec)
spec.loader.exec_module(basis_sharing)


def error_curve(rows, frames, separable, most):
    """Summed vertex errors (Euclidean, over vertex-frames) with 0, 1, … vectors of one cluster."""
    if separable:
        z = rows.reshape(len(rows), frames, 3).transpose(0, 2, 1)
        s = (z - z.mean(0, keepdims=True)).reshape(-1, frames)
    else:
        s = rows - rows.mean(0)
    _, sv, vt = np.linalg.svd(s, full_matrices=False)
    out = []
    for n in range(min(len(sv), most) + 1):
        r = s - (s @ vt[:n].T) @ vt[:n]
        r = r.reshape(len(rows), 3, frames).transpose(0, 2, 1) if separable else r.reshape(len(rows), frames, 3)
        out.append(np.linalg.norm(r, axis=2).sum())
    return out


def equal_slope(curves, costs, total, edge_length):
    """(error, bytes, vectors) as vectors are added where they take the most error off per bit."""
    taken = [0] * len(curves)
    error = sum(c[0] for c in curves)
    bits = 0.0
    points = []
    while error / total / edge_length > min(ERRORS):
        gains = [((c[n] - c[n + 1]) / cost, j) for j, (c, n, cost) in enumerate(zip(curves, taken, costs)) if n + 1 < len(c)]
        if not gains:
            break
        _, j = max(gains)
        error -= curves[j][taken[j]] - curves[j][taken[j] + 1]
        taken[j] += 1
        bits += costs[j]
        points.append((error / total / edge_length, bits / 8, sum(taken)))
    return points


def entropy_bits(q):
    _, counts = np.unique(q, return_counts=True)
    return -(counts * np.log2(counts / counts.sum())).sum()


def main():
    path, k = sys.argv[1], int(sys.argv[2])
    frames, triangles = basis_sharing.load(path)
    f, v = frames.shape[0], frames.shape[1]
    x = frames.transpose(1, 0, 2).reshape(v, 3 * f)
    edges = np.unique(np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), 1), axis=0)
    edge_length = np.mean(np.linalg.norm(frames[:, edges[:, 0]] - frames[:, edges[:, 1]], axis=2))
    labels = basis_sharing.kmeans_l1(x, k)
    members = [x[labels == j] for j in range(k)]
    print(f"{path}: {f} frames, {v} vertices, K {k}")

    print("equation-3 error | trajectory bytes (vectors) | separable bytes (vectors)")
    results = {}
    for separable, per_vector, coefficients in [(False, 3 * f, 1), (True, f, 3)]:
        curves = [error_curve(m, f, separable, 120 if separable else 80) for m in members]
        costs = [per_vector * BASIS_BITS + len(m) * coefficients * COEFFICIENT_BITS for m in members]
        results[separable] = equal_slope(curves, costs, v * f, edge_length)
    for target in ERRORS:
        row = [f"{target}"]
        for separable in (False, True):
            p = next((p for p in results[separable] if p[0] <= target), None)
            row.append(f"{p[1]:,.0f} ({p[2]})" if p else "-")
        print(" | ".join(row))

    target = 0.0028
    print(f"hybrid at error {target}: vectors per cluster | basis and coefficients | residual | total (bytes)")
    decompositions = []
    for m in members:
        s = m - m.mean(0)
        _, _, vt = np.linalg.svd(s, full_matrices=False)
        decompositions.append((s, vt))
    for per_cluster in [4, 8, 12, 16, 20, 24, 29]:
        residual = np.zeros_like(x)
        bits = 0.0
        for j, (s, vt) in enumerate(decompositions):
            n = min(per_cluster, len(vt))
            residual[labels == j] = s - (s @ vt[:n].T) @ vt[:n]
            bits += n * (3 * f * BASIS_BITS + len(s) * COEFFICIENT_BITS)
        r = residual.reshape(v, f, 3)
        lo, hi = 1e-6, 1.0
        for _ in range(40):
            step = (lo * hi) ** 0.5
            error = np.linalg.norm(r - np.round(r / step) * step, axis=2).mean() / edge_length
            lo, hi = (lo, step) if error > target else (step, hi)
        q = np.round(r / lo).astype(np.int64)
        residual_bits = min(entropy_bits(q.ravel()), entropy_bits(np.diff(q, axis=1, prepend=0).ravel()))
        print(f"{per_cluster} | {bits / 8:,.0f} | {residual_bits / 8:,.0f} | {(bits + residual_bits) / 8:,.0f}")


if __name__ == "__main__":
    main()
