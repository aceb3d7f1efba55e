#!/usr/bin/env python3
"""Independent decoder of a Coddyac 1.0 stream, written from Appendix A of the README only.

Usage: peek.py FILE.glb [--positions OUT.json]
Decodes the first stream of the first primitive that carries the extension and prints the
container, HEAD, the first CONN elements, triangle/vertex counts, basis sizes; with
--positions it also writes the decoded frames (input layout) and triangles as JSON, so they
can be compared with `coddyac decode --deblock off`. Pure Python (slow, for small files).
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
    assert s[:4] == b"CDYC" and s[4] == 1 and s[5] == 0, "magic/version"
    pos, secs = 8, {}
    for _ in range(s[6]):
        tag = s[pos:pos + 4].decode(); n = struct.unpack("<I", s[pos + 4:pos + 8])[0]
        log(f"section {tag} at {pos}: payload offset {pos + 8}, {n} bytes")
        secs[tag] = s[pos + 8:pos + 8 + n]; pos += 8 + n
    assert pos == len(s) and list(secs) == ["HEAD", "TIME", "CONN", "LABL", "BASE", "FEAT"]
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
    log(f"labels: first 16 {label[:16]}")
    # A.9 / A.10 per segment
    brd, frd = RD(secs["BASE"]), RD(secs["FEAT"])
    m_count, m_exp, m_mean, m_order, m_vec = Int(), Int(), Int(), Bit(), [Int() for _ in range(8)]
    feat = [Int() for _ in range(48)]
    positions = [[None] * V for _ in range(F)]
    all_n = []

    def signal(m, D):
        second = brd.bit(m_order); q = []
        for i in range(D):
            r = m.s(brd)
            p = 2 * q[i - 3] - q[i - 6] if second and i >= 6 else (q[i - 3] if i >= 3 else 0)
            q.append(p + r)
        return q

    for seg in range(math.ceil(F / S)):
        fr0, fr1 = seg * S, min((seg + 1) * S, F); D = 3 * (fr1 - fr0)
        mstep = step / math.sqrt(D)
        bases = []
        for c in range(K):
            N = m_count.u(brd); assert N <= min(D, 12288)
            mean = [x * mstep for x in signal(m_mean, D)]
            e_prev, E = 0, []
            for j in range(N):
                e = e_prev + m_exp.s(brd); assert 0 <= e <= 128; e_prev = e
                E.append([x * 2.0 ** (-e / 4) for x in signal(m_vec[min(j, 7)], D)])
            # projector P = (E^T E)^-1 E^T by Cholesky (pure Python)
            G = [[sum(E[a][i] * E[b][i] for i in range(D)) for b in range(N)] for a in range(N)]
            L = [[0.0] * N for _ in range(N)]
            for i in range(N):
                for j in range(i + 1):
                    sm = G[i][j] - sum(L[i][k] * L[j][k] for k in range(j))
                    L[i][j] = math.sqrt(sm) if i == j else sm / L[j][j]
            inv = [[0.0] * N for _ in range(N)]
            for col in range(N):  # solve L L^T x = e_col
                y = [0.0] * N
                for i in range(N):
                    y[i] = ((1.0 if i == col else 0.0) - sum(L[i][k] * y[k] for k in range(i))) / L[i][i]
                x = [0.0] * N
                for i in reversed(range(N)):
                    x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, N))) / L[i][i]
                for i in range(N):
                    inv[i][col] = x[i]
            P = [[sum(inv[j][a] * E[a][i] for a in range(N)) for i in range(D)] for j in range(N)]
            bases.append((mean, E, P))
        all_n.append([len(b[1]) for b in bases])
        Q = [None] * coded

        def T(u):
            u = root(u); mean, E, _ = bases[label[u]]; t = list(mean)
            for j, qj in enumerate(Q[u]):
                w = qj * step
                for i in range(D):
                    t[i] += w * E[j][i]
            return t

        def project(c, t):
            mean, _, P = bases[c]; out = []
            for row in P:
                x = sum(p * (ti - mi) for p, ti, mi in zip(row, t, mean)) / step
                out.append(0 if not math.isfinite(x) else int(max(-2**30, min(2**30, math.floor(abs(x) + 0.5) * (1 if x >= 0 else -1)))))
            return out

        for k in range(coded):
            p = pred[k]
            if p[0] == "copy":
                continue
            c = label[k]; N = len(bases[c][1])
            same_ = lambda u: label[root(u)] == c
            q = lambda u: Q[root(u)]
            if p[0] == "par":
                l, r, b = p[1], p[2], p[3]
                if same_(l) and same_(r) and same_(b):
                    ctx, pr = 0, [wrap32(q(l)[j] + q(r)[j] - q(b)[j]) for j in range(N)]
                elif same_(l):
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
            for s_ in range(fr1 - fr0):
                positions[fr0 + s_][i] = [mean[3 * s_ + cc] + sum(E[j][3 * s_ + cc] * (Q[k][j] * step) for j in range(len(E)))
                                          for cc in range(3)]
    assert not brd.overrun
    log(f"basis sizes per segment: {all_n}")
    return dict(positions=positions, triangles=otris)


if __name__ == "__main__":
    ext, stream = glb_stream(sys.argv[1])
    print(json.dumps(ext))
    out = decode(stream, print)
    if "--positions" in sys.argv:
        json.dump(out, open(sys.argv[sys.argv.index("--positions") + 1], "w"))
