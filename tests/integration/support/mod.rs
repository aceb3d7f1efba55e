//! Shared helpers for integration tests: where the real data is, and the external glTF tools
//! (Khronos glTF-Validator via Node, tinygltf via a small C++ checker) that judge our files.
//!
//! Declared once in `tests/integration/main.rs`; a test module takes it with `use crate::support;`. The tools are installed by `bash setup.sh`;
//! CI always runs it first, so a missing tool is a set-up error and the helpers panic with a
//! message saying so, rather than skipping silently.

use std::fmt;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, OnceLock};

/// The crate root (where `Cargo.toml`, `tools/` and `tests/` are).
pub fn crate_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The cargo target directory (honours `CARGO_TARGET_DIR`).
pub fn target_dir() -> PathBuf {
    match std::env::var_os("CARGO_TARGET_DIR") {
        Some(d) if !d.is_empty() => {
            let d = PathBuf::from(d);
            if d.is_absolute() {
                d
            } else {
                crate_root().join(d)
            }
        }
        _ => crate_root().join("target"),
    }
}

/// The third-party data folder `../shared/data` beside the crate root, or `None` (with a note on
/// stderr) when it is absent: data tests then return early instead of failing.
pub fn shared_data() -> Option<PathBuf> {
    let dir = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data"));
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("shared data absent: {} not found, skipping", dir.display());
        None
    }
}

/// A file inside the shared data folder, or `None` (with a note) when the folder or the file is
/// absent.
pub fn shared_file(relative: &str) -> Option<PathBuf> {
    let path = shared_data()?.join(relative);
    if path.is_file() {
        Some(path)
    } else {
        eprintln!("shared data absent: {} not found, skipping", path.display());
        None
    }
}

/// A fresh temporary directory, removed when the returned guard is dropped.
pub fn tempdir() -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix("coddyac-test-")
        .tempdir()
        .expect("cannot create a temporary directory")
}

// ---------------------------------------------------------------------------------------------
// Khronos glTF-Validator
// ---------------------------------------------------------------------------------------------

/// One issue reported by the validator.
#[derive(Debug, Clone, PartialEq, Eq, serde::Deserialize)]
pub struct ValidatorIssue {
    pub code: String,
    pub message: String,
    pub pointer: Option<String>,
    /// 0 error, 1 warning, 2 info, 3 hint.
    pub severity: u8,
}

/// The validator's verdict on one file (one JSON line of `tools/validate.mjs`).
#[derive(Debug, Clone, PartialEq, Eq, serde::Deserialize)]
pub struct ValidatorReport {
    pub file: String,
    pub errors: u64,
    pub warnings: u64,
    pub infos: u64,
    pub hints: u64,
    pub truncated: bool,
    /// Set when the file could not be read or recognised at all.
    #[serde(default)]
    pub fatal: Option<String>,
    pub issues: Vec<ValidatorIssue>,
}

impl ValidatorReport {
    /// Issues of the given severity (0 error, 1 warning, 2 info, 3 hint).
    pub fn issues_of(&self, severity: u8) -> impl Iterator<Item = &ValidatorIssue> {
        self.issues.iter().filter(move |i| i.severity == severity)
    }

    /// The error issues, one per line, for assertion messages.
    pub fn error_summary(&self) -> String {
        self.issues_of(0)
            .map(|i| {
                format!(
                    "{} at {}: {}",
                    i.code,
                    i.pointer.as_deref().unwrap_or("-"),
                    i.message
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

fn tools_ready() -> PathBuf {
    let tools = crate_root().join("tools");
    let script = tools.join("validate.mjs");
    assert!(script.is_file(), "{} is missing", script.display());
    let module = tools.join("node_modules/gltf-validator/package.json");
    assert!(
        module.is_file(),
        "npm packages not installed ({} missing): run `bash setup.sh` first",
        module.display()
    );
    script
}

/// Runs the Khronos validator on one file. Panics (naming `bash setup.sh`) when Node or the npm
/// packages are missing, or when the script's output cannot be understood.
pub fn validator(path: impl AsRef<Path>) -> ValidatorReport {
    let mut reports = validator_many(&[path.as_ref()]);
    assert_eq!(
        reports.len(),
        1,
        "validator printed {} reports for one file",
        reports.len()
    );
    reports.remove(0)
}

/// Runs the Khronos validator on several files in one Node process (about 0.3 s start-up saved
/// per file). Reports come back in argument order.
pub fn validator_many<P: AsRef<Path>>(paths: &[P]) -> Vec<ValidatorReport> {
    let script = tools_ready();
    let output = Command::new("node")
        .arg(&script)
        .args(paths.iter().map(|p| p.as_ref()))
        .output()
        .unwrap_or_else(|e| {
            panic!("cannot run `node` ({e}): is Node.js installed? run `bash setup.sh`")
        });
    let stderr = String::from_utf8_lossy(&output.stderr);
    // Exit 0: no errors, 1: some file has errors; anything else is a failure of the tool itself.
    match output.status.code() {
        Some(0) | Some(1) => {}
        other => panic!("validate.mjs failed (status {other:?}):\n{stderr}"),
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    let reports: Vec<ValidatorReport> = stdout
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            serde_json::from_str(l).unwrap_or_else(|e| {
                panic!("unexpected validate.mjs output ({e}): {l}\nstderr: {stderr}")
            })
        })
        .collect();
    assert_eq!(
        reports.len(),
        paths.len(),
        "validate.mjs printed {} reports for {} files; stderr: {stderr}",
        reports.len(),
        paths.len()
    );
    reports
}

// ---------------------------------------------------------------------------------------------
// tinygltf
// ---------------------------------------------------------------------------------------------

/// What tinygltf (through `tests/tinygltf/check.cpp`) reads for one primitive and one animation
/// channel driving its morph weights (or its static pose).
#[derive(Debug, Clone, PartialEq)]
pub struct TinyPrimitive {
    pub mesh: usize,
    pub primitive: usize,
    /// Node instantiating the mesh (the channel's target node), if any.
    pub node: Option<usize>,
    /// Animation and channel driving the weights; `None` for a static record.
    pub animation: Option<usize>,
    pub channel: Option<usize>,
    /// `STEP`, `LINEAR`, `CUBICSPLINE`, or `NONE` for a static record.
    pub interpolation: String,
    /// glTF primitive mode (4 = TRIANGLES).
    pub mode: u32,
    pub target_count: usize,
    pub frame_count: usize,
    pub vertex_count: usize,
    /// Key times, one per frame (static: `[0.0]`).
    pub times: Vec<f32>,
    /// Frame-major positions `[(f * V + v) * 3 + c]`, as `Animation::positions`.
    pub positions: Vec<f32>,
    /// Triangle list (strips and fans unrolled; empty for points and lines).
    pub triangles: Vec<[u32; 3]>,
}

impl TinyPrimitive {
    /// Positions of frame `f`, `3 * vertex_count` floats.
    pub fn frame(&self, f: usize) -> &[f32] {
        let n = self.vertex_count * 3;
        &self.positions[f * n..(f + 1) * n]
    }
}

/// Why the checker produced no frames.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TinyError {
    /// tinygltf refused the file (status 1); its message.
    Load(String),
    /// The file loaded but its data is inconsistent (status 3), e.g. an accessor past its buffer.
    Data(String),
}

impl fmt::Display for TinyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TinyError::Load(m) => write!(f, "tinygltf could not load the file: {m}"),
            TinyError::Data(m) => write!(f, "inconsistent data: {m}"),
        }
    }
}

/// Path of the tinygltf checker, compiled on first use (or when `check.cpp` is newer) into
/// `target/tools/tinygltf-check`. Panics (naming `bash setup.sh`) when it cannot be built.
pub fn tinygltf_checker() -> PathBuf {
    static BUILT: OnceLock<Mutex<Option<PathBuf>>> = OnceLock::new();
    let lock = BUILT.get_or_init(|| Mutex::new(None));
    let mut built = lock.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(p) = built.as_ref() {
        return p.clone();
    }
    let source = crate_root().join("tests/tinygltf/check.cpp");
    let dir = target_dir().join("tools");
    let exe = dir.join("tinygltf-check");
    let stale = match (std::fs::metadata(&exe), std::fs::metadata(&source)) {
        (Ok(e), Ok(s)) => match (e.modified(), s.modified()) {
            (Ok(e), Ok(s)) => s > e,
            _ => false,
        },
        (Err(_), _) => true,
        (Ok(_), Err(e)) => panic!("{} unreadable: {e}", source.display()),
    };
    if stale {
        assert!(
            Path::new("/usr/include/tiny_gltf.h").is_file(),
            "/usr/include/tiny_gltf.h missing: install libtinygltf-dev (run `bash setup.sh`)"
        );
        std::fs::create_dir_all(&dir)
            .unwrap_or_else(|e| panic!("cannot create {}: {e}", dir.display()));
        // Build beside, then rename: another test binary may be running the old one.
        let tmp = dir.join(format!("tinygltf-check.{}.tmp", std::process::id()));
        let out = Command::new("g++")
            .args(["-O2", "-std=c++17"])
            .arg(&source)
            .arg("-o")
            .arg(&tmp)
            .arg("-ltinygltf")
            .output()
            .unwrap_or_else(|e| panic!("cannot run g++ ({e}): run `bash setup.sh`"));
        assert!(
            out.status.success(),
            "building {} failed:\n{}",
            source.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        std::fs::rename(&tmp, &exe)
            .unwrap_or_else(|e| panic!("cannot move checker into place: {e}"));
    }
    *built = Some(exe.clone());
    exe
}

/// What tinygltf reads from `path`: one record per primitive and weights channel. Panics when
/// tinygltf cannot load the file; use [`try_tinygltf_frames`] to test refusals.
pub fn tinygltf_frames(path: impl AsRef<Path>) -> Vec<TinyPrimitive> {
    let path = path.as_ref();
    try_tinygltf_frames(path).unwrap_or_else(|e| panic!("tinygltf on {}: {e}", path.display()))
}

/// As [`tinygltf_frames`], returning tinygltf's refusal as an error.
pub fn try_tinygltf_frames(path: impl AsRef<Path>) -> Result<Vec<TinyPrimitive>, TinyError> {
    let path = path.as_ref();
    let exe = tinygltf_checker();
    let out = Command::new(&exe)
        .arg(path)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", exe.display()));
    let stderr = String::from_utf8_lossy(&out.stderr).trim().to_string();
    match out.status.code() {
        Some(0) => {}
        Some(1) => return Err(TinyError::Load(stderr)),
        Some(3) => return Err(TinyError::Data(stderr)),
        other => panic!(
            "{} {} failed (status {other:?}): {stderr}",
            exe.display(),
            path.display()
        ),
    }
    Ok(parse_checker_output(&out.stdout)
        .unwrap_or_else(|e| panic!("bad checker output for {}: {e}", path.display())))
}

fn read_line(r: &mut &[u8]) -> Result<String, String> {
    let end = r
        .iter()
        .position(|&b| b == b'\n')
        .ok_or("header line without newline")?;
    let line = std::str::from_utf8(&r[..end])
        .map_err(|_| "header line not UTF-8")?
        .to_string();
    *r = &r[end + 1..];
    Ok(line)
}

fn read_exact_vec(r: &mut &[u8], bytes: usize) -> Result<Vec<u8>, String> {
    let mut buf = vec![0u8; bytes];
    r.read_exact(&mut buf)
        .map_err(|_| format!("payload truncated (wanted {bytes} bytes)"))?;
    Ok(buf)
}

fn f32s(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// Parses the checker's format (documented at the top of `tests/tinygltf/check.cpp`).
pub fn parse_checker_output(mut data: &[u8]) -> Result<Vec<TinyPrimitive>, String> {
    let r = &mut data;
    let magic = read_line(r)?;
    if magic != "tinygltf-check 1" {
        return Err(format!("unexpected first line {magic:?}"));
    }
    let mut records = Vec::new();
    loop {
        let line = read_line(r)?;
        if let Some(rest) = line.strip_prefix("end primitives=") {
            let n: usize = rest.parse().map_err(|_| format!("bad end line {line:?}"))?;
            if n != records.len() {
                return Err(format!("end line says {n} records, read {}", records.len()));
            }
            if !r.is_empty() {
                return Err(format!("{} trailing bytes", r.len()));
            }
            return Ok(records);
        }
        let fields = line
            .strip_prefix("primitive ")
            .ok_or_else(|| format!("unexpected line {line:?}"))?;
        let get = |key: &str| -> Result<&str, String> {
            fields
                .split(' ')
                .find_map(|kv| kv.strip_prefix(key).and_then(|v| v.strip_prefix('=')))
                .ok_or_else(|| format!("field {key} missing in {line:?}"))
        };
        let num = |key: &str| -> Result<usize, String> {
            get(key)?
                .parse()
                .map_err(|_| format!("field {key} not a count in {line:?}"))
        };
        let opt = |key: &str| -> Result<Option<usize>, String> {
            let v: i64 = get(key)?
                .parse()
                .map_err(|_| format!("field {key} not an integer in {line:?}"))?;
            Ok(usize::try_from(v).ok())
        };
        let (frames, vertices, tris) = (num("frames")?, num("vertices")?, num("triangles")?);
        let position_floats = frames
            .checked_mul(vertices)
            .and_then(|n| n.checked_mul(3))
            .ok_or("record too large")?;
        let times = f32s(&read_exact_vec(r, frames * 4)?);
        let positions = f32s(&read_exact_vec(r, position_floats * 4)?);
        let idx = read_exact_vec(r, tris * 12)?;
        let triangles = idx
            .chunks_exact(12)
            .map(|c| {
                let u = |i: usize| u32::from_le_bytes([c[i], c[i + 1], c[i + 2], c[i + 3]]);
                [u(0), u(4), u(8)]
            })
            .collect();
        records.push(TinyPrimitive {
            mesh: num("mesh")?,
            primitive: num("primitive")?,
            node: opt("node")?,
            animation: opt("animation")?,
            channel: opt("channel")?,
            interpolation: get("interpolation")?.to_string(),
            mode: get("mode")?
                .parse()
                .map_err(|_| format!("bad mode in {line:?}"))?,
            target_count: num("targets")?,
            frame_count: frames,
            vertex_count: vertices,
            times,
            positions,
            triangles,
        });
    }
}

/// A 2×2 RGB PNG (the validator reads image headers, so it must be a real one); to us it is
/// opaque bytes in a bufferView.
pub fn png_2x2() -> Vec<u8> {
    vec![
        0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a, 0x00, 0x00, 0x00, 0x0d, 0x49, 0x48, 0x44, 0x52, 0x00, 0x00, 0x00, 0x02, 0x00, 0x00, 0x00, 0x02, 0x08, 0x02, 0x00, 0x00, 0x00, 0xfd, 0xd4, 0x9a, 0x73, 0x00, 0x00, 0x00, 0x16, 0x49, 0x44, 0x41, 0x54, 0x78, 0x9c, 0x63, 0x60, 0x60, 0x68, 0xb0, 0x61, 0x68, 0x60, 0x60, 0xb0, 0x69, 0xb0, 0xb1, 0x69, 0x00, 0x00, 0x10, 0xbe, 0x02, 0xf1, 0x29, 0x96, 0xf1, 0xda, 0x00, 0x00, 0x00, 0x00, 0x49, 0x45, 0x4e, 0x44, 0xae, 0x42, 0x60, 0x82,
    ]
}

/// Builds the one binary buffer of a hand-written test document: bufferViews (4-byte
/// aligned, as accessors need) and accessors.
#[derive(Default)]
pub struct GlbBuilder {
    pub bin: Vec<u8>,
    pub views: Vec<serde_json::Value>,
    pub accessors: Vec<serde_json::Value>,
}

impl GlbBuilder {
    pub fn view(&mut self, bytes: &[u8], target: Option<u32>, stride: Option<usize>) -> usize {
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        let mut v = serde_json::json!({"buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len()});
        if let Some(t) = target {
            v["target"] = serde_json::json!(t);
        }
        if let Some(s) = stride {
            v["byteStride"] = serde_json::json!(s);
        }
        self.bin.extend_from_slice(bytes);
        self.views.push(v);
        self.views.len() - 1
    }

    pub fn accessor(&mut self, a: serde_json::Value) -> usize {
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    /// A FLOAT accessor of `comps` components in its own view; with `min_max`, its bounds.
    pub fn floats(&mut self, values: &[f32], ty: &str, comps: usize, target: Option<u32>, min_max: bool) -> usize {
        let bytes: Vec<u8> = values.iter().flat_map(|x| x.to_le_bytes()).collect();
        let view = self.view(&bytes, target, None);
        let mut a = serde_json::json!({"bufferView": view, "componentType": 5126, "count": values.len() / comps, "type": ty});
        if min_max {
            let mut lo = vec![f32::INFINITY; comps];
            let mut hi = vec![f32::NEG_INFINITY; comps];
            for e in values.chunks_exact(comps) {
                for c in 0..comps {
                    lo[c] = lo[c].min(e[c]);
                    hi[c] = hi[c].max(e[c]);
                }
            }
            a["min"] = serde_json::json!(lo);
            a["max"] = serde_json::json!(hi);
        }
        self.accessor(a)
    }
}
