// Dev tool: encode a per-frame glb at a few settings and print bytes/bpfv/errors.
use coddyac::codec::{self, Params};
use coddyac::Animation;
use std::time::Instant;

fn load(path: &str) -> Animation {
    let (doc, buffers, _) = gltf::import(path).unwrap();
    let prim = doc.meshes().next().unwrap().primitives().next().unwrap();
    let r = prim.reader(|b| Some(&buffers[b.index()]));
    let base: Vec<[f32; 3]> = r.read_positions().unwrap().collect();
    let idx: Vec<u32> = r.read_indices().unwrap().into_u32().collect();
    let mut positions: Vec<f32> = base.iter().flatten().copied().collect();
    let mut f = 1;
    for (p, _, _) in r.read_morph_targets() {
        for (b, d) in base.iter().zip(p.unwrap()) {
            for c in 0..3 { positions.push(b[c] + d[c]); }
        }
        f += 1;
    }
    Animation { vertex_count: base.len(), frame_count: f, positions, triangles: idx.chunks(3).map(|t| [t[0], t[1], t[2]]).collect(), times: (0..f).map(|i| i as f32 / 30.0).collect(), source: Default::default() }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let a = load(&args[1]);
    let (v, f) = (a.vertex_count, a.frame_count);
    println!("V={v} F={f} T={}", a.triangles.len());
    let ctx = coddyac::metrics::StedContext::new(&a, &Default::default()).unwrap();
    for qp in [10u32, 11, 12, 14] {
        let d = draco_quantise(&a, qp);
        let st = ctx.sted(&d.positions).unwrap();
        println!("draco qp{qp}: KG {:.4} STED {:.5}", coddyac::metrics::kg(&a, &d).unwrap(), st.sted);
    }
    for spec in args[2..].iter() {
        let parts: Vec<f64> = spec.split(',').map(|x| x.parse().unwrap()).collect();
        let p = Params { pca_error: parts[0], clusters: parts[1] as usize, feature_bits: parts[2] as u8, basis_bits: parts[3] as u8, edge_adaptive_steps: parts.get(4).map_or(true, |&x| x != 0.0), ..Params::default() };
        let t = Instant::now();
        let e = codec::encode_with_report(&a, &p).unwrap();
        let te = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let d = codec::decode(&e.bytes).unwrap();
        let td = t.elapsed().as_secs_f64();
        let kg = coddyac::metrics::kg(&a, &d.animation).unwrap();
        let st = ctx.sted(&d.animation.positions).unwrap();
        let s = &e.report.sections;
        // Paper deblocking on the welded mesh (identity welding for per-frame files).
        let mut db = d.animation.clone();
        let wl: Vec<u32> = (0..v).map(|i| d.labels[i]).collect();
        let t = Instant::now();
        let topo = coddyac::deblock::DeblockTopology::new(v, &d.animation.triangles, &wl).unwrap();
        coddyac::deblock::deblock_frames(&topo, &mut db.positions, v, &Default::default(), None).unwrap();
        let tdb = t.elapsed().as_secs_f64();
        let sd = ctx.sted(&db.positions).unwrap();
        println!("   deblocked: STED {:.5} ({:+.2}%) KG {:.4} in {tdb:.2}s", sd.sted, 100.0 * (st.sted - sd.sted) / st.sted, coddyac::metrics::kg(&a, &db).unwrap());
        let ns: Vec<usize> = e.report.basis_sizes[0].clone();
        println!("{spec}: bytes {} bpfv {:.4} KG {:.4} STED {:.5} | conn {} lab {} basis {} feat {} | N {:?} | enc {:.2}s dec {:.2}s", e.bytes.len(), e.bytes.len() as f64 * 8.0 / (v*f) as f64, kg, st.sted, s.connectivity, s.labels, s.basis, s.features, ns, te, td);
    }
}

/// Draco-style per-frame quantisation (max-extent grid with 2^qp - 1 steps).
#[allow(dead_code)]
pub fn draco_quantise(a: &Animation, qp: u32) -> Animation {
    let mut out = a.clone();
    let v = a.vertex_count;
    for f in 0..a.frame_count {
        let fr = out.frame_mut(f);
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in fr.chunks(3) { for c in 0..3 { lo[c] = lo[c].min(p[c]); hi[c] = hi[c].max(p[c]); } }
        let range = (0..3).map(|c| hi[c] - lo[c]).fold(0f32, f32::max);
        let maxq = ((1u32 << qp) - 1) as f32;
        for i in 0..v { for c in 0..3 { let x = fr[i*3+c]; let q = ((x - lo[c]) / range * maxq + 0.5).floor(); fr[i*3+c] = lo[c] + q * range / maxq; } }
    }
    out
}
