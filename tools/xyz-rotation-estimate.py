"""Each basis vector's x, y and z tracks rotated by their own 3 × 3 principal axes before the
basis coder's temporal prediction, estimated before building it (issue 3).

An experiment, not part of the codec. Clusters the trajectories as tools/basis-sharing.py does,
takes the first N vectors of each cluster's PCA, quantises each vector with a step of the
rate–distortion rule's shape (SCALE / the RMS of its coefficients), and compares the zeroth-order
entropy of the order-1 or order-2 residuals (whichever is smaller per track, pooled over the
vectors) with and without the rotation. A rotation is orthogonal, so the squared error at a step
is the same either way; it would cost three angles per vector, not counted.

    tools/venv/bin/python tools/xyz-rotation-estimate.py ../shared/data/pcow/pcow.glb 12 25 0.002 0.0005 0.0002

The axes are those of the tracks' differences in time; those of the tracks themselves gave +0.6%
at 3.75 bits a sample. The figures are in docs/codec-experiments.md.
"""
import importlib.util, pathlib, sys
import numpy as np
spec = importlib.util.spec_from_file_location("bs", pathlib.Path(__file__).with_name("basis-sharing.py"))
bs = importlib.util.module_from_spec(spec); spec.loader.exec_module(bs)

def entropy(ints):
    _, c = np.unique(ints, return_counts=True); p = c / c.sum()
    return -(p * np.log2(p)).sum() * len(ints)

def residual(track, order):
    q = track
    if order == 1: return np.diff(q, prepend=0)
    r = q.copy(); r[1:] -= q[:-1]; r[2:] -= (q[1:-1] - q[:-2]); return r

path, k, nvec = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
frames, tri = bs.load(path)
f, v = frames.shape[0], frames.shape[1]
x = frames.transpose(1, 0, 2).reshape(v, 3 * f)
labels = bs.kmeans_l1(x, k)
for scale in [float(s) for s in sys.argv[4:]]:
    tot = {False: 0.0, True: 0.0}; samples = 0
    for j in range(k):
        m = x[labels == j]; s = m - m.mean(0)
        u, sv, vt = np.linalg.svd(s, full_matrices=False)
        n = min(nvec, len(sv))
        for rot in (False, True):
            ints = []
            for i in range(n):
                e = vt[i].reshape(f, 3)           # tracks x, y, z over frames
                if rot:
                    w, r = np.linalg.eigh(np.cov(np.diff(e, axis=0).T))
                    e = e @ r
                # step: the rd rule's shape, delta / coefficient rms (sv / sqrt(n_c))
                step = scale / (sv[i] / np.sqrt(len(m)))
                q = np.round(e / step).astype(np.int64)
                for c in range(3):
                    r1, r2 = residual(q[:, c], 1), residual(q[:, c], 2)
                    ints.append(r1 if np.abs(r1).sum() <= np.abs(r2).sum() else r2)
            ints = np.concatenate(ints)
            tot[rot] += entropy(ints) / 8
            if not rot: samples += len(ints)
    print(f"scale {scale}: not rotated {tot[False]:,.0f} B ({8*tot[False]/samples:.2f} bits/sample), rotated {tot[True]:,.0f} B ({100*(tot[True]/tot[False]-1):+.1f}%)")
