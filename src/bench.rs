//! `coddyac bench`: whole-command figures (encode and decode seconds, vertex-frames per second,
//! peak resident memory, threads), the decode-time comparison with Draco's decoder and
//! gltfpack/glTF-Transform meshopt on the same animation, and the scaling run on the
//! generated large animation ([`crate::samples::large`]).
//!
//! Peak memory is the kernel's high-water mark of this process (`VmHWM` in
//! `/proc/self/status`), reset before each phase through `/proc/self/clear_refs` so that each
//! phase reports its own peak; where either is missing (not Linux) the figure is `None`.

use crate::animation::Animation;
use crate::codec::{self, DecodeTimes, Params};
use crate::compare::{self, CompareError, Tools};
use crate::deblock::DeblockParams;
use crate::gltf::{extension, Document, ReadOptions};
use crate::pipeline::{self, Loaded};
use serde::Serialize;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Peak resident memory of this process in bytes since the last [`reset_peak_rss`].
pub fn peak_rss() -> Option<u64> {
    status_kib("VmHWM:").map(|k| k * 1024)
}

/// Current resident memory of this process in bytes.
pub fn current_rss() -> Option<u64> {
    status_kib("VmRSS:").map(|k| k * 1024)
}

fn status_kib(key: &str) -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    s.lines().find(|l| l.starts_with(key))?.split_whitespace().nth(1)?.parse().ok()
}

/// Sets the high-water mark back to the current resident size (Linux ≥ 4.0). Returns false
/// where that is not possible: peaks then include earlier phases.
pub fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// Wall-clock seconds of the decode path, stage by stage.
#[derive(Clone, Debug, Default, Serialize)]
pub struct DecodeStages {
    /// GLB/JSON parse of the compressed file.
    pub parse: f64,
    /// Codec stages (see [`DecodeTimes`]), summed over the streams.
    pub codec: DecodeTimes,
    pub deblock: f64,
    /// Filling the standard glTF accessors (morph targets) and serialising the GLB.
    pub write: f64,
}

/// Whole-command figures for one input.
#[derive(Clone, Debug, Serialize)]
pub struct FileBench {
    pub file: String,
    pub threads: usize,
    /// Animated primitives (clips) in the file.
    pub items: usize,
    /// Summed over the items.
    pub vertices: usize,
    pub vertex_frames: u64,
    /// Bytes of the input's frames as float32 (vertex-frames × 12).
    pub float32_bytes: u64,
    pub load_seconds: f64,
    /// The codec's encoder alone, summed over the items.
    pub encode_seconds: f64,
    /// What `coddyac encode` does after loading: encoder, its report's decodes and metrics, GLB
    /// (`None` in the scaling run, which builds the file without the report: [`compress`]).
    pub encode_command_seconds: Option<f64>,
    pub encode_vertex_frames_per_second: f64,
    pub encode_peak_rss_bytes: Option<u64>,
    pub stream_bytes: u64,
    pub compressed_file_bytes: u64,
    /// What `coddyac decode` does, in memory: parse, decode, deblock (default mode), fill, GLB,
    /// the frames made a window at a time ([`decode_windowed`]). Best of `repeat`.
    pub decode_seconds: f64,
    pub decode_vertex_frames_per_second: f64,
    /// The same work with every frame made at once ([`decode_staged`], `pipeline::decode`),
    /// which times each stage apart (the windowed decode interleaves them). Best of `repeat`.
    pub decode_staged_seconds: f64,
    /// Stages of the best staged decode run.
    pub decode_stages: DecodeStages,
    /// Time to write the decoded float32 frames into fresh memory (the floor of any decoder).
    pub write_frames_seconds: f64,
    /// decode_seconds / write_frames_seconds.
    pub decode_over_write_frames: f64,
    /// Time to write them into memory already written once (no page faults: bandwidth alone),
    /// the stricter floor; it does not depend on how the allocator hands out fresh pages.
    pub write_frames_touched_seconds: f64,
    /// decode_seconds / write_frames_touched_seconds.
    pub decode_over_write_frames_touched: f64,
    /// Peak resident memory of the decode: of a fresh `coddyac` process decoding the compressed
    /// file (`decode_peak_fresh_process`), else of this process after a reset of its high-water mark.
    pub decode_peak_rss_bytes: Option<u64>,
    pub decode_peak_fresh_process: bool,
    pub encode_peak_over_float32: Option<f64>,
    pub decode_peak_over_float32: Option<f64>,
    pub repeat: usize,
}

/// What to run.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    pub params: Params,
    /// Time the whole encode command too (else the compressed file comes from [`compress`]).
    pub whole_command: bool,
    /// Decode runs; the best is reported.
    pub repeat: usize,
}

impl Default for BenchOptions {
    fn default() -> Self {
        BenchOptions { params: Params::default(), whole_command: true, repeat: 3 }
    }
}

fn ratio(a: Option<u64>, b: u64) -> Option<f64> {
    a.map(|a| a as f64 / b.max(1) as f64)
}

fn per_second(n: u64, s: f64) -> f64 {
    if s > 0.0 { n as f64 / s } else { 0.0 }
}

/// Decodes a compressed GLB in memory as `coddyac decode` does (`pipeline::decode_document`:
/// each stream's frames made, deblocked and written a window at a time); returns the GLB.
pub fn decode_windowed(compressed: &[u8], name: &str) -> Result<(Vec<u8>, Vec<pipeline::DecodedStream>), pipeline::Error> {
    let doc = Document::from_slice(compressed, None, name)?;
    let (out, streams) = pipeline::decode_document(&doc, None, &DeblockParams::default())?;
    drop(doc);
    Ok((out.into_glb()?, streams))
}

/// Decodes a compressed GLB in memory with every frame made at once (`pipeline::decode`: the
/// file `coddyac decode` writes), timing each stage. Returns the output GLB, the frames of
/// each stream and the stage times.
pub fn decode_staged(compressed: &[u8], name: &str) -> Result<(Vec<u8>, Vec<Animation>, DecodeStages), pipeline::Error> {
    let mut st = DecodeStages::default();
    let t = Instant::now();
    let doc = Document::from_slice(compressed, None, name)?;
    let streams = pipeline::streams_to_decode(&doc)?;
    st.parse = t.elapsed().as_secs_f64();
    let mut decoded = Vec::with_capacity(streams.len());
    for (at, s) in streams {
        let (mut d, times) = codec::decode_timed(&s.bytes).map_err(|source| pipeline::Error::Codec { file: at.clone(), source })?;
        add_times(&mut st.codec, &times);
        let t = Instant::now();
        pipeline::deblock_decoded(&mut d, None, &DeblockParams::default(), &at)?;
        st.deblock += t.elapsed().as_secs_f64();
        decoded.push((s, d.animation));
    }
    let t = Instant::now();
    let mut out = doc;
    extension::fill(&mut out, &decoded)?;
    let glb = out.into_glb()?;
    st.write = t.elapsed().as_secs_f64();
    Ok((glb, decoded.into_iter().map(|d| d.1).collect(), st))
}

fn add_times(a: &mut DecodeTimes, b: &DecodeTimes) {
    a.connectivity += b.connectivity;
    a.labels += b.labels;
    a.entropy += b.entropy;
    a.reconstruction += b.reconstruction;
    a.layout += b.layout;
}

/// Seconds to write `frames` into freshly allocated memory (page faults included, as a
/// decoder that allocates its output pays them): the floor of any decoder's time.
pub fn write_frames_seconds(frames: &[f32], repeat: usize) -> f64 {
    write_frames(frames, repeat, false)
}

/// [`write_frames_seconds`] into one buffer written once beforehand (no page faults).
pub fn write_frames_touched_seconds(frames: &[f32], repeat: usize) -> f64 {
    write_frames(frames, repeat, true)
}

fn write_frames(frames: &[f32], repeat: usize, touched: bool) -> f64 {
    let mut buffer = if touched { frames.to_vec() } else { Vec::new() };
    let mut best = f64::INFINITY;
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        if touched {
            buffer.copy_from_slice(frames);
            std::hint::black_box(&buffer);
        } else {
            let mut out = vec![0f32; frames.len()];
            out.copy_from_slice(frames);
            std::hint::black_box(&out);
        }
        best = best.min(t.elapsed().as_secs_f64());
    }
    best
}

/// Peak resident memory of `coddyac decode`'s work (read the compressed file, decode, deblock,
/// fill, serialise) in a fresh process: this executable run as `bench --decode-peak FILE`,
/// where this executable is `coddyac`; `None` otherwise (e.g. inside a test binary).
pub fn decode_peak_in_child(compressed: &Path) -> Option<u64> {
    let exe = std::env::current_exe().ok()?;
    if exe.file_stem()? != "coddyac" {
        return None;
    }
    let out = std::process::Command::new(exe).arg("bench").arg("--decode-peak").arg(compressed).output().ok()?;
    if !out.status.success() {
        return None;
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).ok()?;
    v.get("peak_rss_bytes")?.as_u64()
}

/// The child's side of [`decode_peak_in_child`]: decodes `path` to a GLB beside it as
/// `coddyac decode` does ([`pipeline::decode_to_file`]), removes that, and reports this
/// process's peak.
pub fn decode_peak(path: &Path) -> Result<serde_json::Value, String> {
    let t = Instant::now();
    let doc = Document::load(path).map_err(|e| e.to_string())?;
    let out = path.with_extension("decoded.glb");
    let decoded = pipeline::decode_to_file(doc, None, &DeblockParams::default(), &out);
    let seconds = t.elapsed().as_secs_f64();
    let output_bytes = std::fs::metadata(&out).map(|m| m.len()).unwrap_or(0);
    let _ = std::fs::remove_file(&out);
    let streams = decoded.map_err(|e| e.to_string())?;
    let vf: usize = streams.iter().map(|s| s.vertices * s.frames).sum();
    Ok(serde_json::json!({"file": path, "seconds": seconds, "output_bytes": output_bytes, "vertex_frames": vf, "peak_rss_bytes": peak_rss()}))
}

/// The compressed file as `coddyac encode` writes it, without the report's extra decodes and
/// metrics (one decode per item, default deblocking, for the accessors' bounds): for the
/// scaling run, where the full command would dominate the run time.
pub fn compress(loaded: &Loaded, params: &Params, file: &str) -> Result<Vec<u8>, pipeline::Error> {
    let cerr = |source| pipeline::Error::Codec { file: file.to_string(), source };
    let mut doc = pipeline::to_per_frame(loaded)?;
    let slots = extension::locate(&doc, &loaded.items)?;
    let mut streams = Vec::new();
    let mut decoded = Vec::new();
    for (_, a) in &loaded.items {
        let bytes = codec::encode(a, params).map_err(cerr)?;
        let mut d = codec::decode(&bytes).map_err(cerr)?;
        pipeline::deblock_decoded(&mut d, None, &DeblockParams::default(), file)?;
        streams.push(bytes);
        decoded.push(d.animation);
    }
    let attachments: Vec<extension::Attachment> =
        slots.into_iter().zip(streams).zip(&decoded).map(|((slots, stream), decoded)| extension::Attachment { slots, stream, decoded }).collect();
    extension::attach(&mut doc, &attachments)?;
    Ok(doc.to_glb()?)
}

/// Benchmarks one input file: load, encode (codec alone and the whole command), decode.
pub fn bench_file(path: &Path, opts: &BenchOptions) -> Result<FileBench, pipeline::Error> {
    let file = path.display().to_string();
    let t = Instant::now();
    // As `coddyac encode` loads it: the targets' data are in the items only.
    let loaded = pipeline::load_replacing(path, &ReadOptions::default())?;
    let load_seconds = t.elapsed().as_secs_f64();
    bench_loaded(loaded, &file, load_seconds, opts)
}

/// Benchmarks an animation already in memory (e.g. a generated one) as if loaded from a file:
/// it is written to a GLB, dropped, and read back from memory (so the memory figures see what
/// a command would hold, not the caller's copy beside it). Unlike a file, whose binary chunk
/// `coddyac encode` reads a range at a time ([`pipeline::load_replacing`]), the GLB's bytes are
/// held beside the frames while these are read.
pub fn bench_animation(anim: Animation, name: &str, opts: &BenchOptions) -> Result<FileBench, pipeline::Error> {
    let doc = crate::gltf::document_from_animation(&anim, name)?;
    drop(anim);
    let glb = doc.to_glb()?;
    drop(doc);
    let t = Instant::now();
    let doc = Document::from_vec(glb, None, name)?;
    let refs = crate::gltf::find_animations(&doc, &ReadOptions::default())?;
    let items = refs
        .into_iter()
        .map(|r| crate::gltf::read_animation(&doc, &r, &ReadOptions::default()).map(|a| (r, a)))
        .collect::<Result<Vec<_>, _>>()?;
    let mut loaded = Loaded { doc, items, input_bytes: 0 };
    loaded.drop_replaced_data()?;
    bench_loaded(loaded, name, t.elapsed().as_secs_f64(), opts)
}

fn bench_loaded(loaded: Loaded, file: &str, load_seconds: f64, opts: &BenchOptions) -> Result<FileBench, pipeline::Error> {
    let vertex_frames: u64 = loaded.items.iter().map(|(_, a)| (a.vertex_count * a.frame_count) as u64).sum();
    let vertices = loaded.items.iter().map(|(_, a)| a.vertex_count).sum();
    let float32_bytes = vertex_frames * 12;
    let items = loaded.items.len();

    // The encoder alone: its peak over what the loaded input already holds.
    reset_peak_rss();
    let mut encode_seconds = 0.0;
    let mut stream_bytes = 0u64;
    for (_, a) in &loaded.items {
        let t = Instant::now();
        let e = codec::encode(a, &opts.params).map_err(|source| pipeline::Error::Codec { file: file.to_string(), source })?;
        encode_seconds += t.elapsed().as_secs_f64();
        stream_bytes += e.len() as u64;
    }
    let encode_peak_rss_bytes = peak_rss();
    // The whole encode command after loading.
    let t = Instant::now();
    let (compressed, encode_command_seconds) = if opts.whole_command {
        (pipeline::encode(&loaded, &opts.params, file)?.0.to_glb()?, Some(t.elapsed().as_secs_f64()))
    } else {
        (compress(&loaded, &opts.params, file)?, None)
    };
    drop(loaded);

    // Decode from a state that holds only the compressed bytes.
    let mut best: Option<(f64, DecodeStages)> = None;
    let mut decode_peak_rss_bytes = None;
    let mut decode_seconds = f64::INFINITY;
    for _ in 0..opts.repeat.max(1) {
        reset_peak_rss();
        let t = Instant::now();
        let (glb, _) = decode_windowed(&compressed, file)?;
        decode_seconds = decode_seconds.min(t.elapsed().as_secs_f64());
        decode_peak_rss_bytes = decode_peak_rss_bytes.max(peak_rss());
        drop(glb);
    }
    let mut frames = Vec::new();
    for _ in 0..opts.repeat.max(1) {
        drop(std::mem::take(&mut frames));
        let t = Instant::now();
        let (glb, anims, stages) = decode_staged(&compressed, file)?;
        let s = t.elapsed().as_secs_f64();
        drop(glb);
        frames = anims;
        if best.as_ref().map_or(true, |b| s < b.0) {
            best = Some((s, stages));
        }
    }
    let (decode_staged_seconds, decode_stages) = best.unwrap_or_default();
    // A fresh process gives the clean figure (this one's allocator keeps freed memory).
    let mut decode_peak_fresh_process = false;
    let scratch = std::env::temp_dir().join(format!("coddyac-bench-{}.cdy.glb", std::process::id()));
    if std::fs::write(&scratch, &compressed).is_ok() {
        if let Some(p) = decode_peak_in_child(&scratch) {
            decode_peak_rss_bytes = Some(p);
            decode_peak_fresh_process = true;
        }
        let _ = std::fs::remove_file(&scratch);
    }
    let write_frames = frames.iter().map(|a| write_frames_seconds(&a.positions, opts.repeat)).sum::<f64>();
    let write_touched = frames.iter().map(|a| write_frames_touched_seconds(&a.positions, opts.repeat.max(3))).sum::<f64>();
    Ok(FileBench {
        file: file.to_string(),
        threads: rayon::current_num_threads(),
        items,
        vertices,
        vertex_frames,
        float32_bytes,
        load_seconds,
        encode_seconds,
        encode_command_seconds,
        encode_vertex_frames_per_second: per_second(vertex_frames, encode_seconds),
        encode_peak_rss_bytes,
        stream_bytes,
        compressed_file_bytes: compressed.len() as u64,
        decode_seconds,
        decode_vertex_frames_per_second: per_second(vertex_frames, decode_seconds),
        decode_staged_seconds,
        decode_stages,
        write_frames_seconds: write_frames,
        decode_over_write_frames: if write_frames > 0.0 { decode_seconds / write_frames } else { 0.0 },
        write_frames_touched_seconds: write_touched,
        decode_over_write_frames_touched: if write_touched > 0.0 { decode_seconds / write_touched } else { 0.0 },
        decode_peak_rss_bytes,
        decode_peak_fresh_process,
        encode_peak_over_float32: ratio(encode_peak_rss_bytes, float32_bytes),
        decode_peak_over_float32: ratio(decode_peak_rss_bytes, float32_bytes),
        repeat: opts.repeat.max(1),
    })
}

/// Our decode against Draco's and meshopt's on the same animation.
#[derive(Clone, Debug, Serialize)]
pub struct DecoderComparison {
    pub file: String,
    pub vertices: usize,
    pub frames: usize,
    pub threads: usize,
    /// Ours: read the compressed .glb, decode, deblock (default), fill, write the .glb. Best of `repeat`.
    pub ours_seconds: f64,
    pub ours_bytes: u64,
    /// Ours without deblocking (same steps otherwise).
    pub ours_no_deblock_seconds: f64,
    /// `draco_decoder` on every frame's .drc (`-qp 14 -cl 7`), `threads` processes at a time, writing PLY.
    pub draco_seconds: Option<f64>,
    /// The same number of `draco_decoder` runs on a one-triangle file: process start-up and exit.
    pub draco_startup_seconds: Option<f64>,
    /// Draco's decoder as a library call (PyPI DracoPy, `tools/draco-decode-time.py`): every
    /// frame's .drc decoded in one process, files read beforehand, on one thread. `None`
    /// where python3 with DracoPy is not installed.
    pub dracopy_seconds: Option<f64>,
    pub dracopy_over_ours: Option<f64>,
    pub draco_bytes: Option<u64>,
    /// `gltf-transform copy` of gltfpack's `-cc -kv` file (decodes meshopt; Node start-up included).
    pub meshopt_seconds: Option<f64>,
    /// `gltf-transform copy` of a one-triangle file: Node start-up and exit.
    pub meshopt_startup_seconds: Option<f64>,
    pub meshopt_bytes: Option<u64>,
    /// Time to write the decoded float32 frames into fresh memory.
    pub write_frames_seconds: f64,
    /// Draco's time over ours (above 1: we are faster), raw and with Draco's start-up taken off.
    pub draco_over_ours: Option<f64>,
    pub draco_minus_startup_over_ours: Option<f64>,
    pub meshopt_over_ours: Option<f64>,
    pub meshopt_minus_startup_over_ours: Option<f64>,
    pub notes: Vec<String>,
    pub repeat: usize,
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> CompareError + '_ {
    move |source| CompareError::Io { path: path.display().to_string(), source }
}

/// Best wall-clock seconds of `repeat` runs of `f`.
fn best_of<E>(repeat: usize, mut f: impl FnMut() -> Result<(), E>) -> Result<f64, E> {
    let mut best = f64::INFINITY;
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        f()?;
        best = best.min(t.elapsed().as_secs_f64());
    }
    Ok(best)
}

fn run_all(tool: &Path, jobs: &[Vec<&OsStr>], what: &str) -> Result<(), CompareError> {
    use rayon::prelude::*;
    jobs.par_iter().try_for_each(|args| compare::run_tool(tool, args, what))
}

/// The Python that has DracoPy: `CODDYAC_PYTHON`, else the venv `setup.sh` makes
/// (`tools/venv`, under the current directory, beside the executable's checkout or in this
/// crate's source tree), else `python3` on PATH.
fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("CODDYAC_PYTHON") {
        return PathBuf::from(p);
    }
    let mut roots = vec![PathBuf::from(".")];
    if let Some(root) = std::env::current_exe().ok().as_deref().and_then(Path::parent).and_then(Path::parent).and_then(Path::parent) {
        roots.push(root.to_path_buf());
    }
    roots.push(PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    roots.iter().map(|r| r.join("tools/venv/bin/python3")).find(|p| p.is_file()).unwrap_or_else(|| PathBuf::from("python3"))
}

/// Seconds DracoPy takes to decode `files` in one process (see `tools/draco-decode-time.py`).
fn dracopy_time(files: &[PathBuf], repeat: usize) -> Option<f64> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/draco-decode-time.py");
    let out = std::process::Command::new(python()).arg(&script).arg("--repeat").arg(repeat.max(1).to_string()).args(files).output().ok()?;
    if !out.status.success() {
        return None;
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).ok()?;
    v.get("seconds")?.as_f64()
}

/// Times our decoder, `draco_decoder` on the per-frame Draco files and glTF-Transform's
/// meshopt decoding of gltfpack's file, all on the first animation of `input`; scratch files
/// go to `work` (created, and removed afterwards).
pub fn compare_decoders(input: &Path, work: &Path, tools: &Tools, repeat: usize) -> Result<DecoderComparison, CompareError> {
    let file = input.display().to_string();
    std::fs::create_dir_all(work).map_err(io(work))?;
    let scratch = work.join(format!(".bench-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).map_err(io(&scratch))?;
    let r = compare_in(input, &file, &scratch, tools, repeat);
    let _ = std::fs::remove_dir_all(&scratch);
    r
}

fn compare_in(input: &Path, file: &str, dir: &Path, tools: &Tools, repeat: usize) -> Result<DecoderComparison, CompareError> {
    let g = |e: crate::gltf::GltfError| CompareError::from(pipeline::Error::from(e));
    let mut loaded = pipeline::load(input, &ReadOptions::default())?;
    loaded.items.truncate(1);
    let (r, a) = loaded.items.first().ok_or_else(|| CompareError::Input { file: file.to_string(), msg: "no animation".into() })?;
    let (v, frames) = (a.vertex_count, a.frame_count);
    let mut notes = Vec::new();

    // Ours, through files as the other decoders go.
    let (compressed, _) = pipeline::encode(&loaded, &Params::default(), file)?;
    let ours_in = dir.join("ours.cdy.glb");
    compressed.save(&ours_in).map_err(g)?;
    let ours_bytes = std::fs::metadata(&ours_in).map_err(io(&ours_in))?.len();
    let ours_out = dir.join("ours.glb");
    let mut decoded_frames = Vec::new();
    let ours = |mode: Option<codec::DeblockMode>, keep: &mut Vec<f32>| -> Result<(), CompareError> {
        let bytes = std::fs::read(&ours_in).map_err(io(&ours_in))?;
        let doc = Document::from_slice(&bytes, None, "ours.cdy.glb").map_err(g)?;
        let (out, streams) = pipeline::decode(&doc, mode, &DeblockParams::default())?;
        std::fs::write(&ours_out, out.to_glb().map_err(g)?).map_err(io(&ours_out))?;
        if let Some((_, a)) = streams.into_iter().next() {
            *keep = a.positions;
        }
        Ok(())
    };
    let ours_seconds = best_of(repeat, || ours(None, &mut decoded_frames))?;
    let ours_no_deblock_seconds = best_of(repeat, || ours(Some(codec::DeblockMode::Off), &mut Vec::new()))?;
    let write_frames = write_frames_seconds(&decoded_frames, repeat);

    // Draco, every frame its own mesh, at the compare report's middle setting.
    let (mut draco_seconds, mut draco_startup_seconds, mut draco_bytes, mut dracopy_seconds) = (None, None, None, None);
    match (&tools.draco_encoder, &tools.draco_decoder) {
        (Some(enc), Some(dec)) => {
            let ply: Vec<PathBuf> = (0..frames).map(|f| dir.join(format!("f{f:05}.ply"))).collect();
            let drc: Vec<PathBuf> = (0..frames).map(|f| dir.join(format!("f{f:05}.drc"))).collect();
            let out: Vec<PathBuf> = (0..frames).map(|f| dir.join(format!("f{f:05}-d.ply"))).collect();
            for (f, p) in ply.iter().enumerate() {
                compare::draco::write_ply(p, a.frame(f), &a.triangles)?;
            }
            let jobs: Vec<Vec<&OsStr>> =
                (0..frames).map(|f| vec!["-i".as_ref(), ply[f].as_os_str(), "-o".as_ref(), drc[f].as_os_str(), "-qp".as_ref(), "14".as_ref(), "-cl".as_ref(), "7".as_ref()]).collect();
            run_all(enc, &jobs, file)?;
            draco_bytes = Some(drc.iter().map(|p| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0)).sum());
            let jobs: Vec<Vec<&OsStr>> = (0..frames).map(|f| vec!["-i".as_ref(), drc[f].as_os_str(), "-o".as_ref(), out[f].as_os_str()]).collect();
            draco_seconds = Some(best_of(repeat, || run_all(dec, &jobs, file))?);
            dracopy_seconds = dracopy_time(&drc, repeat);
            if dracopy_seconds.is_none() {
                notes.push("DracoPy not found (`bash setup.sh` installs it in tools/venv; CODDYAC_PYTHON names another Python): no library-call Draco figure".into());
            }
            // Start-up: the same number of runs on one triangle.
            let tiny = dir.join("tiny.ply");
            let tiny_drc = dir.join("tiny.drc");
            let tiny_out = dir.join("tiny-d.ply");
            compare::draco::write_ply(&tiny, &[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0], &[[0, 1, 2]])?;
            compare::run_tool(enc, &["-i".as_ref(), tiny.as_os_str(), "-o".as_ref(), tiny_drc.as_os_str()], "one triangle")?;
            let jobs: Vec<Vec<&OsStr>> = (0..frames).map(|_| vec!["-i".as_ref(), tiny_drc.as_os_str(), "-o".as_ref(), tiny_out.as_os_str()]).collect();
            // Several runs may write the one output at once: each writes the same bytes.
            draco_startup_seconds = Some(best_of(repeat, || run_all(dec, &jobs, "one triangle"))?);
            notes.push(format!(
                "draco: {frames} draco_decoder processes, {} at a time, each reading one .drc and writing binary PLY; Draco's own library call would save the process start-up (draco_startup_seconds estimates it)",
                rayon::current_num_threads()
            ));
        }
        _ => notes.push("draco_encoder/draco_decoder not found (Debian package `draco`): no Draco figures".into()),
    }

    // meshopt: gltfpack -cc -kv, decoded by gltf-transform copy.
    let (mut meshopt_seconds, mut meshopt_startup_seconds, mut meshopt_bytes) = (None, None, None);
    match (&tools.gltfpack, &tools.gltf_transform) {
        (Some(gp), Some(gt)) => {
            let src = dir.join("per-frame.glb");
            pipeline::to_per_frame(&loaded)?.save(&src).map_err(g)?;
            let packed = dir.join("gltfpack.glb");
            compare::run_tool(gp, &["-i".as_ref(), src.as_os_str(), "-o".as_ref(), packed.as_os_str(), "-cc".as_ref(), "-kv".as_ref()], file)?;
            meshopt_bytes = Some(std::fs::metadata(&packed).map_err(io(&packed))?.len());
            let copy = dir.join("gltfpack-decoded.glb");
            meshopt_seconds = Some(best_of(repeat, || compare::run_tool(gt, &["copy".as_ref(), packed.as_os_str(), copy.as_os_str()], file))?);
            let tiny = dir.join("tiny.glb");
            let tri = Animation {
                vertex_count: 3,
                frame_count: 2,
                positions: vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.5],
                triangles: vec![[0, 1, 2]],
                times: vec![0.0, 1.0 / 30.0],
                source: Default::default(),
            };
            crate::gltf::document_from_animation(&tri, "tiny").map_err(g)?.save(&tiny).map_err(g)?;
            let tiny_copy = dir.join("tiny-copy.glb");
            meshopt_startup_seconds = Some(best_of(repeat, || compare::run_tool(gt, &["copy".as_ref(), tiny.as_os_str(), tiny_copy.as_os_str()], "one triangle"))?);
            notes.push("meshopt: one `gltf-transform copy` (Node) of gltfpack's -cc -kv file, reading it, decoding EXT_meshopt_compression and writing plain glTF".into());
        }
        _ => notes.push("gltfpack or gltf-transform not found (tools/node_modules): no meshopt figures".into()),
    }
    let over = |x: Option<f64>| x.map(|x| x / ours_seconds);
    let minus = |x: Option<f64>, s: Option<f64>| x.zip(s).map(|(x, s)| (x - s).max(0.0) / ours_seconds);
    let _ = r;
    Ok(DecoderComparison {
        file: file.to_string(),
        vertices: v,
        frames,
        threads: rayon::current_num_threads(),
        ours_seconds,
        ours_bytes,
        ours_no_deblock_seconds,
        draco_seconds,
        draco_startup_seconds,
        dracopy_seconds,
        dracopy_over_ours: over(dracopy_seconds),
        draco_bytes,
        meshopt_seconds,
        meshopt_startup_seconds,
        meshopt_bytes,
        write_frames_seconds: write_frames,
        draco_over_ours: over(draco_seconds),
        draco_minus_startup_over_ours: minus(draco_seconds, draco_startup_seconds),
        meshopt_over_ours: over(meshopt_seconds),
        meshopt_minus_startup_over_ours: minus(meshopt_seconds, meshopt_startup_seconds),
        notes,
        repeat: repeat.max(1),
    })
}

/// One size of the scaling run.
#[derive(Clone, Debug, Serialize)]
pub struct ScalingRow {
    pub vertices: usize,
    pub frames: usize,
    pub vertex_frames: u64,
    pub bench: FileBench,
    /// Seconds per million vertex-frames.
    pub encode_seconds_per_mvf: f64,
    pub decode_seconds_per_mvf: f64,
    /// The decode stage that took longest.
    pub decode_dominant_stage: String,
}

/// Default sizes: 10⁵ to 10⁷ vertex-frames at 100 frames (the basis size, and so the cost per
/// vertex-frame, depends on the clip's length: fixing it shows how cost grows with the mesh).
pub const SCALING_SIZES: &[(usize, usize)] = &[(1_000, 100), (10_000, 100), (50_000, 100), (100_000, 100)];

/// Runs [`bench_animation`] on [`crate::samples::large`] at each size.
pub fn scaling(sizes: &[(usize, usize)], opts: &BenchOptions) -> Result<Vec<ScalingRow>, pipeline::Error> {
    let mut rows = Vec::new();
    for &(v, f) in sizes {
        let anim = crate::samples::large(v, f);
        let name = format!("large-{}x{}", anim.vertex_count, anim.frame_count);
        let (vertices, frames) = (anim.vertex_count, anim.frame_count);
        let bench = bench_animation(anim, &name, &BenchOptions { whole_command: false, ..opts.clone() })?;
        let mvf = bench.vertex_frames as f64 / 1e6;
        let st = &bench.decode_stages;
        let stages = [
            ("parse", st.parse),
            ("connectivity", st.codec.connectivity),
            ("labels", st.codec.labels),
            ("entropy", st.codec.entropy),
            ("reconstruction", st.codec.reconstruction),
            ("layout", st.codec.layout),
            ("deblock", st.deblock),
            ("write", st.write),
        ];
        let dominant = stages.iter().max_by(|a, b| a.1.total_cmp(&b.1)).map(|s| s.0.to_string()).unwrap_or_default();
        rows.push(ScalingRow {
            vertices,
            frames,
            vertex_frames: bench.vertex_frames,
            encode_seconds_per_mvf: bench.encode_seconds / mvf,
            decode_seconds_per_mvf: bench.decode_seconds / mvf,
            decode_dominant_stage: dominant,
            bench,
        });
    }
    Ok(rows)
}

fn mib(b: Option<u64>) -> String {
    b.map_or("n/a".into(), |b| format!("{:.1} MiB", b as f64 / (1 << 20) as f64))
}

/// Plain-text lines for one file's figures.
pub fn describe(b: &FileBench) -> String {
    let st = &b.decode_stages;
    format!(
        "{}: {} vertex-frames ({} vertices), {} thread(s)\n  encode {:.3} s codec ({:.2} M vertex-frames/s), {} whole command, peak RSS {} ({:.2}× the float32 frames)\n  decode {:.3} s ({:.2} M vertex-frames/s; {:.1}× writing the float32 frames into fresh memory, {:.4} s; {:.1}× into memory written before, {:.4} s), peak RSS {} ({:.2}× the float32 frames)\n  decode with all frames at once {:.3} s, stages: parse {:.4}, connectivity {:.4}, labels {:.4}, entropy {:.4}, reconstruction {:.4}, layout {:.4}, deblock {:.4}, write {:.4} s\n  stream {} bytes, compressed file {} bytes",
        b.file,
        b.vertex_frames,
        b.vertices,
        b.threads,
        b.encode_seconds,
        b.encode_vertex_frames_per_second / 1e6,
        secs(b.encode_command_seconds),
        mib(b.encode_peak_rss_bytes),
        b.encode_peak_over_float32.unwrap_or(f64::NAN),
        b.decode_seconds,
        b.decode_vertex_frames_per_second / 1e6,
        b.decode_over_write_frames,
        b.write_frames_seconds,
        b.decode_over_write_frames_touched,
        b.write_frames_touched_seconds,
        mib(b.decode_peak_rss_bytes),
        b.decode_peak_over_float32.unwrap_or(f64::NAN),
        b.decode_staged_seconds,
        st.parse,
        st.codec.connectivity,
        st.codec.labels,
        st.codec.entropy,
        st.codec.reconstruction,
        st.codec.layout,
        st.deblock,
        st.write,
        b.stream_bytes,
        b.compressed_file_bytes,
    )
}

/// What `coddyac bench` was asked for.
#[derive(Clone, Debug, Default)]
pub struct Request {
    /// Files, or names of generated samples (e.g. `large-100000x200`) where no such file exists.
    pub inputs: Vec<PathBuf>,
    /// Also time Draco's and meshopt's decoders on each input file.
    pub decoders: bool,
    /// Run the scaling sizes of the large animation (`sizes`, or [`SCALING_SIZES`]).
    pub scaling: bool,
    pub sizes: Vec<(usize, usize)>,
    /// Worker threads (default: rayon's, i.e. the cores).
    pub threads: Option<usize>,
    pub repeat: usize,
    /// Scratch folder for the decoder comparison (default: the system's temporary folder).
    pub work: Option<PathBuf>,
    /// Child mode of [`decode_peak_in_child`].
    pub decode_peak: Option<PathBuf>,
}

/// Everything `coddyac bench` measured.
#[derive(Clone, Debug, Serialize)]
pub struct Outcome {
    pub threads: usize,
    pub cores: usize,
    pub files: Vec<FileBench>,
    pub decoders: Vec<DecoderComparison>,
    pub scaling: Vec<ScalingRow>,
}

/// Runs a request in a pool of `threads` workers.
pub fn run(req: &Request) -> Result<Outcome, String> {
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(n) = req.threads {
        if n == 0 {
            return Err("--threads must be at least 1".into());
        }
        pool = pool.num_threads(n);
    }
    let pool = pool.build().map_err(|e| format!("thread pool: {e}"))?;
    pool.install(|| run_in_pool(req))
}

fn run_in_pool(req: &Request) -> Result<Outcome, String> {
    let opts = BenchOptions { repeat: req.repeat.max(1), ..BenchOptions::default() };
    let mut out = Outcome {
        threads: rayon::current_num_threads(),
        cores: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        files: Vec::new(),
        decoders: Vec::new(),
        scaling: Vec::new(),
    };
    let tools = Tools::find();
    for input in &req.inputs {
        let name = input.to_string_lossy();
        if !input.exists() {
            if let Some(a) = crate::samples::generate(&name) {
                out.files.push(bench_animation(a, &name, &opts).map_err(|e| e.to_string())?);
                continue;
            }
        }
        out.files.push(bench_file(input, &opts).map_err(|e| e.to_string())?);
        if req.decoders {
            let work = req.work.clone().unwrap_or_else(std::env::temp_dir);
            out.decoders.push(compare_decoders(input, &work, &tools, opts.repeat).map_err(|e| e.to_string())?);
        }
    }
    if req.scaling {
        let sizes = if req.sizes.is_empty() { SCALING_SIZES } else { &req.sizes[..] };
        out.scaling = scaling(sizes, &opts).map_err(|e| e.to_string())?;
    }
    Ok(out)
}

fn secs(x: Option<f64>) -> String {
    x.map_or("n/a".into(), |x| format!("{x:.3} s"))
}

fn times(x: Option<f64>) -> String {
    x.map_or("n/a".into(), |x| format!("{x:.1}×"))
}

/// The outcome as plain text.
pub fn describe_outcome(o: &Outcome) -> String {
    let mut s = format!("{} thread(s) on {} core(s)\n", o.threads, o.cores);
    for f in &o.files {
        s += &describe(f);
        s.push('\n');
    }
    for d in &o.decoders {
        s += &format!(
            "{} ({} vertices × {} frames): ours {:.3} s ({:.3} s without deblocking; writing the float32 frames {:.4} s), DracoPy {} ({}), draco_decoder {} (start-up {}), gltf-transform copy of gltfpack {} (start-up {})\n  draco/ours {} ({} without start-up), meshopt/ours {} ({} without start-up)\n",
            d.file, d.vertices, d.frames, d.ours_seconds, d.ours_no_deblock_seconds, d.write_frames_seconds,
            secs(d.dracopy_seconds), times(d.dracopy_over_ours), secs(d.draco_seconds), secs(d.draco_startup_seconds), secs(d.meshopt_seconds), secs(d.meshopt_startup_seconds),
            times(d.draco_over_ours), times(d.draco_minus_startup_over_ours), times(d.meshopt_over_ours), times(d.meshopt_minus_startup_over_ours),
        );
    }
    if !o.scaling.is_empty() {
        s += "scaling (large animation): vertices × frames, vertex-frames, encode s (s/M vf), decode s (s/M vf), dominant decode stage, peak RSS encode/decode\n";
        for r in &o.scaling {
            s += &format!(
                "  {} × {}  {:>9}  {:.3} ({:.3})  {:.3} ({:.3})  {}  {} / {}\n",
                r.vertices, r.frames, r.vertex_frames, r.bench.encode_seconds, r.encode_seconds_per_mvf, r.bench.decode_seconds, r.decode_seconds_per_mvf,
                r.decode_dominant_stage, mib(r.bench.encode_peak_rss_bytes), mib(r.bench.decode_peak_rss_bytes),
            );
        }
    }
    s
}

/// Parses `VxF` (e.g. `100000x200`).
pub fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (v, f) = s.split_once(['x', '×']).ok_or_else(|| format!("size {s:?}: expected VERTICESxFRAMES, e.g. 100000x200"))?;
    let num = |t: &str| t.trim().parse::<usize>().map_err(|_| format!("size {s:?}: {t:?} is not a whole number"));
    let (v, f) = (num(v)?, num(f)?);
    if v < 4 || f < 2 || (v as u64) * (f as u64) > 1 << 28 {
        return Err(format!("size {s:?}: at least 4 vertices and 2 frames, at most 2^28 vertex-frames"));
    }
    Ok((v, f))
}
