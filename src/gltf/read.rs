//! Finding and reading animated primitives.
//!
//! Evaluation conventions (the writer and the tests rely on them):
//! * Morph targets: `frame = base + S`, where `S = Σ wᵢ·dᵢ` is summed in f32 over the
//!   targets with non-zero weight, in target order, starting from the first such
//!   contribution; when every weight is zero the frame is the base itself (signs of
//!   zeros kept). With one-hot weights (the per-frame layout) a frame is therefore
//!   exactly `base + dₖ` in f32, what a viewer computes.
//! * Sampler evaluation is spec-exact: STEP, LINEAR (slerp on the shortest arc for
//!   rotations), CUBICSPLINE (Hermite with tangents scaled by the key interval); times
//!   before the first key take the first value, after the last key the last value; at a
//!   key time the stored value is returned unchanged.
//! * Skinning: `p' = Σ w · (M⁻¹ · G(joint) · IBM) · p` with `M` the global transform of
//!   the skinned mesh's node at the same time. The baked positions are in that node's
//!   mesh space: when the skin is dropped and the node keeps its (possibly animated)
//!   transform, a viewer shows `M · p'` = the skinned result, the same picture.
//!   Transforms are evaluated in f64. Weights are used as stored (not renormalised).
//! * Triangle strips and fans are converted to lists (strip winding alternates as the
//!   spec says; degenerate triangles are kept so counts are `n - 2`).
//! * Meshes that only move rigidly with their node (no skin, no morph weights) are not
//!   vertex animations and are not reported.

use super::accessor::{read_accessor_f32, read_accessor_u32, read_finite};
use super::{arr, get_index, Document, GltfError};
use crate::animation::{Animation, Source};
use nalgebra::{Matrix4, Quaternion, UnitQuaternion, Vector3, Vector4};
use serde_json::Value;
use std::collections::{BTreeMap, HashSet};

/// How an animated primitive is stored in the document.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
pub enum Layout {
    /// One morph target per frame driven one-hot (the `shared/data` vertex-cache layout).
    PerFrameMorph,
    /// General morph-target weights animation.
    MorphWeights,
    /// Skinned mesh, baked at a frame rate.
    Skinned,
    /// Skinned mesh with morph targets, baked at a frame rate.
    SkinnedMorph,
    /// One mesh node per frame, shown by STEP scale 0/1 or KHR_node_visibility.
    Flipbook,
}

impl Layout {
    /// Human-readable description, used for [`Source::layout`].
    pub fn describe(self) -> &'static str {
        match self {
            Layout::PerFrameMorph => "per-frame morph targets",
            Layout::MorphWeights => "morph target weights",
            Layout::Skinned => "skinned (baked)",
            Layout::SkinnedMorph => "skinned with morph targets (baked)",
            Layout::Flipbook => "flipbook of mesh nodes",
        }
    }
}

/// One animated primitive with one clip, as found in a document.
#[derive(Clone, Debug, PartialEq)]
pub struct AnimationRef {
    pub mesh: usize,
    pub primitive: usize,
    pub node: Option<usize>,
    pub clip: Option<usize>,
    pub clip_name: Option<String>,
    pub layout: Layout,
    pub vertex_count: usize,
    pub triangle_count: usize,
    pub frame_count: usize,
    /// For flipbooks: the node shown in each frame (length `frame_count`); empty otherwise.
    pub flipbook_nodes: Vec<usize>,
}

/// Options for finding and reading animations.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReadOptions {
    /// Resample at this rate. Default: morph layouts at the clip's key times, skinned at 30.
    pub fps: Option<f32>,
    /// Pick one clip by name or index.
    pub animation: Option<String>,
}

const DEFAULT_SKIN_FPS: f32 = 30.0;
const MAX_FRAMES: usize = 1_000_000;
/// Upper bound on F × V × 3 floats of one animation (8 GiB of f32).
const MAX_VALUES: u128 = 1 << 31;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Interp {
    Step,
    Linear,
    Cubic,
}

struct Sampler {
    times: Vec<f32>,
    values: Vec<f32>,
    width: usize,
    interp: Interp,
}

impl Sampler {
    fn load(doc: &Document, clip: usize, s: usize) -> Result<Sampler, GltfError> {
        let path = format!("animations[{clip}].samplers[{s}]");
        let samplers = arr(&doc.list("animations")[clip], "samplers");
        let js = samplers.get(s).ok_or_else(|| doc.err(&path, format!("sampler {s} out of range ({} samplers)", samplers.len())))?;
        let interp = match js.get("interpolation").and_then(Value::as_str).unwrap_or("LINEAR") {
            "STEP" => Interp::Step,
            "LINEAR" => Interp::Linear,
            "CUBICSPLINE" => Interp::Cubic,
            other => return Err(doc.err(&path, format!("unknown interpolation {other:?}"))),
        };
        let input = get_index(js, "input", &doc.name, &path)?.ok_or_else(|| doc.err(&path, "input missing"))?;
        let output = get_index(js, "output", &doc.name, &path)?.ok_or_else(|| doc.err(&path, "output missing"))?;
        let times = read_finite(doc, input, 1, &format!("{path}.input"))?.values;
        if times.is_empty() {
            return Err(doc.err(&path, "input has no keys"));
        }
        if times.windows(2).any(|w| w[1] <= w[0]) {
            return Err(doc.err(format!("{path}.input"), "key times must strictly increase"));
        }
        let out = read_accessor_f32(doc, output).map_err(|e| e.within(&format!("{path}.output")))?;
        let values = out.values;
        if let Some(k) = values.iter().position(|x| !x.is_finite()) {
            return Err(doc.err(format!("{path}.output"), format!("accessors[{output}]: value {k} is not finite")));
        }
        let per_key = if interp == Interp::Cubic { 3 } else { 1 } * times.len();
        if values.is_empty() || values.len() % per_key != 0 {
            return Err(doc.err(&path, format!("output holds {} values, not a multiple of {per_key} (keys{})", values.len(), if interp == Interp::Cubic { " × 3" } else { "" })));
        }
        Ok(Sampler { width: values.len() / per_key, times, values, interp })
    }

    fn value(&self, k: usize) -> &[f32] {
        let w = self.width;
        let at = if self.interp == Interp::Cubic { (3 * k + 1) * w } else { k * w };
        &self.values[at..at + w]
    }

    fn tangent(&self, k: usize, out_tangent: bool) -> &[f32] {
        let w = self.width;
        let at = (3 * k + if out_tangent { 2 } else { 0 }) * w;
        &self.values[at..at + w]
    }

    fn duration(&self) -> f32 {
        *self.times.last().unwrap_or(&0.0)
    }

    /// Value at time `t`; `rotation` selects slerp and normalisation.
    fn eval(&self, t: f32, rotation: bool) -> Vec<f64> {
        let n = self.times.len();
        let key = |k: usize| self.value(k).iter().map(|&x| x as f64).collect::<Vec<f64>>();
        if t <= self.times[0] {
            return key(0);
        }
        if t >= self.times[n - 1] {
            return key(n - 1);
        }
        let k = self.times.partition_point(|&x| x <= t) - 1;
        if t == self.times[k] || self.interp == Interp::Step {
            return key(k);
        }
        let (t0, t1) = (self.times[k] as f64, self.times[k + 1] as f64);
        let dt = t1 - t0;
        let s = (t as f64 - t0) / dt;
        let (a, b) = (key(k), key(k + 1));
        let mut v: Vec<f64> = match self.interp {
            Interp::Linear if rotation && self.width == 4 => {
                let qa = Quaternion::new(a[3], a[0], a[1], a[2]);
                let mut qb = Quaternion::new(b[3], b[0], b[1], b[2]);
                let mut d = qa.dot(&qb);
                if d < 0.0 {
                    qb = -qb;
                    d = -d;
                }
                let q = if d > 0.9995 {
                    qa * (1.0 - s) + qb * s
                } else {
                    let th = d.clamp(-1.0, 1.0).acos();
                    let st = th.sin();
                    qa * (((1.0 - s) * th).sin() / st) + qb * ((s * th).sin() / st)
                };
                vec![q.i, q.j, q.k, q.w]
            }
            Interp::Linear | Interp::Step => a.iter().zip(&b).map(|(x, y)| x * (1.0 - s) + y * s).collect(),
            Interp::Cubic => {
                let (bo, ai) = (self.tangent(k, true), self.tangent(k + 1, false));
                let (s2, s3) = (s * s, s * s * s);
                let (h00, h10, h01, h11) = (2.0 * s3 - 3.0 * s2 + 1.0, s3 - 2.0 * s2 + s, -2.0 * s3 + 3.0 * s2, s3 - s2);
                (0..self.width).map(|c| h00 * a[c] + h10 * dt * bo[c] as f64 + h01 * b[c] + h11 * dt * ai[c] as f64).collect()
            }
        };
        if rotation && v.len() == 4 {
            let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            if norm > 0.0 {
                v.iter_mut().for_each(|x| *x /= norm);
            }
        }
        v
    }
}

/// A clip's channels, with samplers loaded.
struct Clip {
    name: Option<String>,
    samplers: Vec<Sampler>,
    /// (node, path, sampler)
    channels: Vec<(usize, String, usize)>,
    /// KHR_node_visibility pointer channels: (node, sampler)
    visibility: Vec<(usize, usize)>,
}

impl Clip {
    fn load(doc: &Document, c: usize) -> Result<Clip, GltfError> {
        let a = &doc.list("animations")[c];
        let path = format!("animations[{c}]");
        let n_nodes = doc.list("nodes").len();
        let samplers =
            (0..arr(a, "samplers").len()).map(|s| Sampler::load(doc, c, s)).collect::<Result<Vec<_>, _>>()?;
        let mut channels = Vec::new();
        let mut visibility = Vec::new();
        for (i, ch) in arr(a, "channels").iter().enumerate() {
            let cp = format!("{path}.channels[{i}]");
            let s = get_index(ch, "sampler", &doc.name, &cp)?.ok_or_else(|| doc.err(&cp, "sampler missing"))?;
            if s >= samplers.len() {
                return Err(doc.err(&cp, format!("sampler {s} out of range ({} samplers)", samplers.len())));
            }
            let target = ch.get("target").ok_or_else(|| doc.err(&cp, "target missing"))?;
            let tpath = target.get("path").and_then(Value::as_str).unwrap_or("").to_string();
            if tpath == "pointer" {
                let ptr = target.pointer("/extensions/KHR_animation_pointer/pointer").and_then(Value::as_str).unwrap_or("");
                let parts: Vec<&str> = ptr.split('/').collect();
                if parts.len() == 6 && parts[1] == "nodes" && parts[3..] == ["extensions", "KHR_node_visibility", "visible"] {
                    if let Ok(n) = parts[2].parse::<usize>() {
                        if n < n_nodes {
                            visibility.push((n, s));
                        }
                    }
                }
                continue;
            }
            let Some(node) = get_index(target, "node", &doc.name, &cp)? else { continue };
            if node >= n_nodes {
                return Err(doc.err(&cp, format!("target node {node} out of range ({n_nodes} nodes)")));
            }
            channels.push((node, tpath, s));
        }
        Ok(Clip { name: a.get("name").and_then(Value::as_str).map(str::to_string), samplers, channels, visibility })
    }

    fn duration(&self) -> f32 {
        self.samplers.iter().map(Sampler::duration).fold(0.0, f32::max)
    }

    fn weights_sampler(&self, node: usize) -> Option<&Sampler> {
        self.channels.iter().find(|(n, p, _)| *n == node && p == "weights").map(|&(_, _, s)| &self.samplers[s])
    }

    fn sampler_for(&self, node: usize, path: &str) -> Option<&Sampler> {
        self.channels.iter().find(|(n, p, _)| *n == node && p == path).map(|&(_, _, s)| &self.samplers[s])
    }
}

/// Parents of the node hierarchy; rejects out-of-range children, several parents, cycles.
fn parents(doc: &Document) -> Result<Vec<Option<usize>>, GltfError> {
    let nodes = doc.list("nodes");
    let mut parent = vec![None; nodes.len()];
    for (i, n) in nodes.iter().enumerate() {
        for (k, c) in arr(n, "children").iter().enumerate() {
            let path = format!("nodes[{i}].children[{k}]");
            let c = c.as_u64().map(|c| c as usize).ok_or_else(|| doc.err(&path, "child must be a node index"))?;
            if c >= nodes.len() {
                return Err(doc.err(&path, format!("node {c} out of range ({} nodes)", nodes.len())));
            }
            if parent[c].is_some() {
                return Err(doc.err(&path, format!("node {c} has more than one parent")));
            }
            parent[c] = Some(i);
        }
    }
    for start in 0..nodes.len() {
        let (mut at, mut steps) = (start, 0);
        while let Some(p) = parent[at] {
            at = p;
            steps += 1;
            if steps > nodes.len() {
                return Err(doc.err(format!("nodes[{start}]"), "the node hierarchy has a cycle"));
            }
        }
    }
    Ok(parent)
}

fn floats(v: Option<&Value>, n: usize) -> Option<Vec<f64>> {
    let a = v?.as_array()?;
    if a.len() != n {
        return None;
    }
    a.iter().map(Value::as_f64).collect()
}

/// Evaluates node transforms of the hierarchy at one time of a clip.
struct Pose<'a> {
    doc: &'a Document,
    clip: Option<&'a Clip>,
    parent: &'a [Option<usize>],
    t: f32,
    global: Vec<Option<Matrix4<f64>>>,
}

impl<'a> Pose<'a> {
    fn new(doc: &'a Document, clip: Option<&'a Clip>, parent: &'a [Option<usize>], t: f32) -> Self {
        Pose { doc, clip, parent, t, global: vec![None; parent.len()] }
    }

    fn local(&self, n: usize) -> Result<Matrix4<f64>, GltfError> {
        let node = &self.doc.list("nodes")[n];
        let path = format!("nodes[{n}]");
        let anim = |p: &str| self.clip.and_then(|c| c.sampler_for(n, p));
        let animated = ["translation", "rotation", "scale"].iter().any(|p| anim(p).is_some());
        if let Some(m) = node.get("matrix") {
            if !animated {
                let m = floats(Some(m), 16).ok_or_else(|| self.doc.err(&path, "matrix must hold 16 numbers"))?;
                return Ok(Matrix4::from_column_slice(&m));
            }
        }
        let get = |key: &str, n: usize, default: Vec<f64>| -> Result<Vec<f64>, GltfError> {
            if let Some(s) = anim(key) {
                let v = s.eval(self.t, key == "rotation");
                if v.len() != n {
                    return Err(self.doc.err(&path, format!("{key} animation has {} values per key, {n} required", v.len())));
                }
                return Ok(v);
            }
            match node.get(key) {
                None => Ok(default),
                Some(x) => floats(Some(x), n).ok_or_else(|| self.doc.err(&path, format!("{key} must hold {n} numbers"))),
            }
        };
        let tr = get("translation", 3, vec![0.0; 3])?;
        let r = get("rotation", 4, vec![0.0, 0.0, 0.0, 1.0])?;
        let s = get("scale", 3, vec![1.0; 3])?;
        let q = UnitQuaternion::from_quaternion(Quaternion::new(r[3], r[0], r[1], r[2]));
        let m = Matrix4::new_translation(&Vector3::new(tr[0], tr[1], tr[2]))
            * q.to_homogeneous()
            * Matrix4::new_nonuniform_scaling(&Vector3::new(s[0], s[1], s[2]));
        Ok(m)
    }

    fn global(&mut self, n: usize) -> Result<Matrix4<f64>, GltfError> {
        if let Some(m) = self.global[n] {
            return Ok(m);
        }
        let local = self.local(n)?;
        let m = match self.parent[n] {
            Some(p) => self.global(p)? * local,
            None => local,
        };
        self.global[n] = Some(m);
        Ok(m)
    }
}

/// The geometry of one primitive.
struct PrimGeom {
    positions: Vec<f32>,
    triangles: Vec<[u32; 3]>,
    targets: Targets,
    /// (JOINTS_n, WEIGHTS_n) sets, 4 per vertex each.
    skin_sets: Vec<(Vec<u32>, Vec<f32>)>,
}

fn prim_json(doc: &Document, m: usize, p: usize) -> Result<&Value, GltfError> {
    let meshes = doc.list("meshes");
    let mesh = meshes.get(m).ok_or_else(|| doc.err("", format!("mesh {m} out of range ({} meshes)", meshes.len())))?;
    let prims = arr(mesh, "primitives");
    prims.get(p).ok_or_else(|| doc.err(format!("meshes[{m}]"), format!("primitive {p} out of range ({} primitives)", prims.len())))
}

fn mode_name(mode: u64) -> String {
    match mode {
        0 => "POINTS".into(),
        1 => "LINES".into(),
        2 => "LINE_LOOP".into(),
        3 => "LINE_STRIP".into(),
        4 => "TRIANGLES".into(),
        5 => "TRIANGLE_STRIP".into(),
        6 => "TRIANGLE_FAN".into(),
        m => format!("unknown mode {m}"),
    }
}

fn accessor_count(doc: &Document, a: usize, path: &str) -> Result<usize, GltfError> {
    let accs = doc.list("accessors");
    let acc = accs.get(a).ok_or_else(|| doc.err(path, format!("accessor {a} out of range ({} accessors)", accs.len())))?;
    get_index(acc, "count", &doc.name, &format!("accessors[{a}]"))?.ok_or_else(|| doc.err(format!("accessors[{a}]"), "count missing"))
}

/// (vertex count, triangle count) of a primitive, from accessor headers; checks the mode.
fn prim_counts(doc: &Document, m: usize, p: usize) -> Result<(usize, usize), GltfError> {
    let path = format!("meshes[{m}].primitives[{p}]");
    let pj = prim_json(doc, m, p)?;
    let mode = pj.get("mode").and_then(Value::as_u64).unwrap_or(4);
    if !(4..=6).contains(&mode) {
        return Err(doc.err(&path, format!("mode TRIANGLES required, found {}", mode_name(mode))));
    }
    let pos = pj.pointer("/attributes/POSITION").and_then(Value::as_u64).ok_or_else(|| doc.err(&path, "attributes.POSITION missing"))?;
    let v = accessor_count(doc, pos as usize, &format!("{path}.attributes.POSITION"))?;
    let n = match get_index(pj, "indices", &doc.name, &path)? {
        Some(i) => accessor_count(doc, i, &format!("{path}.indices"))?,
        None => v,
    };
    let t = if mode == 4 { n / 3 } else { n.saturating_sub(2) };
    Ok((v, t))
}

fn load_prim(doc: &Document, m: usize, p: usize, with_targets: bool, with_skin: bool) -> Result<PrimGeom, GltfError> {
    let path = format!("meshes[{m}].primitives[{p}]");
    let pj = prim_json(doc, m, p)?;
    let mode = pj.get("mode").and_then(Value::as_u64).unwrap_or(4);
    if !(4..=6).contains(&mode) {
        return Err(doc.err(&path, format!("mode TRIANGLES required, found {}", mode_name(mode))));
    }
    if let Some(ext) = pj.get("extensions").and_then(Value::as_object).and_then(|e| {
        e.keys().find(|k| *k == "KHR_draco_mesh_compression" || *k == "EXT_meshopt_compression")
    }) {
        return Err(doc.err(&path, format!("compressed geometry ({ext}) is not supported; decode it first")));
    }
    let pos = get_index(pj.get("attributes").unwrap_or(&Value::Null), "POSITION", &doc.name, &path)?
        .ok_or_else(|| doc.err(&path, "attributes.POSITION missing"))?;
    let positions = read_finite(doc, pos, 3, &format!("{path}.attributes.POSITION"))?.values;
    let v = positions.len() / 3;
    let idx: Vec<u32> = match get_index(pj, "indices", &doc.name, &path)? {
        Some(i) => {
            let ip = format!("{path}.indices");
            let a = read_accessor_u32(doc, i).map_err(|e| e.within(&ip))?;
            if a.components != 1 {
                return Err(doc.err(&ip, format!("accessors[{i}]: SCALAR required")));
            }
            if let Some(k) = a.values.iter().position(|&x| x as usize >= v) {
                return Err(doc.err(&ip, format!("accessors[{i}]: index {} at {k} out of range ({v} vertices)", a.values[k])));
            }
            a.values
        }
        None => (0..v as u32).collect(),
    };
    let triangles: Vec<[u32; 3]> = match mode {
        4 => {
            if idx.len() % 3 != 0 {
                return Err(doc.err(&path, format!("{} indices is not a multiple of 3", idx.len())));
            }
            idx.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
        }
        5 => (0..idx.len().saturating_sub(2))
            .map(|i| if i % 2 == 0 { [idx[i], idx[i + 1], idx[i + 2]] } else { [idx[i + 1], idx[i], idx[i + 2]] })
            .collect(),
        _ => (1..idx.len().saturating_sub(1)).map(|i| [idx[0], idx[i], idx[i + 1]]).collect(),
    };
    let mut targets = Targets::default();
    if with_targets {
        for (k, t) in arr(pj, "targets").iter().enumerate() {
            let tp = format!("{path}.targets[{k}]");
            match get_index(t, "POSITION", &doc.name, &tp)? {
                // Read (and checked) when a frame first needs it; one that no frame needs is
                // checked after the frames ([`Targets::check_unused`]).
                Some(a) => targets.accessors.push(Some((a, tp))),
                None => targets.accessors.push(None), // no position delta: contributes nothing
            }
        }
    }
    let mut skin_sets = Vec::new();
    if with_skin {
        for set in 0.. {
            let (jk, wk) = (format!("JOINTS_{set}"), format!("WEIGHTS_{set}"));
            let attrs = pj.get("attributes").unwrap_or(&Value::Null);
            let (Some(ja), Some(wa)) = (get_index(attrs, &jk, &doc.name, &path)?, get_index(attrs, &wk, &doc.name, &path)?) else {
                break;
            };
            let j = read_accessor_u32(doc, ja).map_err(|e| e.within(&format!("{path}.attributes.{jk}")))?;
            let w = read_finite(doc, wa, 4, &format!("{path}.attributes.{wk}"))?;
            if j.components != 4 || j.count != v || w.count != v {
                return Err(doc.err(&path, format!("{jk}/{wk} must be VEC4 with {v} elements")));
            }
            skin_sets.push((j.values, w.values));
        }
        if skin_sets.is_empty() {
            return Err(doc.err(&path, "skinned primitive without JOINTS_0/WEIGHTS_0"));
        }
    }
    Ok(PrimGeom { positions, triangles, targets, skin_sets })
}

fn default_weights(doc: &Document, mesh: usize, node: Option<usize>, n: usize) -> Vec<f64> {
    let from = |v: Option<&Value>| floats(v, n);
    node.and_then(|i| from(doc.list("nodes")[i].get("weights")))
        .or_else(|| from(doc.list("meshes")[mesh].get("weights")))
        .unwrap_or_else(|| vec![0.0; n])
}

/// Frame times sampled at `fps` over `[0, duration]`, last frame at the duration.
fn fps_times(doc: &Document, duration: f32, fps: f32) -> Result<Vec<f32>, GltfError> {
    if !(fps.is_finite() && fps > 0.0) {
        return Err(doc.err("", format!("fps must be positive, found {fps}")));
    }
    let k = ((duration as f64 * fps as f64) - 1e-4).ceil().max(0.0);
    if k >= MAX_FRAMES as f64 {
        return Err(doc.err("", format!("{duration} s at {fps} fps is more than {MAX_FRAMES} frames")));
    }
    let k = k as usize;
    Ok((0..=k).map(|i| ((i as f64 / fps as f64) as f32).min(duration)).collect())
}

/// Sorted union of the key times of all samplers in `samplers`.
fn key_times<'a>(samplers: impl Iterator<Item = &'a Sampler>) -> Vec<f32> {
    let mut t: Vec<f32> = samplers.flat_map(|s| s.times.iter().copied()).collect();
    t.sort_by(f32::total_cmp);
    t.dedup();
    t
}

fn is_one_hot(s: &Sampler) -> bool {
    s.interp != Interp::Cubic
        && (0..s.times.len()).all(|k| {
            let v = s.value(k);
            v.iter().all(|&x| x == 0.0 || x == 1.0) && v.iter().filter(|&&x| x == 1.0).count() <= 1
        })
}

fn pick_clips(doc: &Document, opts: &ReadOptions) -> Result<Vec<usize>, GltfError> {
    let anims = doc.list("animations");
    let all: Vec<usize> = (0..anims.len()).collect();
    let Some(want) = &opts.animation else { return Ok(all) };
    if let Some(i) = all.iter().copied().find(|&i| anims[i].get("name").and_then(Value::as_str) == Some(want.as_str())) {
        return Ok(vec![i]);
    }
    if let Ok(i) = want.parse::<usize>() {
        if i < anims.len() {
            return Ok(vec![i]);
        }
    }
    let names: Vec<String> =
        anims.iter().enumerate().map(|(i, a)| a.get("name").and_then(Value::as_str).map_or(format!("#{i}"), str::to_string)).collect();
    Err(doc.err("animations", format!("no animation named or numbered {want:?} (found: {})", names.join(", "))))
}

/// Visibility tracks of a clip: node → (sampler, kind). Scale channels with STEP
/// interpolation whose keys are all zero or all non-zero vectors, and KHR_node_visibility.
fn visibility_tracks(doc: &Document, clip: &Clip) -> BTreeMap<usize, usize> {
    let nodes = doc.list("nodes");
    let mut tracks = BTreeMap::new();
    for (n, path, s) in &clip.channels {
        let smp = &clip.samplers[*s];
        if path == "scale" && smp.interp == Interp::Step && nodes[*n].get("mesh").is_some() {
            let binary = (0..smp.times.len()).all(|k| {
                let v = smp.value(k);
                v.iter().all(|&x| x == 0.0) || v.iter().all(|&x| x != 0.0)
            });
            if binary {
                tracks.insert(*n, *s);
            }
        }
    }
    for (n, s) in &clip.visibility {
        if nodes[*n].get("mesh").is_some() && clip.samplers[*s].width == 1 {
            tracks.insert(*n, *s);
        }
    }
    tracks
}

/// The flipbook of a clip: frame times and the node shown at each. `None` if the clip
/// has fewer than two visibility-tracked mesh nodes.
/// Frame times and the node shown at each.
type Flipbook = (Vec<f32>, Vec<usize>);

fn flipbook(doc: &Document, clip: &Clip, c: usize) -> Result<Option<Flipbook>, GltfError> {
    let tracks = visibility_tracks(doc, clip);
    if tracks.len() < 2 {
        return Ok(None);
    }
    let times = key_times(tracks.values().map(|&s| &clip.samplers[s]));
    let mut shown = Vec::with_capacity(times.len());
    for &t in &times {
        let visible: Vec<usize> = tracks
            .iter()
            .filter(|(_, &s)| clip.samplers[s].eval(t, false).iter().all(|&x| x != 0.0))
            .map(|(&n, _)| n)
            .collect();
        match visible.as_slice() {
            [n] => shown.push(*n),
            _ => {
                return Err(doc.err(
                    format!("animations[{c}]"),
                    format!("flipbook shows {} frame nodes at t={t} (exactly one required): {visible:?}", visible.len()),
                ))
            }
        }
    }
    Ok(Some((times, shown)))
}

/// Every clip × every animated primitive of the document (one clip if `opts.animation`).
pub fn find_animations(doc: &Document, opts: &ReadOptions) -> Result<Vec<AnimationRef>, GltfError> {
    let parent = parents(doc)?;
    let nodes = doc.list("nodes");
    let n_meshes = doc.list("meshes").len();
    let mut out = Vec::new();
    for c in pick_clips(doc, opts)? {
        let clip = Clip::load(doc, c)?;
        let mut seen = HashSet::new();
        // Flipbooks first; their nodes are not also reported as static meshes.
        if let Some((times, shown)) = flipbook(doc, &clip, c)? {
            let first = shown[0];
            let m = get_index(&nodes[first], "mesh", &doc.name, &format!("nodes[{first}]"))?.unwrap_or(0);
            let n_prims = arr(doc.list("meshes").get(m).unwrap_or(&Value::Null), "primitives").len();
            let frame_count = match opts.fps {
                Some(f) => fps_times(doc, *times.last().unwrap_or(&0.0), f)?.len(),
                None => times.len(),
            };
            let per_frame = if opts.fps.is_some() { flipbook_resampled(&times, &shown, frame_count, opts.fps, doc)? } else { shown };
            for p in 0..n_prims {
                let (vertex_count, triangle_count) = prim_counts(doc, m, p)?;
                out.push(AnimationRef {
                    mesh: m,
                    primitive: p,
                    node: Some(first),
                    clip: Some(c),
                    clip_name: clip.name.clone(),
                    layout: Layout::Flipbook,
                    vertex_count,
                    triangle_count,
                    frame_count,
                    flipbook_nodes: per_frame.clone(),
                });
                seen.insert((m, p));
            }
        }
        for (ni, node) in nodes.iter().enumerate() {
            let npath = format!("nodes[{ni}]");
            let Some(m) = get_index(node, "mesh", &doc.name, &npath)? else { continue };
            if m >= n_meshes {
                return Err(doc.err(&npath, format!("mesh {m} out of range ({n_meshes} meshes)")));
            }
            let skin = get_index(node, "skin", &doc.name, &npath)?;
            let weights = clip.weights_sampler(ni);
            let skin_animated = match skin {
                Some(s) => {
                    let joints = skin_joints(doc, s)?;
                    let mut moving: HashSet<usize> = HashSet::new();
                    for (n, p, _) in &clip.channels {
                        if p != "weights" {
                            moving.insert(*n);
                        }
                    }
                    joints.iter().any(|&j| {
                        let mut at = Some(j);
                        while let Some(a) = at {
                            if moving.contains(&a) {
                                return true;
                            }
                            at = parent[a];
                        }
                        false
                    })
                }
                None => false,
            };
            if !skin_animated && weights.is_none() {
                continue;
            }
            let prims = arr(&doc.list("meshes")[m], "primitives");
            for (p, prim) in prims.iter().enumerate() {
                let has_targets = !arr(prim, "targets").is_empty();
                let layout = match (skin.is_some(), has_targets) {
                    (true, true) => Layout::SkinnedMorph,
                    (true, false) => Layout::Skinned,
                    (false, true) if weights.is_some_and(is_one_hot) => Layout::PerFrameMorph,
                    (false, true) => Layout::MorphWeights,
                    (false, false) => continue,
                };
                if !seen.insert((m, p)) {
                    continue; // a mesh instanced by several nodes is reported once per clip
                }
                let times = frame_times(doc, &clip, layout, ni, opts)?;
                let (vertex_count, triangle_count) = prim_counts(doc, m, p)?;
                out.push(AnimationRef {
                    mesh: m,
                    primitive: p,
                    node: Some(ni),
                    clip: Some(c),
                    clip_name: clip.name.clone(),
                    layout,
                    vertex_count,
                    triangle_count,
                    frame_count: times.len(),
                    flipbook_nodes: Vec::new(),
                });
            }
        }
    }
    Ok(out)
}

fn flipbook_resampled(times: &[f32], shown: &[usize], _n: usize, fps: Option<f32>, doc: &Document) -> Result<Vec<usize>, GltfError> {
    let Some(fps) = fps else { return Ok(shown.to_vec()) };
    let ts = fps_times(doc, *times.last().unwrap_or(&0.0), fps)?;
    Ok(ts.iter().map(|&t| shown[times.partition_point(|&x| x <= t).saturating_sub(1)]).collect())
}

fn skin_joints(doc: &Document, s: usize) -> Result<Vec<usize>, GltfError> {
    let skins = doc.list("skins");
    let path = format!("skins[{s}]");
    let skin = skins.get(s).ok_or_else(|| doc.err("", format!("skin {s} out of range ({} skins)", skins.len())))?;
    let n_nodes = doc.list("nodes").len();
    arr(skin, "joints")
        .iter()
        .map(|j| j.as_u64().map(|j| j as usize).filter(|&j| j < n_nodes).ok_or_else(|| doc.err(&path, format!("joint {j} is not a node index (< {n_nodes})"))))
        .collect()
}

fn frame_times(doc: &Document, clip: &Clip, layout: Layout, node: usize, opts: &ReadOptions) -> Result<Vec<f32>, GltfError> {
    match (layout, opts.fps) {
        (Layout::PerFrameMorph | Layout::MorphWeights, None) => Ok(key_times(clip.weights_sampler(node).into_iter())),
        (Layout::PerFrameMorph | Layout::MorphWeights, Some(f)) => {
            let d = clip.weights_sampler(node).map_or(0.0, Sampler::duration);
            fps_times(doc, d, f)
        }
        _ => fps_times(doc, clip.duration(), opts.fps.unwrap_or(DEFAULT_SKIN_FPS)),
    }
}

/// The morph targets' POSITION deltas of a primitive, read when a frame first needs one and
/// dropped after the last frame that does: a clip stored as one target per frame would
/// otherwise be held twice while it is read (as targets and as frames).
fn read_target(doc: &Document, accessor: usize, path: &str, base: &[f32]) -> Result<Vec<f32>, GltfError> {
    let d = read_finite(doc, accessor, 3, &format!("{path}.POSITION"))?.values;
    if d.len() != base.len() {
        return Err(doc.err(path, format!("POSITION has {} elements, the primitive has {} vertices", d.len() / 3, base.len() / 3)));
    }
    Ok(d)
}

#[derive(Default)]
struct Targets {
    /// Each target's accessor and JSON path (`None`: no POSITION delta).
    accessors: Vec<Option<(usize, String)>>,
    /// The deltas of the targets read and still needed (one slot per target, from [`Targets::plan`]).
    held: Vec<Option<Vec<f32>>>,
    /// Per target, the last frame with a non-zero weight (see [`Targets::plan`]); `None`
    /// where no frame gives it one.
    last_use: Vec<Option<usize>>,
}

impl Targets {
    fn len(&self) -> usize {
        self.accessors.len()
    }

    fn is_empty(&self) -> bool {
        self.accessors.is_empty()
    }

    /// Notes, from the weights of every frame, after which frame each target can go.
    fn plan(&mut self, weights: &[Vec<f32>]) {
        self.held = vec![None; self.len()];
        self.last_use = vec![None; self.len()];
        for (f, w) in weights.iter().enumerate() {
            for (k, &wk) in w.iter().enumerate().take(self.len()) {
                if wk != 0.0 {
                    self.last_use[k] = Some(f);
                }
            }
        }
    }

    /// Reads the targets that no frame used, so that a bad one is named whether or not a
    /// frame needs it, as the used ones were when they were read.
    fn check_unused(&self, doc: &Document, base: &[f32]) -> Result<(), GltfError> {
        for (target, last) in self.accessors.iter().zip(&self.last_use) {
            if let (Some((accessor, path)), None) = (target, last) {
                read_target(doc, *accessor, path, base)?;
            }
        }
        Ok(())
    }

    /// Frame `f`: `base + Σ wₖ·dₖ`, summed in f32 over the targets with non-zero weight in
    /// target order (see the module's notes), appended to `out`.
    fn morph_frame(&mut self, doc: &Document, f: usize, base: &[f32], w: &[f32], out: &mut Vec<f32>) -> Result<(), GltfError> {
        let mut sum: Option<Vec<f32>> = None;
        for (k, &wk) in w.iter().enumerate().take(self.len()) {
            let Some((accessor, path)) = &self.accessors[k] else { continue };
            if wk == 0.0 {
                continue;
            }
            if self.held[k].is_none() {
                self.held[k] = Some(read_target(doc, *accessor, path, base)?);
            }
            let d = self.held[k].as_deref().unwrap_or_default();
            if d.is_empty() {
                continue;
            }
            match &mut sum {
                None => sum = Some(d.iter().map(|&x| wk * x).collect()),
                Some(s) => s.iter_mut().zip(d).for_each(|(a, &x)| *a += wk * x),
            }
        }
        for (held, &last) in self.held.iter_mut().zip(&self.last_use) {
            if last.is_some_and(|l| l <= f) {
                *held = None;
            }
        }
        match sum {
            None => out.extend_from_slice(base),
            Some(s) => out.extend(base.iter().zip(&s).map(|(b, d)| b + d)),
        }
        Ok(())
    }
}

/// Reads the frames of one found animation.
pub fn read_animation(doc: &Document, r: &AnimationRef, opts: &ReadOptions) -> Result<Animation, GltfError> {
    let clip_i = r.clip.ok_or_else(|| doc.err("", "animation reference without a clip"))?;
    if clip_i >= doc.list("animations").len() {
        return Err(doc.err("", format!("animation {clip_i} out of range")));
    }
    let clip = Clip::load(doc, clip_i)?;
    let node = r.node.ok_or_else(|| doc.err("", "animation reference without a node"))?;
    if node >= doc.list("nodes").len() {
        return Err(doc.err("", format!("node {node} out of range")));
    }
    let (times, positions, triangles) = match r.layout {
        Layout::Flipbook => read_flipbook(doc, r, &clip, opts)?,
        Layout::PerFrameMorph | Layout::MorphWeights => {
            let mut g = load_prim(doc, r.mesh, r.primitive, true, false)?;
            let times = frame_times(doc, &clip, r.layout, node, opts)?;
            check_size(doc, times.len(), g.positions.len() / 3)?;
            let ws = weights_at(doc, &clip, r.mesh, node, g.targets.len(), &times)?;
            g.targets.plan(&ws);
            let mut pos = Vec::with_capacity(times.len() * g.positions.len());
            for (f, w) in ws.iter().enumerate() {
                g.targets.morph_frame(doc, f, &g.positions, w, &mut pos)?;
            }
            g.targets.check_unused(doc, &g.positions)?;
            (times, pos, g.triangles)
        }
        Layout::Skinned | Layout::SkinnedMorph => read_skinned(doc, r, &clip, node, opts)?,
    };
    let anim = Animation {
        vertex_count: positions.len() / 3 / times.len().max(1),
        frame_count: times.len(),
        positions,
        triangles,
        times,
        source: Source {
            mesh: Some(r.mesh),
            primitive: Some(r.primitive),
            node: r.node,
            clip: r.clip,
            clip_name: r.clip_name.clone(),
            layout: r.layout.describe().to_string(),
        },
    };
    anim.validate().map_err(|e| doc.err(format!("meshes[{}].primitives[{}]", r.mesh, r.primitive), e.to_string()))?;
    Ok(anim)
}

fn check_size(doc: &Document, frames: usize, vertices: usize) -> Result<(), GltfError> {
    if frames as u128 * vertices as u128 * 3 > MAX_VALUES {
        return Err(doc.err("", format!("{frames} frames × {vertices} vertices is too large")));
    }
    Ok(())
}

/// Morph weights of `node` at each time (defaults where the clip does not animate them).
fn weights_at(doc: &Document, clip: &Clip, mesh: usize, node: usize, n: usize, times: &[f32]) -> Result<Vec<Vec<f32>>, GltfError> {
    let default = default_weights(doc, mesh, Some(node), n);
    match clip.weights_sampler(node) {
        None => Ok(vec![default.iter().map(|&x| x as f32).collect(); times.len()]),
        Some(s) => {
            if s.width != n {
                return Err(doc.err(format!("meshes[{mesh}]"), format!("weights animation has {} values per key, the mesh has {n} morph targets", s.width)));
            }
            Ok(times
                .iter()
                .map(|&t| {
                    // Key values are returned unchanged (f32 → f64 → f32 is exact).
                    s.eval(t, false).iter().map(|&x| x as f32).collect()
                })
                .collect())
        }
    }
}

type Frames = (Vec<f32>, Vec<f32>, Vec<[u32; 3]>);

fn read_skinned(doc: &Document, r: &AnimationRef, clip: &Clip, node: usize, opts: &ReadOptions) -> Result<Frames, GltfError> {
    let npath = format!("nodes[{node}]");
    let nj = &doc.list("nodes")[node];
    let s = get_index(nj, "skin", &doc.name, &npath)?.ok_or_else(|| doc.err(&npath, "node has no skin"))?;
    let joints = skin_joints(doc, s)?;
    let spath = format!("skins[{s}]");
    let ibm: Vec<Matrix4<f64>> = match get_index(&doc.list("skins")[s], "inverseBindMatrices", &doc.name, &spath)? {
        Some(a) => {
            let d = read_finite(doc, a, 16, &format!("{spath}.inverseBindMatrices"))?;
            if d.count < joints.len() {
                return Err(doc.err(&spath, format!("inverseBindMatrices has {} matrices for {} joints", d.count, joints.len())));
            }
            d.values.chunks_exact(16).map(|c| Matrix4::from_iterator(c.iter().map(|&x| x as f64))).collect()
        }
        None => vec![Matrix4::identity(); joints.len()],
    };
    let mut g = load_prim(doc, r.mesh, r.primitive, true, true)?;
    let v = g.positions.len() / 3;
    for (set, (j, _)) in g.skin_sets.iter().enumerate() {
        if let Some(k) = j.iter().position(|&x| x as usize >= joints.len()) {
            return Err(doc.err(
                format!("meshes[{}].primitives[{}].attributes.JOINTS_{set}", r.mesh, r.primitive),
                format!("vertex {} refers to joint {} but the skin has {} joints", k / 4, j[k], joints.len()),
            ));
        }
    }
    let times = fps_times(doc, clip.duration(), opts.fps.unwrap_or(DEFAULT_SKIN_FPS))?;
    check_size(doc, times.len(), v)?;
    let ws = if g.targets.is_empty() { Vec::new() } else { weights_at(doc, clip, r.mesh, node, g.targets.len(), &times)? };
    g.targets.plan(&ws);
    let parent = parents(doc)?;
    let mut out = Vec::with_capacity(times.len() * v * 3);
    let mut morphed = Vec::with_capacity(v * 3);
    for (f, &t) in times.iter().enumerate() {
        let mut pose = Pose::new(doc, Some(clip), &parent, t);
        let m = pose.global(node)?;
        let m_inv = m.try_inverse().ok_or_else(|| doc.err(&npath, format!("global transform is singular at t={t}")))?;
        let jm: Vec<Matrix4<f64>> =
            joints.iter().zip(&ibm).map(|(&j, b)| Ok(m_inv * pose.global(j)? * b)).collect::<Result<_, GltfError>>()?;
        morphed.clear();
        if g.targets.is_empty() {
            morphed.extend_from_slice(&g.positions);
        } else {
            g.targets.morph_frame(doc, f, &g.positions, &ws[f], &mut morphed)?;
        }
        for i in 0..v {
            let p = Vector4::new(morphed[3 * i] as f64, morphed[3 * i + 1] as f64, morphed[3 * i + 2] as f64, 1.0);
            let mut acc = Vector4::zeros();
            for (j, w) in &g.skin_sets {
                for k in 0..4 {
                    let wk = w[4 * i + k] as f64;
                    if wk != 0.0 {
                        acc += jm[j[4 * i + k] as usize] * p * wk;
                    }
                }
            }
            out.extend([acc.x as f32, acc.y as f32, acc.z as f32]);
        }
    }
    g.targets.check_unused(doc, &g.positions)?;
    Ok((times, out, g.triangles))
}

fn read_flipbook(doc: &Document, r: &AnimationRef, clip: &Clip, opts: &ReadOptions) -> Result<Frames, GltfError> {
    let c = r.clip.unwrap_or(0);
    let (times, shown) = flipbook(doc, clip, c)?.ok_or_else(|| doc.err(format!("animations[{c}]"), "clip is not a flipbook"))?;
    let (times, shown) = match opts.fps {
        Some(f) => {
            let ts = fps_times(doc, *times.last().unwrap_or(&0.0), f)?;
            let sh = ts.iter().map(|&t| shown[times.partition_point(|&x| x <= t).saturating_sub(1)]).collect();
            (ts, sh)
        }
        None => (times, shown),
    };
    let mut geoms: BTreeMap<usize, PrimGeom> = BTreeMap::new();
    let mut first_tris: Option<(usize, Vec<[u32; 3]>, usize)> = None;
    for &n in &shown {
        if geoms.contains_key(&n) {
            continue;
        }
        let m = get_index(&doc.list("nodes")[n], "mesh", &doc.name, &format!("nodes[{n}]"))?.unwrap_or(0);
        let g = load_prim(doc, m, r.primitive, false, false)?;
        match &first_tris {
            None => first_tris = Some((m, g.triangles.clone(), g.positions.len())),
            Some((m0, tris, len)) => {
                if *len != g.positions.len() {
                    return Err(doc.err(
                        format!("meshes[{m}].primitives[{}]", r.primitive),
                        format!("flipbook frame has {} vertices, meshes[{m0}] has {}", g.positions.len() / 3, len / 3),
                    ));
                }
                if *tris != g.triangles {
                    return Err(doc.err(
                        format!("meshes[{m}].primitives[{}]", r.primitive),
                        format!("flipbook frame connectivity differs from meshes[{m0}]"),
                    ));
                }
            }
        }
        geoms.insert(n, g);
    }
    let (_, triangles, len) = first_tris.ok_or_else(|| doc.err("", "flipbook without frames"))?;
    check_size(doc, shown.len(), len / 3)?;
    let mut pos = Vec::with_capacity(shown.len() * len);
    for n in &shown {
        pos.extend_from_slice(&geoms[n].positions);
    }
    Ok((times, pos, triangles))
}
