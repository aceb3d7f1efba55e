//! The `coddyac` command: a thin shell over the library (`coddyac::pipeline`).
//!
//! Exit codes: 0 success, 1 bad input or a failed job, 2 usage error.

use clap::{Parser, Subcommand, ValueEnum};
use coddyac::codec::{rate, BasisSize, Params, Quality, DEFAULT_EDGE_FIT, DEFAULT_EDGE_METRIC, MAX_EDGE_METRIC};
use coddyac::deblock::DeblockParams;
use coddyac::gltf::{Document, ReadOptions};
use coddyac::metrics::{StedContext, StedParams};
use coddyac::pipeline::{self, DeblockMode, ItemReport};
use coddyac::{gltf, samples};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde_json::json;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// `println!` that ends the process quietly once stdout is closed (`coddyac … --json | head`):
/// the job is done by then, and the standard macro would panic on the closed pipe.
macro_rules! println {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        if let Err(e) = writeln!(std::io::stdout(), $($arg)*) {
            if e.kind() == std::io::ErrorKind::BrokenPipe {
                std::process::exit(0);
            }
            eprintln!("error: writing to stdout: {e}");
            std::process::exit(1);
        }
    }};
}

/// What encoding one input gave: (output path, bytes written, item reports), or the error.
type EncodeOutcome = std::result::Result<(PathBuf, u64, Vec<ItemReport>), String>;

#[derive(Parser)]
#[command(name = "coddyac", version, about = "Compress animated triangle meshes in glTF with clustered Coddyac and mesh deblocking.",
    long_about = "Compress animated triangle meshes in glTF (morph-target, skinned, per-frame and flipbook animations, \
or OBJ/PLY frame sequences) with clustered Coddyac: vertex trajectories clustered by k-means, a PCA basis per cluster, \
predicted and range-coded coefficients, Edgebreaker connectivity. The stream is stored in the glTF extension \
CODDYAC_mesh_animation_compression; `decode` writes standard glTF again, deblocked.\n\nExit codes: 0 success, 1 bad input or failed job, 2 usage error.")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args, Clone)]
struct ReadArgs {
    /// Pick one animation clip by name or index (default: every clip).
    #[arg(long)]
    animation: Option<String>,
    /// Resample at this many frames per second (default: key times for morph targets, 30 for skins).
    #[arg(long)]
    fps: Option<f32>,
}

impl ReadArgs {
    fn options(&self) -> ReadOptions {
        ReadOptions { fps: self.fps, animation: self.animation.clone() }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum QualityArg {
    Low,
    Medium,
    High,
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum DeblockArg {
    /// Signalled where the stream has flags, the paper's otherwise.
    Auto,
    /// No deblocking.
    Off,
    /// The paper's deblocking on every frame.
    Paper,
    /// Only the frames the encoder flagged (where deblocking lowers STED).
    Signalled,
    /// Deblocking with each cluster's transforms smoothed over ±2 frames.
    Smoothed,
}

impl DeblockArg {
    fn mode(self) -> Option<DeblockMode> {
        match self {
            DeblockArg::Auto => None,
            DeblockArg::Off => Some(DeblockMode::Off),
            DeblockArg::Paper => Some(DeblockMode::Paper),
            DeblockArg::Signalled => Some(DeblockMode::Signalled),
            DeblockArg::Smoothed => Some(DeblockMode::Smoothed),
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// List the animations a file holds: primitive, vertices, triangles, frames, clip, layout.
    Inspect {
        file: PathBuf,
        #[command(flatten)]
        read: ReadArgs,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Convert any supported input to standard per-frame glTF (.glb or .gltf by OUT's extension).
    Convert {
        input: PathBuf,
        #[arg(short, long)]
        output: PathBuf,
        #[command(flatten)]
        read: ReadArgs,
    },
    /// Compare a decoded animation with its original: KG, STED (spatial, temporal), vertex errors.
    Metrics {
        original: PathBuf,
        decoded: PathBuf,
        #[command(flatten)]
        read: ReadArgs,
        #[arg(long)]
        json: bool,
    },
    /// Compress animations into glTF with the CODDYAC_mesh_animation_compression extension.
    /// With several inputs, OUT is a folder and files are encoded in parallel.
    Encode {
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
        #[arg(short, long)]
        output: PathBuf,
        /// Preset for the settings below.
        #[arg(long, value_enum, default_value = "medium")]
        quality: QualityArg,
        /// Settings from a JSON file instead of the preset: a report of `encode --json` or
        /// `--report` (e.g. the settings rate control chose, to encode similar files with them
        /// without a search) or its `params` object. The flags below override it.
        #[arg(long, value_name = "FILE", conflicts_with_all = ["quality", "target"])]
        params: Option<PathBuf>,
        /// Tolerated PCA error (equation 3 of the paper: mean trajectory error / mean edge length).
        #[arg(long)]
        error: Option<f64>,
        /// Number of clusters K.
        #[arg(long)]
        clusters: Option<usize>,
        /// Feature-vector quantisation bits (step = bounding-box diagonal / 2^bits), in
        /// quarter bits: 12, 12.25, 12.5 or 12.75 (as rate control reports them).
        #[arg(long, value_parser = parse_bits, value_name = "BITS")]
        feature_bits: Option<(u8, i8)>,
        /// Basis quantisation bits, in quarter bits (10.25, …).
        #[arg(long, value_parser = parse_bits, value_name = "BITS")]
        basis_bits: Option<(u8, i8)>,
        /// Basis steps from the rate–distortion optimum (δ_c / (√V_c · rms_j)) instead of the
        /// coefficient-spread rule; the basis bits are then an offset from the optimum.
        #[arg(long)]
        rd_basis_steps: bool,
        /// How each cluster's basis size is chosen: `equation3` (the paper: one error
        /// threshold for all clusters) or `equal-slope[:RHO]` (vectors kept while their gain
        /// pays their cost; RHO, default 1, is a basis sample's bits over a coefficient's).
        #[arg(long, value_parser = parse_basis_sizes, value_name = "RULE")]
        basis_sizes: Option<BasisSize>,
        /// The PCA's metric: W > 0 chooses each cluster's basis for the trajectories' errors plus
        /// W² times those of their differences along edges, relative to each edge's length
        /// (what STED sees); 0 (the presets') for the paper's plain PCA of the trajectories.
        /// Rate control tries W (default 4) after its search with the plain PCA; 0 turns that off.
        #[arg(long, value_parser = parse_weight, value_name = "W")]
        edge_metric: Option<f64>,
        /// The feature vectors' fit: W > 0 moves them within each cluster's basis so that the
        /// error along edges, relative to each edge's length (what STED sees), weighs W times
        /// the vertices' own; 0 (the presets') for the paper's orthogonal projection. Rate
        /// control fits every trial with W (default 10) for STED and bpfv targets; 0 turns it off.
        /// Not with --target-kg, which never fits (the fit trades the vertices' error for the edges').
        #[arg(long, value_parser = parse_weight, value_name = "W", conflicts_with = "target_kg")]
        edge_fit: Option<f64>,
        /// Longest segment in frames.
        #[arg(long)]
        segment_frames: Option<usize>,
        /// Rate control: the lowest STED (after the decoder's deblocking) whose stream bpfv
        /// is at most this. Searches the PCA error, bits and cluster count itself.
        #[arg(long, group = "target", conflicts_with_all = ["quality", "error", "feature_bits", "basis_bits"])]
        target_bpfv: Option<f64>,
        /// Rate control: the smallest stream whose STED (after deblocking) is at most this.
        #[arg(long, group = "target", conflicts_with_all = ["quality", "error", "feature_bits", "basis_bits"])]
        target_sted: Option<f64>,
        /// Rate control: the smallest stream whose KG error is at most this.
        #[arg(long, group = "target", conflicts_with_all = ["quality", "error", "feature_bits", "basis_bits"])]
        target_kg: Option<f64>,
        /// KG bound kept by --target-bpfv and --target-sted (default 1; `inf` for none).
        #[arg(long, requires = "target")]
        max_kg: Option<f64>,
        /// Keep the uncompressed frames in the file too, so that loaders without the
        /// extension still play it (the extension is then optional: extensionsUsed only).
        #[arg(long)]
        fallback: bool,
        /// Renumber the vertices of each animated primitive (all its attributes and indices)
        /// into the order the stream codes them, which saves the stream's vertex order map.
        #[arg(long)]
        reorder: bool,
        #[command(flatten)]
        read: ReadArgs,
        /// Write the per-item report as JSON to this file.
        #[arg(long)]
        report: Option<PathBuf>,
        /// Print the report as JSON on stdout instead of the text summary.
        #[arg(long)]
        json: bool,
    },
    /// Decode a compressed file to standard per-frame glTF, deblocked by default.
    Decode {
        /// A file written by `coddyac encode` (.glb or .gltf).
        input: PathBuf,
        /// The standard glTF to write (.glb or .gltf), atomically; never the input.
        #[arg(short, long)]
        output: PathBuf,
        /// Border post-process (default: signalled where the stream has flags, the paper's otherwise).
        #[arg(long, value_enum, default_value = "auto")]
        deblock: DeblockArg,
        /// Short for --deblock off.
        #[arg(long)]
        no_deblock: bool,
        /// Print what was decoded as JSON on stdout instead of the summary line.
        #[arg(long)]
        json: bool,
    },
    /// Encode, decode and measure in one go; writes the decoded (deblocked) glTF.
    Roundtrip {
        input: PathBuf,
        #[arg(short, long)]
        output: PathBuf,
        #[arg(long, value_enum, default_value = "medium")]
        quality: QualityArg,
        #[command(flatten)]
        read: ReadArgs,
        #[arg(long)]
        report: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Rate–distortion against Draco (per frame) and meshopt (gltfpack -cc, glTF-Transform):
    /// CSV, JSON, SVG/PNG charts and a markdown report in OUT (default compare-out/NAME/).
    Compare {
        input: PathBuf,
        #[arg(long)]
        out: Option<PathBuf>,
        /// Few settings per codec (a first look, and the tests).
        #[arg(long)]
        quick: bool,
        /// Codec families to run (comma-separated): ours, draco, gltfpack, meshopt.
        #[arg(long, value_delimiter = ',', default_value = "ours,draco,gltfpack,meshopt")]
        codecs: Vec<String>,
    },
    /// Draw one frame as a PNG (software rasteriser, front view): coloured by cluster or by error
    /// against a reference; --compare draws decoded without deblocking | with deblocking | reference.
    Render {
        input: PathBuf,
        /// Frame index (0-based).
        #[arg(long, default_value_t = 0)]
        frame: usize,
        #[arg(short, long)]
        output: PathBuf,
        /// Vertex colours: cluster index palette (labels from the stream), or error against --reference.
        #[arg(long, value_enum, default_value = "clusters")]
        color: ColorArg,
        /// The original animation (for --color error and --compare).
        #[arg(long)]
        reference: Option<PathBuf>,
        /// Image size W×H (or WxH) in pixels.
        #[arg(long, default_value = "800x600", value_parser = parse_size)]
        size: (u32, u32),
        /// Three panels side by side: without deblocking | with deblocking | reference.
        #[arg(long)]
        compare: bool,
        /// Deblocking of a compressed input (with --compare: of the middle panel).
        #[arg(long, value_enum, default_value = "auto")]
        deblock: DeblockArg,
    },
    /// Benchmark: encode and decode seconds, vertex-frames per second, peak memory, threads;
    /// --decoders times Draco's and meshopt's decoders on the same animation; --scaling runs the large animation at 4 sizes.
    Bench(BenchArgs),
    /// Write one of the animations the project generates (twisting_bar, waving_cloth, bending_tube).
    Sample {
        name: String,
        #[arg(short, long)]
        output: PathBuf,
    },
}

#[derive(clap::Args)]
struct BenchArgs {
    /// Files, or generated samples such as large-100000x200.
    inputs: Vec<PathBuf>,
    /// Also time draco_decoder and gltf-transform (meshopt) decoding the same animation.
    #[arg(long)]
    decoders: bool,
    /// Run the large animation at several sizes (--size, default 4 sizes from 10^5 to 2·10^7 vertex-frames).
    #[arg(long)]
    scaling: bool,
    /// A scaling size VERTICESxFRAMES (repeatable).
    #[arg(long = "size", value_parser = coddyac::bench::parse_size)]
    sizes: Vec<(usize, usize)>,
    #[arg(long)]
    threads: Option<usize>,
    /// Decode runs per input; the best is reported.
    #[arg(long, default_value_t = 3)]
    repeat: usize,
    /// Scratch folder for --decoders.
    #[arg(long)]
    work: Option<PathBuf>,
    /// Internal: decode this compressed file and print this process's peak memory as JSON.
    #[arg(long, hide = true)]
    decode_peak: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum ColorArg {
    Clusters,
    Error,
}

fn parse_size(s: &str) -> std::result::Result<(u32, u32), String> {
    let (w, h) = s.split_once(['x', '×', 'X']).ok_or_else(|| format!("size {s:?}: expected W×H, e.g. 800x600"))?;
    let num = |t: &str| t.trim().parse::<u32>().map_err(|_| format!("size {s:?}: {t:?} is not a whole number"));
    Ok((num(w)?, num(h)?))
}

type Result<T> = std::result::Result<T, String>;

/// glibc's malloc raises its mmap threshold each time it frees a large mapped block (up to
/// 32 MiB), after which blocks of the frames' size come from its heaps and stay resident once
/// freed: on samba that kept ~80 MiB beyond the live heap at the peak. A fixed threshold turns
/// that adjustment off; it can only be set before the process starts (`GLIBC_TUNABLES`; the
/// crate has no unsafe code for `mallopt`), so the process runs itself once more with it.
/// Other C libraries ignore the variable; a failed exec just carries on. 64 KiB, not 128: crane's
/// rate control peaked at 56.9–61.0 MiB in four runs against 61.2–67.0 in four (the arenas'
/// free memory), for a little more system time; 32 KiB took a little more off but encodes ran
/// 10–25% slower.
#[cfg(target_os = "linux")]
fn with_fixed_mmap_threshold() {
    use std::os::unix::process::CommandExt;
    const TUNABLE: &str = "glibc.malloc.mmap_threshold";
    const THRESHOLD: u32 = 64 * 1024;
    let current = std::env::var("GLIBC_TUNABLES").unwrap_or_default();
    if current.contains(TUNABLE) {
        return;
    }
    let Ok(exe) = std::env::current_exe() else { return };
    let setting = format!("{TUNABLE}={THRESHOLD}");
    let tunables = if current.is_empty() { setting } else { format!("{current}:{setting}") };
    let mut args = std::env::args_os();
    let Some(arg0) = args.next() else { return };
    // Only returns on failure.
    let _ = std::process::Command::new(exe).arg0(arg0).args(args).env("GLIBC_TUNABLES", tunables).exec();
}

fn main() -> ExitCode {
    #[cfg(target_os = "linux")]
    with_fixed_mmap_threshold();
    let cli = Cli::parse();
    match run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

fn progress(len: u64, what: &str) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len);
    pb.set_style(ProgressStyle::with_template("{spinner} {msg} [{bar:30}] {pos}/{len} {elapsed}").unwrap_or_else(|_| ProgressStyle::default_bar()));
    pb.set_message(what.to_string());
    pb.enable_steady_tick(std::time::Duration::from_millis(120));
    pb
}

/// `--feature-bits` / `--basis-bits`: whole bits and quarters (12.75 → (12, 3)).
fn parse_bits(s: &str) -> std::result::Result<(u8, i8), String> {
    let x: f64 = s.trim().parse().map_err(|_| format!("`{s}` is not a number of bits"))?;
    let quarters = x * 4.0;
    if !(4.0..=96.0).contains(&quarters) || quarters.fract() != 0.0 {
        return Err(format!("`{s}`: bits must be a multiple of 0.25 in 1..=24"));
    }
    let q = quarters as i64;
    Ok(((q / 4) as u8, (q % 4) as i8))
}

/// `--edge-metric` and `--edge-fit`: a weight in 0..=1000 (`MAX_EDGE_METRIC`, which `MAX_EDGE_FIT` equals).
fn parse_weight(s: &str) -> std::result::Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(w) if w.is_finite() && (0.0..=MAX_EDGE_METRIC).contains(&w) => Ok(w),
        _ => Err(format!("{s:?}: the weight must be a number in 0..={MAX_EDGE_METRIC}")),
    }
}

/// `--basis-sizes`: `equation3`, `equal-slope` or `equal-slope:RHO`.
fn parse_basis_sizes(s: &str) -> std::result::Result<BasisSize, String> {
    match s.split_once(':') {
        None if s == "equation3" => Ok(BasisSize::Equation3),
        None if s == "equal-slope" => Ok(BasisSize::Lagrangian(1.0)),
        Some(("equal-slope", rho)) => match rho.parse::<f64>() {
            Ok(r) if r.is_finite() && r >= 0.0 => Ok(BasisSize::Lagrangian(r)),
            _ => Err(format!("`{rho}`: RHO must be a number ≥ 0")),
        },
        _ => Err(format!("`{s}`: expected equation3, equal-slope or equal-slope:RHO")),
    }
}

fn params_of(quality: QualityArg) -> Params {
    Params::preset(match quality {
        QualityArg::Low => Quality::Low,
        QualityArg::Medium => Quality::Medium,
        QualityArg::High => Quality::High,
    })
}

fn save(doc: &Document, path: &Path, inputs: &[&Path]) -> Result<()> {
    refuse_inputs(path, inputs)?;
    doc.save(path).map_err(|e| e.to_string())
}

/// An error if `path` is one of `inputs`.
fn refuse_inputs(path: &Path, inputs: &[&Path]) -> Result<()> {
    if inputs.iter().any(|i| coddyac::gltf::same_file(i, path)) {
        return Err(format!("{}: refusing to overwrite the input", path.display()));
    }
    Ok(())
}

fn write_report(path: &Path, value: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(|e| e.to_string())?;
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, text + "\n").map_err(|e| format!("{}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
}

fn print_items(file: &str, out_bytes: u64, reports: &[ItemReport]) {
    let vf: usize = reports.iter().map(|r| r.vertices * r.frames).sum();
    println!("{file}");
    for r in reports {
        println!(
            "  mesh {} primitive {} clip {:?}: V {} F {} clusters {} basis N {:?}",
            r.mesh, r.primitive, r.clip.as_deref().unwrap_or("-"), r.vertices, r.frames, r.clusters,
            r.basis_sizes.first().cloned().unwrap_or_default()
        );
        let s = &r.sections;
        println!(
            "    stream {} B (connectivity {}, labels {}, basis {}, features {}, deblock flags {}, times {}, header {}) = {:.4} bpfv",
            r.stream_bytes, s.connectivity, s.labels, s.basis, s.features, s.deblock, s.times, s.header, r.stream_bpfv
        );
        println!(
            "    KG {:.4}  STED {:.5} (s {:.5}, t {:.5})  encode {:.2}s decode {:.2}s",
            r.plain.kg, r.plain.sted, r.plain.sted_spatial, r.plain.sted_temporal, r.encode_seconds, r.decode_seconds
        );
        let signalled = match (&r.signalled, r.flagged_frames) {
            (Some(q), Some(n)) => format!("  signalled ({n} of {} frames): KG {:.4} STED {:.5}", r.frames, q.kg, q.sted),
            _ => String::new(),
        };
        println!(
            "    deblocked: paper KG {:.4} STED {:.5}  smoothed KG {:.4} STED {:.5}{signalled}",
            r.deblocked.kg, r.deblocked.sted, r.smoothed.kg, r.smoothed.sted
        );
        if let Some(rc) = &r.rate {
            println!("    rate control ({} trials, {:.2}s): chose {}", rc.trials.len(), rc.seconds, rc.reason);
            let front: Vec<String> =
                rc.frontier.iter().map(|&i| &rc.trials[i]).map(|t| format!("{:.3} bpfv/STED {:.4}/KG {:.3}", t.bpfv, t.sted, t.kg)).collect();
            println!("    frontier of the trials: {}", front.join(", "));
        }
    }
    if vf > 0 {
        println!("  file {out_bytes} B = {:.4} bpfv", out_bytes as f64 * 8.0 / vf as f64);
    }
}

fn run(command: Command) -> Result<()> {
    match command {
        Command::Inspect { file, read, json } => {
            let opts = read.options();
            let found: Vec<serde_json::Value> = if pipeline::is_sequence(&file) {
                let l = pipeline::load(&file, &opts).map_err(|e| e.to_string())?;
                l.items.iter().map(|(r, a)| item_json(r, a.frame_count)).collect()
            } else {
                let doc = Document::load(&file).map_err(|e| e.to_string())?;
                let refs = gltf::find_animations(&doc, &opts).map_err(|e| e.to_string())?;
                refs.iter().map(|r| item_json(r, r.frame_count)).collect()
            };
            if json {
                println!("{}", serde_json::to_string_pretty(&json!({"file": file, "animations": found})).unwrap_or_default());
            } else {
                println!("{}: {} animation(s)", file.display(), found.len());
                for f in &found {
                    println!(
                        "  mesh {} primitive {} clip {}: {} vertices, {} triangles, {} frames, {}",
                        f["mesh"], f["primitive"], f["clip"], f["vertices"], f["triangles"], f["frames"], f["layout"].as_str().unwrap_or("")
                    );
                }
            }
            Ok(())
        }
        Command::Convert { input, output, read } => {
            let t = Instant::now();
            // The input's morph targets are written again from the frames: not held twice.
            refuse_inputs(&output, &[&input])?;
            let l = pipeline::load_replacing(&input, &read.options()).map_err(|e| e.to_string())?;
            pipeline::convert_to_file(&l, &output).map_err(|e| e.to_string())?;
            let size = std::fs::metadata(&output).map(|m| m.len()).unwrap_or(0);
            println!("{} -> {}: {} animation(s), {size} B, {:.2}s", input.display(), output.display(), l.items.len(), t.elapsed().as_secs_f64());
            Ok(())
        }
        Command::Metrics { original, decoded, read, json } => {
            let opts = read.options();
            let a = pipeline::load(&original, &opts).map_err(|e| e.to_string())?;
            let b = pipeline::load(&decoded, &opts).map_err(|e| e.to_string())?;
            if a.items.len() != b.items.len() {
                return Err(format!("{} has {} animations, {} has {}", original.display(), a.items.len(), decoded.display(), b.items.len()));
            }
            let mut rows = Vec::new();
            for ((r, x), (_, y)) in a.items.iter().zip(&b.items) {
                let file = decoded.display().to_string();
                let ctx = StedContext::new(x, &StedParams::default()).map_err(|e| format!("{}: {e}", original.display()))?;
                let q = pipeline::measure(x, y, &ctx, &file).map_err(|e| e.to_string())?;
                rows.push(json!({"mesh": r.mesh, "primitive": r.primitive, "clip": r.clip_name, "metrics": q}));
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&rows).unwrap_or_default());
            } else {
                for r in &rows {
                    let m = &r["metrics"];
                    println!(
                        "mesh {} primitive {} clip {}: KG {:.6} STED {:.6} (spatial {:.6}, temporal {:.6}) max {:.6e} rms {:.6e}",
                        r["mesh"], r["primitive"], r["clip"], m["kg"].as_f64().unwrap_or(f64::NAN), m["sted"].as_f64().unwrap_or(f64::NAN),
                        m["sted_spatial"].as_f64().unwrap_or(f64::NAN), m["sted_temporal"].as_f64().unwrap_or(f64::NAN),
                        m["max_error"].as_f64().unwrap_or(f64::NAN), m["rms_error"].as_f64().unwrap_or(f64::NAN)
                    );
                }
            }
            Ok(())
        }
        Command::Encode {
            inputs,
            output,
            quality,
            params: params_file,
            error,
            clusters,
            feature_bits,
            basis_bits,
            rd_basis_steps,
            basis_sizes,
            edge_metric,
            edge_fit,
            segment_frames,
            target_bpfv,
            target_sted,
            target_kg,
            max_kg,
            fallback,
            reorder,
            read,
            report,
            json,
        } => {
            let mut params = match &params_file {
                Some(path) => {
                    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
                    pipeline::params_from_json(&text, &path.display().to_string()).map_err(|e| e.to_string())?
                }
                None => params_of(quality),
            };
            params.reorder_vertices |= reorder;
            if let Some(x) = error {
                params.pca_error = x;
            }
            if let Some(x) = clusters {
                params.clusters = x;
            }
            // Whole and quarter bits together: `--feature-bits 12` over a report's 12.5 is 12.
            if let Some((b, q)) = feature_bits {
                (params.feature_bits, params.feature_quarters) = (b, q);
            }
            if let Some((b, q)) = basis_bits {
                (params.basis_bits, params.basis_quarters) = (b, q);
            }
            params.rd_basis_steps |= rd_basis_steps;
            if let Some(x) = basis_sizes {
                params.basis_size = x;
            }
            if let Some(x) = edge_metric {
                params.edge_metric_weight = x;
            }
            if let Some(x) = edge_fit {
                params.edge_fit_weight = x;
            }
            if let Some(x) = segment_frames {
                params.segment_frames = x;
            }
            let target = match (target_bpfv, target_sted, target_kg) {
                (Some(b), _, _) => Some(rate::Target::Bpfv(b)),
                (_, Some(s), _) => Some(rate::Target::Sted(s)),
                (_, _, Some(g)) => Some(rate::Target::Kg(g)),
                _ => None,
            };
            let settings = match target {
                None => pipeline::Settings::Fixed(params.clone()),
                Some(target) => pipeline::Settings::Target(rate::RateOptions {
                    target,
                    max_kg: match max_kg {
                        Some(m) if m.is_infinite() && m > 0.0 => None,
                        Some(m) => Some(m),
                        None => Some(rate::DEFAULT_MAX_KG),
                    },
                    base: params.clone(),
                    fixed_clusters: clusters.is_some(),
                    edge_metric: edge_metric.unwrap_or(DEFAULT_EDGE_METRIC),
                    edge_fit: edge_fit.unwrap_or(DEFAULT_EDGE_FIT),
                    progress: None,
                }),
            };
            let many = inputs.len() > 1 || output.is_dir();
            if many {
                std::fs::create_dir_all(&output).map_err(|e| format!("{}: {e}", output.display()))?;
            }
            let opts = read.options();
            let pb = progress(inputs.len() as u64, "encoding");
            let results: Vec<(PathBuf, EncodeOutcome)> = inputs
                .par_iter()
                .map(|input| {
                    let out = if many {
                        let stem = input.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
                        output.join(format!("{stem}.glb"))
                    } else {
                        output.clone()
                    };
                    // Rate control's trials on the bar: a search takes tens of seconds.
                    let settings = match &settings {
                        pipeline::Settings::Target(o) if !pb.is_hidden() => {
                            let (bar, name) = (pb.clone(), input.display().to_string());
                            let report = move |t: &rate::TrialProgress| {
                                let best = t.best_bytes.map_or("none yet".to_string(), |b| format!("{b} B"));
                                bar.set_message(format!("{name}: rate control, trial {} ({}/{} of the budget), best {best}, {}", t.trials, t.spent, t.budget, t.stage));
                            };
                            pipeline::Settings::Target(rate::RateOptions { progress: Some(rate::Progress(std::sync::Arc::new(report))), ..o.clone() })
                        }
                        other => other.clone(),
                    };
                    let r = (|| {
                        refuse_inputs(&out, &[input])?;
                        let l = pipeline::load_replacing(input, &opts).map_err(|e| e.to_string())?;
                        let reports = pipeline::encode_to_file(l, &settings, &input.display().to_string(), fallback, &out).map_err(|e| e.to_string())?;
                        let size = std::fs::metadata(&out).map(|m| m.len()).unwrap_or(0);
                        Ok((out, size, reports))
                    })();
                    pb.inc(1);
                    (input.clone(), r)
                })
                .collect();
            pb.finish_and_clear();
            let mut failed = 0;
            let mut all = Vec::new();
            for (input, r) in &results {
                match r {
                    Ok((out, size, reports)) => {
                        if !json {
                            print_items(&format!("{} -> {}", input.display(), out.display()), *size, reports);
                        }
                        let settings = match &target {
                            None => json!({"params": params}),
                            Some(t) => json!({"target": t}),
                        };
                        let mut entry = json!({"input": input, "output": out, "bytes": size, "items": reports});
                        if let (Some(e), Some(s)) = (entry.as_object_mut(), settings.as_object()) {
                            e.extend(s.clone());
                        }
                        all.push(entry);
                    }
                    Err(e) => {
                        failed += 1;
                        eprintln!("error: {e}");
                        all.push(json!({"input": input, "error": e}));
                    }
                }
            }
            let value = json!({"files": all});
            if let Some(p) = report {
                write_report(&p, &value)?;
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&value).unwrap_or_default());
            } else {
                println!("encoded {} of {} file(s)", results.len() - failed, results.len());
            }
            if failed > 0 {
                return Err(format!("{failed} file(s) failed"));
            }
            Ok(())
        }
        Command::Decode { input, output, deblock, no_deblock, json } => {
            let t = Instant::now();
            let mode = if no_deblock { Some(DeblockMode::Off) } else { deblock.mode() };
            refuse_inputs(&output, &[&input])?;
            // A fallback's uncompressed frames, which decoding replaces, are never read in.
            let doc = pipeline::load_for_decoding(&input).map_err(|e| e.to_string())?;
            // The frames go straight into the file's morph targets, a window at a time.
            let streams = pipeline::decode_to_file(doc, mode, &DeblockParams::default(), &output).map_err(|e| e.to_string())?;
            let seconds = t.elapsed().as_secs_f64();
            let output_bytes = std::fs::metadata(&output).map(|m| m.len()).unwrap_or(0);
            if json {
                let value = json!({"input": input, "output": output, "output_bytes": output_bytes, "seconds": seconds, "streams": streams});
                println!("{}", serde_json::to_string_pretty(&value).unwrap_or_default());
                return Ok(());
            }
            let how = mode.map_or("auto (signalled where flagged, else paper)".to_string(), |m| format!("{m:?}").to_lowercase());
            println!("{} -> {}: {} stream(s) decoded, deblocking {how}, {output_bytes} B, {seconds:.2}s", input.display(), output.display(), streams.len());
            for s in &streams {
                println!(
                    "  mesh {} primitive {}: {} vertices × {} frames from {} B, deblocked {}",
                    s.mesh,
                    s.primitive,
                    s.vertices,
                    s.frames,
                    s.stream_bytes,
                    format!("{:?}", s.deblock).to_lowercase()
                );
            }
            Ok(())
        }
        Command::Roundtrip { input, output, quality, read, report, json } => {
            let params = params_of(quality);
            refuse_inputs(&output, &[&input])?;
            // As `encode` and `decode` do it: the input's morph targets dropped once read, the
            // decoded deltas never held.
            let l = pipeline::load_replacing(&input, &read.options()).map_err(|e| e.to_string())?;
            let (compressed, reports) = pipeline::encode(&l, &params, &input.display().to_string()).map_err(|e| e.to_string())?;
            drop(l);
            let compressed_bytes = compressed.to_glb().map_err(|e| e.to_string())?.len() as u64;
            pipeline::decode_to_file(compressed, None, &DeblockParams::default(), &output).map_err(|e| e.to_string())?;
            let value = json!({"input": input, "output": output, "compressed_bytes": compressed_bytes, "params": params, "items": reports});
            if let Some(p) = report {
                write_report(&p, &value)?;
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&value).unwrap_or_default());
            } else {
                print_items(&format!("{} -> {}", input.display(), output.display()), compressed_bytes, &reports);
            }
            Ok(())
        }
        Command::Compare { input, out, quick, codecs } => {
            if let Some(bad) = codecs.iter().find(|c| !coddyac::compare::FAMILIES.contains(&c.as_str())) {
                return Err(format!("unknown codec family {bad:?}; known: {}", coddyac::compare::FAMILIES.join(", ")));
            }
            let mut opts = coddyac::compare::Options::new(out.unwrap_or_else(|| coddyac::compare::default_out(&input)));
            opts.quick = quick;
            opts.codecs = codecs;
            let s = coddyac::compare::run(&input, &opts).map_err(|e| e.to_string())?;
            for m in &s.missing {
                println!("missing: {m}");
            }
            for p in &s.points {
                println!("{:<24} {:<22} {:>10} B {:>8.4} bpfv  KG {:>8.4}  STED {:.5}", p.codec, p.setting, p.bytes, p.bpfv, p.kg, p.sted);
            }
            println!("report: {}", s.report.display());
            Ok(())
        }
        Command::Render { input, frame, output, color, reference, size, compare, deblock } => {
            use coddyac::render;
            let req = render::RenderRequest {
                input: input.clone(),
                frame,
                color: match color {
                    ColorArg::Clusters => render::ColorBy::Clusters,
                    ColorArg::Error => render::ColorBy::Error,
                },
                reference,
                width: size.0,
                height: size.1,
                compare,
                deblock: deblock.mode(),
            };
            let img = render::render_file(&req).map_err(|e| e.to_string())?;
            render::write_png(&img, &output).map_err(|e| e.to_string())?;
            println!("{} frame {frame} -> {} ({}×{})", input.display(), output.display(), size.0, size.1);
            Ok(())
        }
        Command::Bench(a) => {
            if let Some(p) = a.decode_peak {
                println!("{}", coddyac::bench::decode_peak(&p)?);
                return Ok(());
            }
            if a.inputs.is_empty() && !a.scaling {
                return Err("bench: give input files (or sample names) or --scaling".into());
            }
            let req = coddyac::bench::Request { inputs: a.inputs, decoders: a.decoders, scaling: a.scaling, sizes: a.sizes, threads: a.threads, repeat: a.repeat, work: a.work, decode_peak: None };
            let o = coddyac::bench::run(&req)?;
            if a.json {
                println!("{}", serde_json::to_string_pretty(&o).map_err(|e| e.to_string())?);
            } else {
                print!("{}", coddyac::bench::describe_outcome(&o));
            }
            Ok(())
        }
        Command::Sample { name, output } => {
            let a = samples::generate(&name).ok_or_else(|| format!("unknown sample {name:?}; known: {}", samples::NAMES.join(", ")))?;
            let doc = gltf::document_from_animation(&a, &name).map_err(|e| e.to_string())?;
            save(&doc, &output, &[])?;
            println!("{name}: {} vertices, {} triangles, {} frames -> {}", a.vertex_count, a.triangles.len(), a.frame_count, output.display());
            Ok(())
        }
    }
}

fn item_json(r: &gltf::AnimationRef, frames: usize) -> serde_json::Value {
    json!({
        "mesh": r.mesh, "primitive": r.primitive, "node": r.node, "clip": r.clip_name, "clip_index": r.clip,
        "vertices": r.vertex_count, "triangles": r.triangle_count, "frames": frames, "layout": r.layout.describe(),
    })
}
