//! `coddyac compare`: rate–distortion of our codec against Draco (every frame its own mesh)
//! and meshopt (gltfpack `-cc`, glTF-Transform `meshopt`) on one animation.
//!
//! Every codec's decoded frames are brought back to the original's vertex layout (through a
//! vertex correspondence where the codec reorders or merges vertices, see [`nearest`]) and to
//! world space (the node's global transform, applied to the original too), then measured with
//! the project's KG and STED ([`crate::metrics`]). Outputs: `points.csv`, `points.json`,
//! `rd_sted.svg/png`, `rd_kg.svg/png` (with the default `tool` feature) and `report.md` (written by
//! the `report` and `chart` modules).

#[cfg(feature = "tool")]
mod chart;
pub(crate) mod draco;
mod meshopt;
pub mod nearest;
mod ours;
mod report;

pub use ours::{ladder, quick_ladder, Setting};

use crate::animation::Animation;
use crate::gltf::{Document, ReadOptions};
use crate::metrics::{StedContext, StedParams};
use crate::pipeline::{self, Loaded};
use nalgebra::{Matrix4, Quaternion, UnitQuaternion, Vector3};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Names of the codecs as they appear in the CSV, JSON, chart and report.
pub const OURS: &str = "coddyac";
pub const OURS_DEBLOCKED: &str = "coddyac+deblock";
/// Ours by rate control at the STED of a Draco point (`encode --target-sted S --reorder`).
pub const OURS_TARGETED: &str = "coddyac --target-sted";
pub const DRACO: &str = "draco";
pub const GLTFPACK: &str = "gltfpack -cc";
pub const GLTF_TRANSFORM: &str = "gltf-transform meshopt";

/// A failure of the comparison, naming the file (and the tool or step) it concerns.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    #[error(transparent)]
    Pipeline(#[from] pipeline::Error),
    #[error("{file}: {msg}")]
    Input { file: String, msg: String },
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{tool} on {file}: {msg}")]
    Tool { tool: String, file: String, msg: String },
    #[error("chart {path}: {msg}")]
    Chart { path: String, msg: String },
}

pub(crate) fn io_err(path: &Path) -> impl Fn(std::io::Error) -> CompareError + '_ {
    move |source| CompareError::Io { path: path.display().to_string(), source }
}

/// The external programs the comparison runs; `None` where one was not found.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Tools {
    pub draco_encoder: Option<PathBuf>,
    pub draco_decoder: Option<PathBuf>,
    pub gltfpack: Option<PathBuf>,
    pub gltf_transform: Option<PathBuf>,
}

impl Tools {
    /// Looks for each tool on PATH and in the project's tool folder (`tools/node_modules/.bin`
    /// under the current directory, beside the executable's checkout, and in this crate's
    /// source tree).
    pub fn find() -> Tools {
        let mut dirs: Vec<PathBuf> = std::env::var_os("PATH").map(|p| std::env::split_paths(&p).collect()).unwrap_or_default();
        dirs.push(PathBuf::from("tools/node_modules/.bin"));
        if let Ok(exe) = std::env::current_exe() {
            // target/release/coddyac → the checkout's tools folder.
            if let Some(root) = exe.parent().and_then(Path::parent).and_then(Path::parent) {
                dirs.push(root.join("tools/node_modules/.bin"));
            }
        }
        dirs.push(PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/tools/node_modules/.bin")));
        let find = |name: &str| dirs.iter().map(|d| d.join(name)).find(|p| p.is_file());
        Tools {
            draco_encoder: find("draco_encoder"),
            draco_decoder: find("draco_decoder"),
            gltfpack: find("gltfpack"),
            gltf_transform: find("gltf-transform"),
        }
    }

    /// Plain sentences for the report: which tools are missing and what is skipped.
    pub fn missing(&self) -> Vec<String> {
        let mut out = Vec::new();
        if self.draco_encoder.is_none() || self.draco_decoder.is_none() {
            out.push("Draco (draco_encoder/draco_decoder, Debian package `draco`) was not found on PATH: the Draco baseline is missing from this comparison.".into());
        }
        if self.gltf_transform.is_none() {
            out.push("glTF-Transform (`gltf-transform`, npm `@gltf-transform/cli` in tools/) was not found on PATH or in tools/node_modules/.bin: the meshopt baselines (gltfpack and glTF-Transform, which is also their decoder) are missing from this comparison.".into());
        } else if self.gltfpack.is_none() {
            out.push("gltfpack (npm `gltfpack` in tools/) was not found on PATH or in tools/node_modules/.bin: the gltfpack baseline is missing from this comparison.".into());
        }
        out
    }
}

/// What to run.
#[derive(Clone, Debug)]
pub struct Options {
    pub out: PathBuf,
    /// Few settings per codec (for tests and a first look).
    pub quick: bool,
    pub tools: Tools,
    /// Which codec families to run: any of "ours", "draco", "gltfpack", "meshopt".
    pub codecs: Vec<String>,
    /// Our settings; `None` takes [`ladder`] (or [`quick_ladder`] with `quick`).
    pub settings: Option<Vec<Setting>>,
    /// Draco `-qp` values; `None` takes 8 to 16 (10 and 12 with `quick`).
    pub draco_qp: Option<Vec<u8>>,
    /// gltfpack `-vp` values; `None` takes 8, 10, 12, 14, 16 (12 with `quick`).
    pub gltfpack_vp: Option<Vec<u8>>,
    /// Draco `-qp` values whose STED our rate control is asked to meet (with "ours" and
    /// "draco" both run); `None` takes 12.
    pub match_draco_qp: Option<Vec<u8>>,
}

impl Options {
    pub fn new(out: PathBuf) -> Options {
        Options { out, quick: false, tools: Tools::find(), codecs: FAMILIES.iter().map(|s| s.to_string()).collect(), settings: None, draco_qp: None, gltfpack_vp: None, match_draco_qp: None }
    }
    fn wants(&self, family: &str) -> bool {
        self.codecs.iter().any(|c| c == family)
    }
}

pub const FAMILIES: [&str; 4] = ["ours", "draco", "gltfpack", "meshopt"];

/// One rate–distortion point.
#[derive(Clone, Debug, Serialize)]
pub struct Point {
    pub codec: String,
    /// The setting, e.g. `-qp 12` or our ladder step.
    pub setting: String,
    /// The compared size in bytes (what `accounting` says).
    pub bytes: u64,
    pub accounting: String,
    /// Whole output file bytes where the codec writes a glTF file (ours, meshopt).
    pub file_bytes: Option<u64>,
    /// bytes × 8 / (V · F).
    pub bpfv: f64,
    pub kg: f64,
    pub sted: f64,
    pub sted_spatial: f64,
    pub sted_temporal: f64,
    pub encode_seconds: f64,
    pub decode_seconds: f64,
    /// How decoded vertices were matched to the original ones, and anything else to know.
    pub note: String,
}

/// The animation being compared, in world space, with what measuring it needs.
pub(crate) struct Subject {
    pub name: String,
    pub input: PathBuf,
    pub loaded: Loaded,
    /// Mesh space (as read) and world space (node transform applied).
    pub mesh_space: Animation,
    pub world: Animation,
    pub transform: Matrix4<f64>,
    pub ctx: StedContext<'static>,
}

impl Subject {
    pub fn vf(&self) -> usize {
        self.world.vertex_count * self.world.frame_count
    }

    /// KG and STED of decoded world-space frames in the original's layout.
    pub fn measure(&self, decoded: &Animation) -> Result<pipeline::Quality, CompareError> {
        Ok(pipeline::measure(&self.world, decoded, &self.ctx, &self.name)?)
    }

    pub fn point(&self, codec: &str, setting: String, bytes: u64, accounting: &str, q: &pipeline::Quality) -> Point {
        Point {
            codec: codec.into(),
            setting,
            bytes,
            accounting: accounting.into(),
            file_bytes: None,
            bpfv: bytes as f64 * 8.0 / self.vf().max(1) as f64,
            kg: q.kg,
            sted: q.sted,
            sted_spatial: q.sted_spatial,
            sted_temporal: q.sted_temporal,
            encode_seconds: 0.0,
            decode_seconds: 0.0,
            note: String::new(),
        }
    }
}

/// The static global transform of `node` (TRS or matrix, parents included).
pub(crate) fn global_transform(doc: &Document, node: Option<usize>) -> Result<Matrix4<f64>, CompareError> {
    let nodes = doc.list("nodes");
    let Some(mut n) = node else { return Ok(Matrix4::identity()) };
    let mut parent = vec![None; nodes.len()];
    for (i, nd) in nodes.iter().enumerate() {
        for c in nd.get("children").and_then(|c| c.as_array()).into_iter().flatten() {
            if let Some(c) = c.as_u64().map(|c| c as usize).filter(|&c| c < nodes.len()) {
                parent[c] = Some(i);
            }
        }
    }
    let bad = |n: usize, what: &str| CompareError::Input { file: doc.name.clone(), msg: format!("nodes[{n}].{what} is malformed") };
    let nums = |v: &serde_json::Value, len: usize| -> Option<Vec<f64>> {
        let a = v.as_array()?;
        (a.len() == len).then(|| a.iter().map(|x| x.as_f64()).collect::<Option<Vec<f64>>>()).flatten()
    };
    let mut m = Matrix4::identity();
    let mut guard = 0;
    loop {
        let nd = nodes.get(n).ok_or_else(|| CompareError::Input { file: doc.name.clone(), msg: format!("node {n} out of range") })?;
        let local = if let Some(mat) = nd.get("matrix") {
            Matrix4::from_column_slice(&nums(mat, 16).ok_or_else(|| bad(n, "matrix"))?)
        } else {
            let t = nd.get("translation").map(|v| nums(v, 3).ok_or_else(|| bad(n, "translation"))).transpose()?.unwrap_or(vec![0.0; 3]);
            let r = nd.get("rotation").map(|v| nums(v, 4).ok_or_else(|| bad(n, "rotation"))).transpose()?.unwrap_or(vec![0.0, 0.0, 0.0, 1.0]);
            let s = nd.get("scale").map(|v| nums(v, 3).ok_or_else(|| bad(n, "scale"))).transpose()?.unwrap_or(vec![1.0; 3]);
            let q = UnitQuaternion::from_quaternion(Quaternion::new(r[3], r[0], r[1], r[2]));
            Matrix4::new_translation(&Vector3::new(t[0], t[1], t[2])) * q.to_homogeneous() * Matrix4::new_nonuniform_scaling(&Vector3::new(s[0], s[1], s[2]))
        };
        m = local * m;
        match parent[n] {
            Some(p) if guard < nodes.len() => {
                n = p;
                guard += 1;
            }
            _ => break,
        }
    }
    Ok(m)
}

/// Applies a transform to every position (in f64, stored as f32).
pub(crate) fn transformed(a: &Animation, m: &Matrix4<f64>) -> Animation {
    let mut out = a.clone();
    if *m == Matrix4::identity() {
        return out;
    }
    for p in out.positions.chunks_exact_mut(3) {
        let v = m.transform_point(&nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64));
        p[0] = v.x as f32;
        p[1] = v.y as f32;
        p[2] = v.z as f32;
    }
    out
}

/// What `run` produced.
pub struct Summary {
    pub points: Vec<Point>,
    pub missing: Vec<String>,
    pub outputs: Vec<PathBuf>,
    pub report: PathBuf,
}

/// Runs the comparison on `input` and writes every output into `opts.out`.
pub fn run(input: &Path, opts: &Options) -> Result<Summary, CompareError> {
    let file = input.display().to_string();
    let loaded = pipeline::load(input, &ReadOptions::default())?;
    if loaded.items.len() != 1 {
        return Err(CompareError::Input {
            file,
            msg: format!("compare handles one animated primitive; this input has {} (convert or split it first)", loaded.items.len()),
        });
    }
    let (r, a) = &loaded.items[0];
    let transform = global_transform(&loaded.doc, r.node)?;
    let mesh_space = a.clone();
    let world = transformed(a, &transform);
    let ctx = StedContext::new_owned(&world, &StedParams::default()).map_err(|source| pipeline::Error::Metrics { file: file.clone(), source })?;
    let name = input.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "input".into());
    let subject = Subject { name, input: input.to_path_buf(), loaded, mesh_space, world, transform, ctx };
    std::fs::create_dir_all(&opts.out).map_err(io_err(&opts.out))?;
    let work = tempfile_dir(&opts.out)?;

    let mut points = Vec::new();
    let mut missing = Vec::new();
    if opts.wants("ours") {
        let settings = opts.settings.clone().unwrap_or_else(|| if opts.quick { quick_ladder() } else { ladder() });
        points.extend(ours::run(&subject, &settings)?);
    }
    if opts.wants("draco") {
        match (&opts.tools.draco_encoder, &opts.tools.draco_decoder) {
            (Some(enc), Some(dec)) => {
                let qps: Vec<u8> = opts.draco_qp.clone().unwrap_or_else(|| if opts.quick { vec![10, 12] } else { (8..=16).collect() });
                let draco = draco::run(&subject, enc, dec, &qps, &work.path)?;
                if opts.wants("ours") {
                    // Our stream at exactly Draco's STED, by rate control.
                    let matched = opts.match_draco_qp.clone().unwrap_or_else(|| vec![12]);
                    let targets: Vec<(String, f64)> = draco
                        .iter()
                        .filter(|p| matched.iter().any(|q| p.setting == format!("-qp {q}")))
                        .map(|p| (p.setting.clone(), p.sted))
                        .collect();
                    points.extend(ours::targeted(&subject, &targets)?);
                }
                points.extend(draco);
            }
            _ => missing.push(opts.tools.missing().into_iter().find(|m| m.starts_with("Draco")).unwrap_or_default()),
        }
    }
    let want_pack = opts.wants("gltfpack");
    let want_gt = opts.wants("meshopt");
    if want_pack || want_gt {
        match &opts.tools.gltf_transform {
            None => missing.push(opts.tools.missing().into_iter().find(|m| m.starts_with("glTF-Transform")).unwrap_or_default()),
            Some(gt) => {
                let src = meshopt::per_frame_input(&subject, &work.path)?;
                if want_pack {
                    match &opts.tools.gltfpack {
                        Some(gp) => {
                            let vps: Vec<u8> = opts.gltfpack_vp.clone().unwrap_or_else(|| if opts.quick { vec![12] } else { vec![8, 10, 12, 14, 16] });
                            points.extend(meshopt::gltfpack(&subject, gp, gt, &src, &vps, &work.path, &mut missing));
                        }
                        None => missing.push(opts.tools.missing().into_iter().find(|m| m.starts_with("gltfpack")).unwrap_or_default()),
                    }
                }
                if want_gt {
                    points.extend(meshopt::gltf_transform(&subject, gt, &src, &work.path, &mut missing));
                }
            }
        }
    }
    let outputs = report::write_all(&subject, &points, &missing, opts)?;
    Ok(Summary { points, missing, report: opts.out.join("report.md"), outputs })
}

/// A scratch folder inside the output folder, removed on drop.
pub(crate) struct Scratch {
    pub path: PathBuf,
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

fn tempfile_dir(out: &Path) -> Result<Scratch, CompareError> {
    let path = out.join(format!(".work-{}", std::process::id()));
    std::fs::create_dir_all(&path).map_err(io_err(&path))?;
    Ok(Scratch { path })
}

/// Runs an external program, returning an error with its stderr when it fails.
pub(crate) fn run_tool(tool: &Path, args: &[&std::ffi::OsStr], file: &str) -> Result<(), CompareError> {
    let out = std::process::Command::new(tool).args(args).output().map_err(|e| CompareError::Tool {
        tool: tool.display().to_string(),
        file: file.into(),
        msg: format!("cannot start: {e}"),
    })?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let so = String::from_utf8_lossy(&out.stdout);
        return Err(CompareError::Tool {
            tool: tool.display().to_string(),
            file: file.into(),
            msg: format!("exit {}: {}{}", out.status, err.trim(), if err.trim().is_empty() { so.trim().to_string() } else { String::new() }),
        });
    }
    Ok(())
}

/// Default output folder: `compare-out/NAME/`.
pub fn default_out(input: &Path) -> PathBuf {
    let stem = input.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "input".into());
    PathBuf::from("compare-out").join(stem)
}

/// For a loaded decoded animation in another vertex layout, the frames in the original's layout.
pub(crate) fn reindexed(subject: &Subject, decoded_positions: &[f32], map: &[u32], dv: usize, frames: usize) -> Animation {
    let v = subject.world.vertex_count;
    let mut out = subject.world.clone();
    for f in 0..frames {
        for (i, &m) in map.iter().enumerate() {
            let s = (f * dv + m as usize) * 3;
            out.positions[(f * v + i) * 3..(f * v + i) * 3 + 3].copy_from_slice(&decoded_positions[s..s + 3]);
        }
    }
    out
}
