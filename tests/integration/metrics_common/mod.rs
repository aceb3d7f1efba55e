//! Helpers shared by the metrics tests: reading the per-frame real data (there is no
//! glTF reader in the crate yet), an independent naive STED, and a small PRNG.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;

use coddyac::animation::{Animation, Source};

pub fn data_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data"))
}

/// Reads a per-frame glTF file (base POSITION = frame 0, morph target k = deltas of
/// frame k + 1), keeping at most `max_frames` frames. None, with a message, when the
/// data folder is absent.
pub fn load_per_frame(rel: &str, max_frames: usize) -> Option<Animation> {
    let path = data_dir().join(rel);
    if !path.exists() {
        eprintln!("data absent: {} not found, skipping this test", path.display());
        return None;
    }
    let (doc, buffers, _) = gltf::import(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mesh = doc.meshes().next().expect("a mesh");
    let prim = mesh.primitives().next().expect("a primitive");
    let reader = prim.reader(|b| Some(&buffers[b.index()]));
    let base: Vec<[f32; 3]> = reader.read_positions().expect("POSITION").collect();
    let indices: Vec<u32> = reader.read_indices().expect("indices").into_u32().collect();
    let triangles = indices.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect();
    let mut positions: Vec<f32> = base.iter().flatten().copied().collect();
    let mut frames = 1;
    for (target, _, _) in reader.read_morph_targets() {
        if frames >= max_frames {
            break;
        }
        let deltas: Vec<[f32; 3]> = target.expect("position deltas").collect();
        assert_eq!(deltas.len(), base.len());
        positions.extend(base.iter().zip(&deltas).flat_map(|(p, d)| [p[0] + d[0], p[1] + d[1], p[2] + d[2]]));
        frames += 1;
    }
    Some(Animation {
        vertex_count: base.len(),
        frame_count: frames,
        positions,
        triangles,
        times: (0..frames).map(|f| f as f32 / 30.0).collect(),
        source: Source { layout: "per-frame morph targets".into(), ..Source::default() },
    })
}

/// xorshift64*: uniform in [0, 1).
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1)
    }
    pub fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [-a, a).
    pub fn sym(&mut self, a: f64) -> f32 {
        ((2.0 * self.next() - 1.0) * a) as f32
    }
}

/// A copy of `a` with every coordinate moved by up to ±`amp`.
pub fn noisy(a: &Animation, amp: f64, seed: u64) -> Animation {
    let mut r = Rng::new(seed);
    let mut b = a.clone();
    b.positions.iter_mut().for_each(|x| *x += r.sym(amp));
    b
}

/// STED straight from the definition in `shared/docs/metrics.md`: brute-force D,
/// explicit vertex rings and edge sets, no precomputation shared across frames.
/// Returns (STED, STED_s, STED_t).
pub fn naive_sted(orig: &Animation, dec: &Animation, width: usize, window: usize, dt: f64, c: f64) -> (f64, f64, f64) {
    let welding = orig.weld();
    let w = welding.welded_count();
    let f_count = orig.frame_count;
    let rep = &welding.representative;
    // D: all pairs of frame 0.
    let mut d2max = 0.0f64;
    for i in 0..orig.vertex_count {
        for j in i + 1..orig.vertex_count {
            let (p, q) = (orig.position(0, i), orig.position(0, j));
            let d2: f64 = (0..3).map(|k| (p[k] as f64 - q[k] as f64).powi(2)).sum();
            d2max = d2max.max(d2);
        }
    }
    let d = d2max.sqrt();
    let pos = |a: &Animation, f: usize, v: usize| -> [f64; 3] { a.position(f, rep[v] as usize).map(|x| x as f64 / d) };
    let len = |p: [f64; 3], q: [f64; 3]| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();

    let mut edges: BTreeSet<(u32, u32)> = BTreeSet::new();
    let mut adjacent: BTreeMap<u32, BTreeSet<u32>> = BTreeMap::new();
    for t in welding.triangles(&orig.triangles) {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            if a != b {
                edges.insert((a.min(b), a.max(b)));
                adjacent.entry(a).or_default().insert(b);
                adjacent.entry(b).or_default().insert(a);
            }
        }
    }
    let empty = BTreeSet::new();
    let nbrs = |x: u32| adjacent.get(&x).unwrap_or(&empty);
    // N(v): edges touching any vertex within `width` rings of v.
    let neighbourhood: Vec<Vec<(u32, u32)>> = (0..w as u32)
        .map(|v| {
            let mut within: BTreeSet<u32> = BTreeSet::from([v]);
            for _ in 0..width {
                let grown: BTreeSet<u32> = within.iter().flat_map(|&x| nbrs(x).iter().copied()).collect();
                within.extend(grown);
            }
            let set: BTreeSet<(u32, u32)> =
                within.iter().flat_map(|&x| nbrs(x).iter().map(move |&y| (x.min(y), x.max(y)))).collect();
            set.into_iter().collect()
        })
        .collect();

    let mut spatial = 0.0;
    for f in 0..f_count {
        for nv in &neighbourhood {
            let mut l_sum = 0.0;
            let mut le_ed_sum = 0.0;
            let mut terms = Vec::new();
            for &(a, b) in nv {
                let l = len(pos(orig, f, a as usize), pos(orig, f, b as usize));
                let l_dec = len(pos(dec, f, a as usize), pos(dec, f, b as usize));
                let ed = if l == 0.0 { 0.0 } else { (l - l_dec) / l };
                l_sum += l;
                le_ed_sum += l * ed;
                terms.push((l, ed));
            }
            if l_sum == 0.0 {
                continue;
            }
            let mu = le_ed_sum / l_sum;
            let var: f64 =
                terms.iter().filter(|(l, _)| *l > 0.0).map(|(l, ed)| l * (ed - mu).powi(2)).sum::<f64>() / l_sum;
            spatial += var.sqrt();
        }
    }
    let spatial = spatial / (f_count * w) as f64;

    let t_of = |a: &Animation, f: usize, v: usize| -> f64 {
        let (p, q) = (pos(a, f, v), pos(a, f - 1, v));
        (len(p, q).powi(2) + dt * dt).sqrt()
    };
    let mut temporal = 0.0;
    for f in 1..f_count {
        for v in 0..w {
            let window_vals: Vec<f64> = (1..f_count)
                .filter(|&g| g + window > f && g <= f + window) // g in (f − window, f + window]
                .map(|g| t_of(orig, g, v))
                .collect();
            let s_bar = window_vals.iter().sum::<f64>() / window_vals.len() as f64;
            temporal += (t_of(dec, f, v) - t_of(orig, f, v)).abs() / s_bar;
        }
    }
    let temporal = if f_count > 1 { temporal / (w * (f_count - 1)) as f64 } else { 0.0 };
    ((spatial * spatial + c * c * temporal * temporal).sqrt(), spatial, temporal)
}

/// Relative agreement to `digits` significant digits.
pub fn agree(a: f64, b: f64, digits: i32) -> bool {
    let scale = a.abs().max(b.abs());
    scale == 0.0 || (a - b).abs() <= 10f64.powi(-digits) * scale
}
