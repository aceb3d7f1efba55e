#!/usr/bin/env python3
"""Independent decoder of a Coddyac 1.0, 1.1 or 1.2 stream, written from Appendix A of the README only.

Usage: peek.py FILE.glb|STREAM.cdyc [--positions OUT.json] [--compare DECODED.glb]
Decodes the first stream of the first primitive that carries the extension and prints the
container, HEAD, the first CONN elements, triangle/vertex counts, basis sizes; with
--positions it also writes the decoded frames (input layout) and triangles as JSON, so they
can be compared with `coddyac decode --deblock off`; --compare does that comparison itself
against such a decoded file (one primitive, one clip; exit code 1 when they differ). It reads
DBLK (signalled deblocking) but does not deblock. Pure Python (slow, for small files).
"""
import json, math, struct, sys

EXT = "CODDYAC_mesh_animation_compression"
NONE = None


class RD:  # A.2
    def __init__(s, d):
        s.d, s.p, s.range, s.code, s.overrun = d, 0, 0xFFFFFFFF, 0, False
        for _ in range(5):
            s.code = ((s.code << 8) | s.nb()) & 0xFFFFFFFF

    def nb(s):
        if s.p < len(s.d):
            s.p += 1
            return s.d[s.p - 1]
        s.overrun = True
        return 0

    def norm(s):
        while s.range < (1 << 24):
            s.range = (s.range << 8) & 0xFFFFFFFF
            s.code = ((s.code << 8) | s.nb()) & 0xFFFFFFFF

    def bit(s, m, i=0):
        bound = (s.range >> 12) * m[i]
        if s.code < bound:
            s.range = bound; m[i] += (4096 - m[i]) >> 5; b = 0
        else:
            s.code -= bound; s.range -= bound; m[i] -= m[i] >> 5; b = 1
        s.norm()
        return b

    def direct(s, n):
        v = 0
        for _ in range(n):
            s.range >>= 1
            b = 1 if s.code >= s.range else 0
            if b:
                s.code -= s.range
            v = (v << 1) | b
            s.norm()
        return v


def Bit():
    return [2048]


class Sym:  # A.3
    def __init__(s, bits):
        s.bits, s.n = bits, [2048] * (1 << bits)

    def dec(s, rd):
        n = 1
        for _ in range(s.bits):
            n = (n << 1) | rd.bit(s.n, n)
        return n - (1 << s.bits)


class Int:  # A.3
    def __init__(s):
        s.len, s.man, s.sign = Sym(6), [2048] * 256, [2048]

    def u(s, rd):
        k = s.len.dec(rd) + 1
        if k > 33:
            raise ValueError("bad length")
        x, n = 1, 1
        for _ in range(min(k - 1, 2)):
            b = rd.bit(s.man, 4 * k + n); n = (n << 1) | b; x = (x << 1) | b
        d = k - 1 - min(k - 1, 2)
        if d > 0:
            x = (x << d) | rd.direct(d)
        if x - 1 > 0xFFFFFFFF:
            raise ValueError("too large")
        return x - 1

    def s(self, rd):
        a = self.u(rd)
        if a == 0:
            return 0
        v = -a if rd.bit(self.sign) else a
        if not -(1 << 31) <= v < (1 << 31):
            raise ValueError("i32")
        return v


def wrap32(x):
    return (x + (1 << 31)) % (1 << 32) - (1 << 31)


def f32(x):
    """Rounds a float64 to float32 (round to nearest even), as `x as f32` does."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def dot8(a, b):
    """Dot product in the order of nalgebra's unrolled `dot` (A.9.1): 8 accumulators over
    whole blocks of 8, combined as (acc0+acc4), (acc1+acc5), (acc2+acc6), (acc3+acc7), then
    the remaining elements one by one."""
    n = len(a); acc = [0.0] * 8; i = 0
    while n - i >= 8:
        for m in range(8):
            acc[m] += a[i + m] * b[i + m]
        i += 8
    res = 0.0
    for m in range(4):
        res += acc[m] + acc[m + 4]
    for k in range(i, n):
        res += a[k] * b[k]
    return res


def projector(E, N, D):
    """P = (E^T E)^-1 E^T (N x D) exactly as A.9.1 specifies; E[j] is basis vector j."""
    # Gram matrix: plain loop over d from 0.0.
    G = [[0.0] * N for _ in range(N)]
    for a in range(N):
        for b in range(N):
            x = 0.0
            for d in range(D):
                x += E[a][d] * E[b][d]
            G[a][b] = x
    # Cholesky, column by column (lower triangle of G, in place).
    L = [row[:] for row in G]
    for j in range(N):
        for k in range(j):
            f = -L[j][k]
            for i in range(j, N):
                L[i][j] = f * L[i][k] + L[i][j]
        dj = L[j][j]
        if not dj > 0.0:  # zero, negative or NaN: nalgebra's cholesky() fails
            raise NotImplementedError("singular Gram matrix: the pseudo-inverse fallback is not implemented here")
        L[j][j] = math.sqrt(dj)
        for i in range(j + 1, N):
            L[i][j] = L[i][j] / L[j][j]
    # Inverse: solve L L^T x = e_col for each column.
    inv = [[0.0] * N for _ in range(N)]
    for col in range(N):
        b = [1.0 if i == col else 0.0 for i in range(N)]
        for i in range(N):  # forward: L y = b
            c = b[i] / L[i][i]; b[i] = c
            for r in range(i + 1, N):
                b[r] = (-c) * L[r][i] + b[r]
        for i in reversed(range(N)):  # backward: L^T x = y
            dt = dot8([L[r][i] for r in range(i + 1, N)], b[i + 1:])
            b[i] = (b[i] - dt) / L[i][i]
        for i in range(N):
            inv[i][col] = b[i]
    P = []
    for j in range(N):
        row = []
        for d in range(D):
            x = 0.0
            for i in range(N):
                x += inv[j][i] * E[i][d]
            row.append(x)
        P.append(row)
    return P


def parallelograms(coded, tris):
    """A.10: for each coded vertex k, the distinct (left, right, base) with all three < k:
    a triangle (k, left, right) and the third vertex `base` of any triangle on edge left-right."""
    across = {}
    for t in tris:
        for e in range(3):
            a, b, c = t[e], t[(e + 1) % 3], t[(e + 2) % 3]
            across.setdefault((min(a, b), max(a, b)), []).append(c)
    out = [set() for _ in range(coded)]
    for t in tris:
        for e in range(3):
            k, a, b = t[e], t[(e + 1) % 3], t[(e + 2) % 3]
            if k >= coded or a >= k or b >= k:
                continue
            for c in across[(min(a, b), max(a, b))]:
                if c < k and c != a and c != b:
                    out[k].add((a, b, c))
    return [sorted(x) for x in out]


def glb_json_bin(path):
    b = open(path, "rb").read()
    jl = struct.unpack("<I", b[12:16])[0]
    return json.loads(b[20:20 + jl]), b[28 + jl:]


def accessor(j, binc, i):
    """Values of a (tightly packed or strided) FLOAT / unsigned-int accessor, flattened."""
    a = j["accessors"][i]; bv = j["bufferViews"][a["bufferView"]]
    fmt, size = {5126: ("f", 4), 5125: ("I", 4), 5123: ("H", 2), 5121: ("B", 1)}[a["componentType"]]
    n = {"SCALAR": 1, "VEC3": 3}[a["type"]]
    o = bv.get("byteOffset", 0) + a.get("byteOffset", 0); stride = bv.get("byteStride", n * size)
    return [x for e in range(a["count"]) for x in struct.unpack_from("<" + fmt * n, binc, o + e * stride)]


def compare(out, path):
    """Compares peek's frames and triangles with a standard per-frame glTF written by
    `coddyac decode --deblock off` (POSITION = frame 0, target k = frame k - POSITION)."""
    j, binc = glb_json_bin(path)
    p = j["meshes"][0]["primitives"][0]
    base = accessor(j, binc, p["attributes"]["POSITION"])
    idx = accessor(j, binc, p["indices"])
    tris = [list(idx[i:i + 3]) for i in range(0, len(idx), 3)]
    worst, scale, exact = 0.0, max(abs(x) for x in base) or 1.0, 0
    F = len(out["positions"])
    for k in range(F):
        mine = [c for v in out["positions"][k] for c in v]
        if k == 0:
            theirs, same = base, mine == base
        else:
            delta = accessor(j, binc, p["targets"][k]["POSITION"])
            theirs = [f32(x + d) for x, d in zip(base, delta)]
            # The decoder wrote delta = frame - POSITION in float32: compare those bits too.
            same = [f32(m - b) for m, b in zip(mine, base)] == delta
        exact += same
        worst = max(worst, max(abs(a - b) for a, b in zip(mine, theirs)))
    print(f"compare with {path}: triangles {'equal' if tris == out['triangles'] else 'DIFFER'} "
          f"({len(tris)}); frames bit-identical (POSITION, float32 deltas): {exact} of {F}; "
          f"max |position - (POSITION + delta)| {worst:.3g} = {worst / scale:.3g} of the largest coordinate")
    return tris == out["triangles"] and worst <= 1e-6 * scale


def glb_stream(path):
    b = open(path, "rb").read()
    jl = struct.unpack("<I", b[12:16])[0]
    j = json.loads(b[20:20 + jl])
    binc = b[28 + jl:]
    for m in j["meshes"]:
        for p in m["primitives"]:
            e = p.get("extensions", {}).get(EXT)
            if e:
                bv = j["bufferViews"][e["streams"][0]["bufferView"]]
                o = bv.get("byteOffset", 0)
                return e, binc[o:o + bv["byteLength"]]
    raise SystemExit("no stream")


def decode(s, log):
    assert s[:4] == b"CDYC" and s[4] == 1 and s[5] <= 2, "magic/version"
    minor = s[5]
    pos, secs = 8, {}
    for _ in range(s[6]):
        tag = s[pos:pos + 4].decode(); n = struct.unpack("<I", s[pos + 4:pos + 8])[0]
        log(f"section {tag} at {pos}: payload offset {pos + 8}, {n} bytes")
        secs[tag] = s[pos + 8:pos + 8 + n]; pos += 8 + n
    order = ["HEAD", "TIME", "CONN", "LABL", "BASE", "FEAT"]
    assert pos == len(s) and list(secs) in (order, order + ["DBLK"]), "sections"
    V, F, K, S = struct.unpack("<4I", secs["HEAD"][:16]); step = struct.unpack("<f", secs["HEAD"][16:20])[0]
    log(f"HEAD V={V} F={F} K={K} S={S} step={step!r}")
    # CONN A.7.1
    rd = RD(secs["CONN"])
    n = Int().u(rd); ident = rd.bit(Bit())
    log(f"welding n={n} identity={ident}")
    if ident:
        welded_of = list(range(n))
    else:
        fresh, back, nxt, welded_of = Bit(), Int(), 0, []
        for _ in range(n):
            if rd.bit(fresh):
                welded_of.append(nxt); nxt += 1
            else:
                d = back.u(rd); assert d < nxt; welded_of.append(nxt - 1 - d)
    W = max(welded_of) + 1
    # A.7.2-A.7.6
    Wp = Int().u(rd); preserve = rd.bit(Bit())
    log(f"connectivity W'={Wp} preserve_order={preserve}")
    m_comp, m_sym, m_dummy, m_flip = Bit(), [Sym(3) for _ in range(49)], Bit(), [Bit(), Bit()]
    m_sdir, m_sdist, m_mdepth, m_moff = Bit(), Int(), Int(), Int()
    m_ecount, m_extra = Int(), [Int(), Int(), Int()]
    m_mode, m_delta, m_cflag, m_cdist = [Sym(2) for _ in range(4)], [Int() for _ in range(4)], Bit(), Int()
    st = dict(prev=[6, 6], prev_flip=0, prev_mode=0, next_unused=0)
    first_coded = [None] * Wp
    input_vertex, pred, tris = [], [], []
    coded_of = []  # traversal vertex -> coded id or None (dummy)
    first_seen = []  # without preserve: rank -> first coded id
    trace = []

    def meet(p, refs):
        k = len(input_vertex)
        if preserve:
            mode = m_mode[st["prev_mode"]].dec(rd); st["prev_mode"] = mode
            if mode == 0:
                u = st["next_unused"]; d = None
            else:
                d = m_delta[mode].s(rd)
                r = [None, st["next_unused"], input_vertex[refs[0]] if refs[0] is not None else None,
                     input_vertex[refs[1]] if refs[1] is not None else None][mode]
                assert r is not None
                u = r + d
            assert 0 <= u < Wp
            if len(trace) < 3:
                trace.append((mode, d, u))
            input_vertex.append(u)
            if first_coded[u] is None:
                first_coded[u] = k
                while st["next_unused"] < Wp and first_coded[st["next_unused"]] is not None:
                    st["next_unused"] += 1
            else:
                p = ("copy", first_coded[u])
        else:
            if rd.bit(m_cflag):
                dist = m_cdist.u(rd); assert dist < k
                input_vertex.append(input_vertex[k - 1 - dist]); p = ("copy", first_seen[input_vertex[-1]])
            else:
                assert len(first_seen) < Wp
                input_vertex.append(len(first_seen)); first_seen.append(k)
        pred.append(p); coded_of.append(k)
        return len(coded_of) - 1

    def dummy():
        coded_of.append(None)
        return len(coded_of) - 1

    def record(a, b, x, f=None):
        if coded_of[a] is None or coded_of[b] is None or coded_of[x] is None:
            return
        if f is None:
            f = rd.bit(m_flip[st["prev_flip"]])
        st["prev_flip"] = f
        ca, cb, cx = coded_of[a], coded_of[b], coded_of[x]
        tris.append([ca, cx, cb] if f else [ca, cb, cx])

    def tip(a, b, base):
        ca, cb, cbase = coded_of[a], coded_of[b], coded_of[base]
        if ca is not None and cb is not None and cbase is not None:
            return ("par", ca, cb, cbase)
        if ca is not None:
            return ("nb", ca)
        if cb is not None:
            return ("nb", cb)
        return ("none",)

    symbols = []
    while rd.bit(m_comp):
        last = len(input_vertex) - 1 if input_vertex else None
        d0 = meet(("none",), [last, None]); c0 = coded_of[d0]
        d1 = meet(("nb", c0), [c0, None]); c1 = coded_of[d1]
        d2 = meet(("nb", c1), [c0, c1])
        f = rd.bit(m_flip[st["prev_flip"]]); record(d0, d1, d2, f)
        if len(symbols) == 0:
            log(f"first triangle vertex info (mode, residual, input vertex): {trace}, flip {f}")
        nodes = [None]  # node: [v, base, next, prev]
        nodes = []
        nodes.append([d1, d2, 1, 2]); nodes.append([d0, d1, 2, 0]); nodes.append([d2, d0, 0, 1])
        gate, ln, stack = 0, 3, []
        while True:
            a = nodes[gate][0]; nb = nodes[gate][2]; b = nodes[nb][0]; base = nodes[gate][1]
            ctx = 7 * st["prev"][1] + st["prev"][0]
            sy = m_sym[ctx].dec(rd); st["prev"] = [min(sy, 5), st["prev"][0]]
            symbols.append("CLERSM??"[sy])
            fin = False
            if sy == 0:  # C
                isd = rd.bit(m_dummy) if coded_of[a] is not None and coded_of[b] is not None else 0
                x = dummy() if isd else meet(tip(a, b, base), [coded_of[a], coded_of[b]])
                nodes.append([x, a, nb, gate]); nx = len(nodes) - 1
                nodes[gate][2] = nx; nodes[nb][3] = nx; nodes[gate][1] = b
                ln += 1; gate = nx
            elif sy == 1:  # L
                assert ln >= 4
                p = nodes[gate][3]; x = nodes[p][0]
                nodes[p][2] = nb; nodes[nb][3] = p; nodes[p][1] = a; ln -= 1; gate = p
            elif sy == 3:  # R
                assert ln >= 4
                nn = nodes[nb][2]; x = nodes[nn][0]
                nodes[gate][2] = nn; nodes[nn][3] = gate; nodes[gate][1] = b; ln -= 1
            elif sy == 2:  # E
                assert ln == 3
                x = nodes[nodes[nb][2]][0]
                if stack:
                    gate, ln = stack.pop()
                else:
                    fin = True
            elif sy == 4:  # S
                back = rd.bit(m_sdir); steps = m_sdist.u(rd) + 2
                assert ln >= 5 and steps <= ln - 3
                t = gate if back else nb
                for _ in range(steps):
                    t = nodes[t][3] if back else nodes[t][2]
                k = ln - 1 - steps if back else steps
                x = nodes[t][0]
                nodes.append([x, nodes[t][1], nodes[t][2], gate]); t2 = len(nodes) - 1
                nodes[nodes[t][2]][3] = t2
                nodes[gate][2] = t2; nodes[gate][1] = b
                nodes[t][2] = nb; nodes[nb][3] = t; nodes[t][1] = a
                stack.append((gate, ln - k)); gate = t; ln = k + 1
            elif sy == 5:  # M
                depth = m_mdepth.u(rd); off = m_moff.u(rd)
                assert depth < len(stack)
                og, ol = stack.pop(len(stack) - 1 - depth)
                assert off < ol
                t = og
                for _ in range(off):
                    t = nodes[t][2]
                x = nodes[t][0]; p = nodes[t][3]
                nodes.append([x, a, nb, p]); t2 = len(nodes) - 1
                nodes[p][2] = t2; nodes[nb][3] = t2
                nodes[gate][2] = t; nodes[t][3] = gate; nodes[gate][1] = b
                ln = ln + ol + 1; gate = t2
            else:
                raise ValueError("bad symbol")
            assert x != a and x != b
            record(a, b, x)
            if fin:
                break
    manifold = len(tris)
    # A.7.5
    unmet = ([u for u in range(st["next_unused"], Wp) if first_coded[u] is None] if preserve
             else list(range(len(first_seen), Wp)))
    for u in unmet:
        input_vertex.append(u); pred.append(("none",))
    coded = len(input_vertex)
    count = m_ecount.u(rd); prev0 = 0
    for _ in range(count):
        d = [m_extra[i].s(rd) for i in range(3)]
        c0 = prev0 + d[0]; c = [c0, c0 + d[1], c0 + d[2]]
        assert all(0 <= v < coded for v in c)
        prev0 = c0; tris.append(c)
    wtris = [[input_vertex[c] for c in t] for t in tris]
    if not ident:  # A.7.7
        cls = [[] for _ in range(W)]
        for i, w in enumerate(welded_of):
            cls[w].append(i)
        corner, out = Int(), []
        for t in wtris:
            out.append([cls[w][corner.u(rd)] if len(cls[w]) > 1 else cls[w][0] for w in t])
        otris = out
    else:
        otris = wtris
    assert not rd.overrun
    from collections import Counter
    log(f"symbols: {len(symbols)} ({dict(Counter(symbols))}), first 12: {''.join(symbols[:12])}")
    log(f"coded vertices {coded}, triangles {len(tris)} ({manifold} traversal + {count} extra)")
    coded_of_welded = [None] * W
    for k, w in enumerate(input_vertex):
        if coded_of_welded[w] is None:
            coded_of_welded[w] = k
    assert None not in coded_of_welded

    def root(k):
        while pred[k][0] == "copy":
            k = pred[k][1]
        return k

    # A.8
    rd = RD(secs["LABL"]); same = [Bit(), Bit()]; lsym = Sym(max(1, (max(K, 2) - 1).bit_length()))
    label = [0] * coded
    for k in range(coded):
        p = pred[k]
        if p[0] == "copy":
            label[k] = label[root(k)]; continue
        r = p[1] if p[0] in ("par", "nb") else (k - 1 if k > 0 else None)
        ctx = 1 if p[0] == "par" else 0
        if r is not None and rd.bit(same[ctx]):
            label[k] = label[root(r)]; continue
        label[k] = lsym.dec(rd); assert label[k] < K
    m_e = Int()  # A.8: one step exponent per cluster, one IntModel
    expo = [m_e.s(rd) for _ in range(K)]
    assert all(abs(e) <= 32 for e in expo) and not rd.overrun, "LABL"
    steps = [step * math.exp2(e / 4) for e in expo]  # delta_c = delta * 2^(e_c/4)
    log(f"labels: first 16 {label[:16]}; step exponents {expo}")
    paras = parallelograms(coded, tris)
    # A.9 / A.10 per segment
    brd, frd = RD(secs["BASE"]), RD(secs["FEAT"])
    m_count, m_exp, m_mean, m_order, m_vec = Int(), Int(), Int(), Bit(), [Int() for _ in range(8)]
    m_lag, m_lag_delta, m_period = Bit(), Bit(), Int()  # 1.1
    m_lagged_mean, m_lagged_vec = Int(), [Int() for _ in range(8)]
    feat = [Int() for _ in range(48)]
    m_mix = Bit()  # 1.2
    positions = [[None] * V for _ in range(F)]
    all_n = []

    def signal(m, ml, D):
        second = brd.bit(m_order); q = []
        lag, delta, P = minor >= 1 and brd.bit(m_lag), 0, 0
        if lag:
            delta = brd.bit(m_lag_delta); P = m_period.u(brd)
            assert 1 <= P < D // 3, "lag"
        for i in range(D):
            model = m
            if lag and not delta and i >= 3 * P:
                model = ml; p = q[i - 3 * P]
            elif lag and delta and i >= 3 * P + 3:
                p = q[i - 3 * P] + q[i - 3] - q[i - 3 * P - 3]
            elif lag and delta and i >= 3 * P:
                p = q[i - 3 * P]
            else:
                p = 2 * q[i - 3] - q[i - 6] if second and i >= 6 else (q[i - 3] if i >= 3 else 0)
            r = model.s(brd)
            assert -(1 << 31) <= p + r < (1 << 31), "sample outside i32"
            q.append(p + r)
        return q

    for seg in range(math.ceil(F / S)):
        fr0, fr1 = seg * S, min((seg + 1) * S, F); D = 3 * (fr1 - fr0)
        bases = []
        for c in range(K):
            N = m_count.u(brd); assert N <= min(D, 12288)
            mstep = steps[c] / math.sqrt(D)
            mean = [x * mstep for x in signal(m_mean, m_lagged_mean, D)]
            e_prev, E = 0, []
            for j in range(N):
                e = e_prev + m_exp.s(brd); assert 0 <= e <= 128; e_prev = e
                E.append([x * math.exp2(-e / 4) for x in signal(m_vec[min(j, 7)], m_lagged_vec[min(j, 7)], D)])
            P = projector(E, N, D)
            bases.append((mean, E, P))
        all_n.append([len(b[1]) for b in bases])
        Q = [None] * coded

        def T(u):
            u = root(u); mean, E, _ = bases[label[u]]; t = list(mean)
            for j, qj in enumerate(Q[u]):
                w = qj * steps[label[u]]
                for i in range(D):
                    t[i] += w * E[j][i]
            return t

        def project(c, t):
            mean, _, P = bases[c]; out = []
            for row in P:
                x = 0.0
                for p, ti, mi in zip(row, t, mean):  # in i order, from 0.0
                    x += p * (ti - mi)
                x = x / steps[c]
                out.append(0 if not math.isfinite(x) else int(max(-2**30, min(2**30, math.floor(abs(x) + 0.5) * (1 if x >= 0 else -1)))))
            return out

        mixed = [minor >= 2 and frd.bit(m_mix) for _ in range(K)]  # 1.2, A.10
        if minor >= 2:
            log(f"FEAT segment {seg}: mixed prediction in clusters {[c for c in range(K) if mixed[c]]}")
        for k in range(coded):
            p = pred[k]
            if p[0] == "copy":
                continue
            c = label[k]; N = len(bases[c][1])
            same_ = lambda u: label[root(u)] == c
            q = lambda u: Q[root(u)]
            inside = [t for t in paras[k] if all(same_(u) for u in t)]
            if inside:  # every parallelogram inside the cluster, averaged in integers
                n_ = len(inside)
                ctx, pr = 0, []
                near = sorted({u for a, b, _ in inside for u in (a, b)})  # 1.2
                for j in range(N):
                    sm = sum(q(a)[j] + q(b)[j] - q(cc)[j] for a, b, cc in inside)
                    avg = (2 * sm + n_) // (2 * n_)
                    if mixed[c]:  # halfway to the near vertices' mean
                        m_ = len(near); mean_ = (2 * sum(q(u)[j] for u in near) + m_) // (2 * m_)
                        avg = (avg + mean_ + 1) // 2
                    pr.append(max(-(1 << 31), min((1 << 31) - 1, avg)))
            elif p[0] == "par":
                l, r, b = p[1], p[2], p[3]
                if same_(l):
                    ctx, pr = 1, list(q(l))
                elif same_(r):
                    ctx, pr = 1, list(q(r))
                else:
                    tl, tr, tb = T(l), T(r), T(b)
                    ctx, pr = 1, project(c, [(x + y) - z for x, y, z in zip(tl, tr, tb)])
            elif p[0] == "nb":
                ctx, pr = (1, list(q(p[1]))) if same_(p[1]) else (1, project(c, T(p[1])))
            else:
                ctx, pr = 2, [0] * N
            Q[k] = [wrap32(pr[j] + feat[ctx * 16 + min(j, 15)].s(frd)) for j in range(N)]
        assert not frd.overrun
        for i in range(V):  # A.11
            k = root(coded_of_welded[welded_of[i]]); c = label[k]; mean, E, _ = bases[c]
            w = [qj * steps[c] for qj in Q[k]]
            for s_ in range(fr1 - fr0):
                out = []
                for cc in range(3):
                    x = mean[3 * s_ + cc]
                    for j in range(len(E)):  # accumulated in j order, float64
                        x += w[j] * E[j][3 * s_ + cc]
                    out.append(f32(x))
                positions[fr0 + s_][i] = out
    assert not brd.overrun
    log(f"basis sizes per segment: {all_n}")
    dblk = None
    if "DBLK" in secs:  # A.13
        d = secs["DBLK"]
        assert len(d) >= 9, "DBLK truncated"
        rule, thr, cnt = d[0], struct.unpack("<f", d[1:5])[0], struct.unpack("<I", d[5:9])[0]
        assert rule in (0, 1) and math.isfinite(thr) and 0.0 <= thr < 1.0 and cnt == F, "DBLK fields"
        rd = RD(d[9:]); m = [Bit(), Bit()]; prev, flags = 0, []
        for _ in range(F):
            prev = rd.bit(m[prev]); flags.append(prev)
        assert not rd.overrun, "DBLK flags end early"
        dblk = dict(stop_rule=["prose", "pseudocode"][rule], threshold=thr, flags=flags)
        log(f"DBLK stop rule {dblk['stop_rule']}, threshold {thr!r}, {sum(flags)} of {F} frames flagged")
    labels_out = [label[coded_of_welded[welded_of[i]]] for i in range(V)]  # A.11
    return dict(positions=positions, triangles=otris, labels=labels_out, deblocking=dblk)


def checksum(out):
    """FNV-1a 64 over the float32 bits of the positions (frame by frame, vertex, x y z), the
    triangle indices and the per-vertex labels, each as a little-endian u32: the function of
    the reference's golden-stream test (tests/integration/golden.rs)."""
    h = 0xcbf29ce484222325
    def words():
        for fr in out["positions"]:
            for v in fr:
                yield from struct.unpack("<3I", struct.pack("<3f", *v))
        for t in out["triangles"]:
            yield from t
        yield from out["labels"]
    for w in words():
        for b in struct.pack("<I", w):
            h = ((h ^ b) * 0x100000001b3) & 0xFFFFFFFFFFFFFFFF
    return h


if __name__ == "__main__":
    raw = open(sys.argv[1], "rb").read()
    if raw[:4] == b"CDYC":  # a bare stream (e.g. tests/golden/v1.0.cdyc)
        stream = raw
    else:
        ext, stream = glb_stream(sys.argv[1])
        print(json.dumps(ext))
    out = decode(stream, print)
    print(f"checksum (FNV-1a of positions, triangles, labels) {checksum(out):016x}")
    if "--positions" in sys.argv:
        json.dump(out, open(sys.argv[sys.argv.index("--positions") + 1], "w"))
    if "--compare" in sys.argv:
        sys.exit(0 if compare(out, sys.argv[sys.argv.index("--compare") + 1]) else 1)
