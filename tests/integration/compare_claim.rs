//! The comparison's claim (issue 6) on real data, computed from real runs: at a STED no worse
//! than Draco's at `-qp 12`, our smallest stream is at least 10 times smaller than Draco's
//! (every frame its own mesh, bytes summed) and at least 4 times smaller than gltfpack `-cc`
//! (its smallest file at that STED; its finest setting if none reaches it).

use crate::support;

use coddyac::compare::{self, Options};

fn claim(relative: &str) {
    let Some(input) = support::shared_file(relative) else { return };
    let tmp = support::tempdir();
    let mut opts = Options::new(tmp.path().join("cmp"));
    opts.codecs = vec!["ours".into(), "draco".into(), "gltfpack".into()];
    opts.draco_qp = Some(vec![12]);
    opts.gltfpack_vp = Some(vec![12, 14, 16]);
    // The ladder's rungs about Draco -qp 12's STED: on both files our smallest stream that meets
    // it is one of these (horse-gallop e0.02, samba e0.005); the other six are far coarser or
    // finer and took half of the run. Fewer rungs can only make our smallest stream bigger, so
    // the claim is not made easier.
    let near = ["e0.02 ", "e0.01 ", "e0.005 "];
    opts.settings = Some(compare::ladder().into_iter().filter(|s| near.iter().any(|n| s.label.starts_with(n))).collect());
    assert_eq!(opts.settings.as_ref().map(Vec::len), Some(near.len()), "the ladder's rungs were renamed");
    assert!(opts.tools.draco_encoder.is_some() && opts.tools.gltfpack.is_some(), "tools missing: run `bash setup.sh`");
    let s = compare::run(&input, &opts).expect("compare runs");
    let draco = s.points.iter().find(|p| p.codec == compare::DRACO).expect("a Draco point");
    let ours = s
        .points
        .iter()
        .filter(|p| (p.codec == compare::OURS || p.codec == compare::OURS_DEBLOCKED) && p.sted <= draco.sted)
        // (the ladder only: the rate-controlled point is checked below)
        .min_by_key(|p| p.bytes)
        .unwrap_or_else(|| panic!("{relative}: no setting of ours reaches Draco -qp 12's STED {}", draco.sted));
    let packs: Vec<_> = s.points.iter().filter(|p| p.codec == compare::GLTFPACK).collect();
    assert_eq!(packs.len(), 3, "gltfpack points: {:?}", s.missing);
    let pack = packs
        .iter()
        .filter(|p| p.sted <= draco.sted)
        .min_by_key(|p| p.bytes)
        .or_else(|| packs.iter().max_by_key(|p| p.bytes))
        .unwrap();
    let (vs_draco, vs_pack) = (draco.bytes as f64 / ours.bytes as f64, pack.bytes as f64 / ours.bytes as f64);
    eprintln!(
        "{relative}: Draco -qp 12 {} B STED {:.5}; ours {} {} {} B STED {:.5} KG {:.4}; gltfpack {} {} B STED {:.5}; ratios {vs_draco:.2} and {vs_pack:.2}",
        draco.bytes, draco.sted, ours.codec, ours.setting, ours.bytes, ours.sted, ours.kg, pack.setting, pack.bytes, pack.sted
    );
    assert!(vs_draco >= 10.0, "{relative}: only {vs_draco:.2}× smaller than Draco -qp 12");
    // Rate control asked for Draco's STED itself: the decoded file meets it (world space,
    // measured here, not by the search), and is smaller than the ladder's pick.
    let t = s.points.iter().find(|p| p.codec == compare::OURS_TARGETED).expect("a rate-controlled point");
    assert!(t.sted <= draco.sted, "{relative}: --target-sted {} gave STED {}", draco.sted, t.sted);
    assert!(t.kg <= 1.0, "{relative}: KG {} over the default bound", t.kg);
    let vs_draco_targeted = draco.bytes as f64 / t.bytes as f64;
    eprintln!("{relative}: --target-sted {:.5}: {} B STED {:.5} KG {:.4} ({}); {vs_draco_targeted:.2}× smaller than Draco -qp 12", draco.sted, t.bytes, t.sted, t.kg, t.note);
    // (the search lands within a few per cent of the best of its space; the ladder is in that space)
    assert!(t.bytes as f64 <= ours.bytes as f64 * 1.05, "{relative}: rate control {} B, the ladder's pick {} B", t.bytes, ours.bytes);
    assert!(vs_pack >= 4.0, "{relative}: only {vs_pack:.2}× smaller than gltfpack -cc {}", pack.setting);
}

#[test]
fn claim_holds_on_samba() {
    claim("samba/samba.glb");
}

#[test]
fn claim_holds_on_horse_gallop() {
    claim("horse-gallop/horse-gallop.glb");
}
