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
    for spec in args[2..].iter() {
        let parts: Vec<f64> = spec.split(',').map(|x| x.parse().unwrap()).collect();
        let p = Params { pca_error: parts[0], clusters: parts[1] as usize, feature_bits: parts[2] as u8, basis_bits: parts[3] as u8, ..Params::default() };
        let t = Instant::now();
        let e = codec::encode_with_report(&a, &p).unwrap();
        let te = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let d = codec::decode(&e.bytes).unwrap();
        let td = t.elapsed().as_secs_f64();
        // KG
        let mut num = 0f64; let mut den = 0f64;
        for fr in 0..f {
            let mut cen = [0f64; 3];
            for i in 0..v { for c in 0..3 { cen[c] += a.positions[(fr*v+i)*3+c] as f64; } }
            for c in 0..3 { cen[c] /= v as f64; }
            for i in 0..v { for c in 0..3 { let o = a.positions[(fr*v+i)*3+c] as f64; let x = d.animation.positions[(fr*v+i)*3+c] as f64; num += (o-x)*(o-x); den += (o-cen[c])*(o-cen[c]); } }
        }
        let kg = 100.0 * (num/den).sqrt();
        let s = &e.report.sections;
        let ns: Vec<usize> = e.report.basis_sizes[0].clone();
        println!("{spec}: bytes {} bpfv {:.4} KG {:.4} | conn {} lab {} basis {} feat {} | N {:?} | enc {:.2}s dec {:.2}s", e.bytes.len(), e.bytes.len() as f64 * 8.0 / (v*f) as f64, kg, s.connectivity, s.labels, s.basis, s.features, ns, te, td);
    }
}
