//! Timing of STED on real animations at the sizes the project meets:
//! `cargo test --release --test integration metrics_bench -- --ignored --nocapture`.

use crate::metrics_common;

use std::time::Instant;

use coddyac::animation::Animation;
use coddyac::metrics::{kg, StedContext, StedParams};
use metrics_common::{load_per_frame, noisy};

/// `copies` translated copies of `a` side by side, as one animation.
fn tile(a: &Animation, copies: usize, offset: f32) -> Animation {
    let v = a.vertex_count;
    let mut positions = Vec::with_capacity(a.positions.len() * copies);
    for f in 0..a.frame_count {
        for k in 0..copies {
            positions.extend(a.frame(f).chunks_exact(3).flat_map(|p| [p[0] + offset * k as f32, p[1], p[2]]));
        }
    }
    let triangles = (0..copies).flat_map(|k| a.triangles.iter().map(move |t| t.map(|i| i + (k * v) as u32))).collect();
    Animation { vertex_count: v * copies, positions, triangles, ..a.clone() }
}

fn time_sted(name: &str, a: &Animation) {
    let t0 = Instant::now();
    let ctx = StedContext::new(a, &StedParams::default()).unwrap();
    let t_ctx = t0.elapsed();
    let b = noisy(a, 1e-3 * ctx.diameter(), 5);
    let t1 = Instant::now();
    let s = ctx.sted(&b.positions).unwrap();
    let t_sted = t1.elapsed();
    let t2 = Instant::now();
    let f = a.frame_count / 2;
    let frame_sum = ctx.spatial_frame_sum(f, b.frame(f)) + ctx.temporal_frame_sum(f, b.frame(f - 1), b.frame(f));
    let t_frame = t2.elapsed();
    let k = kg(a, &b).unwrap();
    println!(
        "{name}: V={} F={} E={} | context {:.3} s, sted {:.3} s, one frame {:.2} ms | STED={:.5} s={:.5} t={:.3} KG={:.4} (frame sum {frame_sum:.3})",
        a.vertex_count, a.frame_count, ctx.edge_count(), t_ctx.as_secs_f64(), t_sted.as_secs_f64(),
        t_frame.as_secs_f64() * 1e3, s.sted, s.spatial, s.temporal, k
    );
    assert!(s.sted > 0.0);
}

#[test]
#[ignore = "timing; run in release with --ignored --nocapture"]
fn sted_timing() {
    if let Some(horse) = load_per_frame("horse-gallop/horse-gallop.glb", usize::MAX) {
        let ctx = StedContext::new(&horse, &StedParams::default()).unwrap();
        let tiled = tile(&horse, 5, 1.5 * ctx.diameter() as f32);
        time_sted("horse-gallop ×5", &tiled);
    }
    if let Some(samba) = load_per_frame("samba/samba.glb", usize::MAX) {
        time_sted("samba", &samba);
    }
}
