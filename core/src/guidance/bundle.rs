//! Model bundles a user brings: a folder of ONNX graphs and their data files, described by `manifest.json`
//! (format `lifelike-bundle/1`: kind, every file with its size and sha256, every graph's inputs and outputs with
//! dtypes and shapes, and a small config per kind). Three kinds:
//!
//! * `parser`: a human parser, SegFormer's interface (`model.onnx`: `pixel_values` [b,3,h,w] -> `logits`
//!   [b,classes,h/4,w/4]); config `labels` (the classes, ATR names for TeCH's garments), `input_size`, `mean`, `std`.
//! * `vqa`: BLIP's VQA as three graphs (`vision_model.onnx`: `pixel_values` -> `image_embeds`;
//!   `text_encoder.onnx`: the question's `input_ids`/`attention_mask` over the image -> `last_hidden_state`;
//!   `text_decoder.onnx`: answer tokens over the question -> `logits`) and BERT's `vocab.txt`; config `input_size`,
//!   `mean`, `std`, `bos_token_id`, `eos_token_id`, `pad_token_id`, `max_answer_tokens`.
//! * `diffusion`: Stable Diffusion in the layout Hugging Face Optimum exports (`text_encoder/`, `unet/`,
//!   `vae_encoder/`, `vae_decoder/` each with `model.onnx`, weights over 2 GB in `model.onnx_data` beside it;
//!   `tokenizer/vocab.json` + `merges.txt`; `scheduler/scheduler_config.json`); config `resolution` (the pixel
//!   size the VAE takes, 512 for SD 1.5).
//!
//! Loading is all or nothing: first the manifest, the kind's required files and the tensors this code feeds and
//! reads are checked against the manifest, then every file on disk against its size and sha256, then the JSON and
//! tokenizer files are parsed; only then are ONNX Runtime sessions created (through the process's one
//! environment, [`crate::person::ort_environment`]), each graph's inputs and outputs compared with the manifest.
//! Any failure is an error naming the file and the reason, and whatever was created is dropped with it.
//!
//! Execution providers: TensorRT and CUDA are registered, in that order, when the ONNX Runtime library has them
//! (the `onnxruntime-gpu` build on a booth with an NVIDIA GPU); ONNX Runtime falls back to the CPU for what they
//! cannot run. The CPU wheel of this project's machines has neither, so the tests run on the CPU.

use std::collections::HashMap;
use std::fmt;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ort::ep::{self, ExecutionProvider};
use ort::session::{Session, SessionInputValue, SessionInputs};
use ort::value::{Outlet, TensorElementType, TensorRef, ValueType};
use serde::Deserialize;
use sha2::{Digest, Sha256};

use super::tokenize::ClipTokenizer;
use super::wordpiece::WordPiece;
use crate::error::{Error, Result};

pub const MANIFEST_FILE: &str = "manifest.json";
pub const BUNDLE_FORMAT: &str = "lifelike-bundle/1";

#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    Parser,
    Vqa,
    Diffusion,
}

impl fmt::Display for Kind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Kind::Parser => "parser",
            Kind::Vqa => "vqa",
            Kind::Diffusion => "diffusion",
        })
    }
}

/// A dimension: fixed, or dynamic with the name the exporter gave it ("batch", "height").
#[derive(Clone, Debug, PartialEq, Eq, Deserialize)]
#[serde(untagged)]
pub enum Dim {
    Fixed(i64),
    Dynamic(String),
}

impl fmt::Display for Dim {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Dim::Fixed(n) => write!(f, "{n}"),
            Dim::Dynamic(s) => f.write_str(s),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tensor {
    pub name: String,
    pub dtype: String,
    pub shape: Vec<Dim>,
}

impl fmt::Display for Tensor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let dims: Vec<String> = self.shape.iter().map(ToString::to_string).collect();
        write!(f, "{} {}[{}]", self.name, self.dtype, dims.join(","))
    }
}

fn show(list: &[Tensor]) -> String {
    format!("[{}]", list.iter().map(ToString::to_string).collect::<Vec<_>>().join(", "))
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileEntry {
    /// Relative to the bundle folder, `/`-separated, inside it.
    pub path: String,
    pub bytes: u64,
    pub sha256: String,
    /// Present for ONNX graphs (and only for them).
    pub inputs: Option<Vec<Tensor>>,
    pub outputs: Option<Vec<Tensor>>,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub format: String,
    pub kind: Kind,
    pub name: String,
    pub license: String,
    pub source: String,
    #[serde(default)]
    pub config: serde_json::Value,
    pub files: Vec<FileEntry>,
}

/// What this code feeds a graph or reads from it: a name, the dtypes it can handle and the rank (fixed sizes
/// where the code depends on them).
struct Expect {
    name: &'static str,
    dtypes: &'static [&'static str],
    /// One entry per axis: `Some(n)` where the code needs that size, `None` where any size (or a dynamic axis) does.
    dims: &'static [Option<i64>],
}

/// Float tensors may be float16 (an fp16 export); they are fed and read as f32 and converted at the boundary.
const F32: &[&str] = &["float32", "float16"];
const IDS: &[&str] = &["int32", "int64"];
const I64: &[&str] = &["int64"];

struct Graph {
    path: &'static str,
    inputs: &'static [Expect],
    /// Outputs the code reads; a graph may have more (Optimum's text encoder also returns `pooler_output`).
    outputs: &'static [Expect],
}

const fn e(name: &'static str, dtypes: &'static [&'static str], dims: &'static [Option<i64>]) -> Expect {
    Expect { name, dtypes, dims }
}

const ANY4: &[Option<i64>] = &[None, None, None, None];
const ANY3: &[Option<i64>] = &[None, None, None];
const ANY2: &[Option<i64>] = &[None, None];

const PARSER: &[Graph] = &[Graph {
    path: "model.onnx",
    inputs: &[e("pixel_values", F32, &[None, Some(3), None, None])],
    outputs: &[e("logits", F32, ANY4)],
}];

const VQA: &[Graph] = &[
    Graph {
        path: "vision_model.onnx",
        inputs: &[e("pixel_values", F32, &[None, Some(3), None, None])],
        outputs: &[e("image_embeds", F32, ANY3)],
    },
    Graph {
        path: "text_encoder.onnx",
        inputs: &[e("input_ids", I64, ANY2), e("attention_mask", I64, ANY2), e("encoder_hidden_states", F32, ANY3)],
        outputs: &[e("last_hidden_state", F32, ANY3)],
    },
    Graph {
        path: "text_decoder.onnx",
        inputs: &[
            e("input_ids", I64, ANY2),
            e("attention_mask", I64, ANY2),
            e("encoder_hidden_states", F32, ANY3),
            e("encoder_attention_mask", I64, ANY2),
        ],
        outputs: &[e("logits", F32, ANY3)],
    },
];

/// Optimum's Stable Diffusion graphs. The timestep is int64 in Optimum's UNet and float32 in some other exports;
/// it is a vector of one or a scalar.
const DIFFUSION: &[Graph] = &[
    Graph {
        path: "text_encoder/model.onnx",
        inputs: &[e("input_ids", IDS, ANY2)],
        outputs: &[e("last_hidden_state", F32, ANY3)],
    },
    Graph {
        path: "unet/model.onnx",
        inputs: &[
            e("sample", F32, &[None, Some(4), None, None]),
            e("timestep", &["int64", "float32", "float16"], &[]),
            e("encoder_hidden_states", F32, ANY3),
        ],
        outputs: &[e("out_sample", F32, &[None, Some(4), None, None])],
    },
    Graph {
        path: "vae_encoder/model.onnx",
        inputs: &[e("sample", F32, &[None, Some(3), None, None])],
        outputs: &[e("latent_sample|latent_parameters", F32, ANY4)],
    },
    Graph {
        path: "vae_decoder/model.onnx",
        inputs: &[e("latent_sample", F32, &[None, Some(4), None, None])],
        outputs: &[e("sample", F32, &[None, Some(3), None, None])],
    },
];

const DIFFUSION_DATA: &[&str] = &["tokenizer/vocab.json", "tokenizer/merges.txt", "scheduler/scheduler_config.json"];

fn graphs(kind: Kind) -> &'static [Graph] {
    match kind {
        Kind::Parser => PARSER,
        Kind::Vqa => VQA,
        Kind::Diffusion => DIFFUSION,
    }
}

fn data_files(kind: Kind) -> &'static [&'static str] {
    match kind {
        Kind::Parser => &[],
        Kind::Vqa => &["vocab.txt"],
        Kind::Diffusion => DIFFUSION_DATA,
    }
}

/// A bundle whose manifest and files have been checked; nothing is loaded yet.
#[derive(Debug, Clone)]
pub struct Verified {
    pub dir: PathBuf,
    pub manifest: Manifest,
}

impl Verified {
    fn entry(&self, path: &str) -> &FileEntry {
        self.manifest.files.iter().find(|f| f.path == path).expect("verified: every required file is listed")
    }

    fn file(&self, path: &str) -> PathBuf {
        self.dir.join(path)
    }

    fn read_text(&self, path: &str) -> Result<String> {
        let p = self.file(path);
        std::fs::read_to_string(&p).map_err(|e| Error::asset(&p, format!("not readable as UTF-8 text: {e}")))
    }

    fn read_json<T: for<'de> Deserialize<'de>>(&self, path: &str) -> Result<T> {
        let p = self.file(path);
        serde_json::from_str(&self.read_text(path)?).map_err(|e| Error::asset(&p, format!("malformed: {e}")))
    }
}

/// Reads and checks `<dir>/manifest.json` and every file it lists (presence, size, sha256), and that the kind's
/// graphs declare what this code feeds and reads. Creates no session.
pub fn verify(dir: &Path) -> Result<Verified> {
    let manifest_path = dir.join(MANIFEST_FILE);
    let text = std::fs::read_to_string(&manifest_path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => {
            Error::asset(&manifest_path, "missing bundle manifest: a model bundle folder must contain manifest.json")
        }
        _ => Error::io(&manifest_path, e),
    })?;
    let manifest: Manifest = serde_json::from_str(&text)
        .map_err(|e| Error::asset(&manifest_path, format!("malformed bundle manifest: {e}")))?;
    let bad = |reason: String| Error::asset(&manifest_path, reason);
    if manifest.format != BUNDLE_FORMAT {
        return Err(bad(format!("format is {:?}, this build reads {BUNDLE_FORMAT:?}", manifest.format)));
    }
    for (i, f) in manifest.files.iter().enumerate() {
        let parts: Vec<&str> = f.path.split('/').collect();
        if f.path.is_empty() || f.path.contains('\\') || parts.iter().any(|p| p.is_empty() || *p == "." || *p == "..") {
            return Err(bad(format!("file {:?}: must be a relative path inside the bundle", f.path)));
        }
        if manifest.files[..i].iter().any(|o| o.path == f.path) {
            return Err(bad(format!("file {:?} is listed twice", f.path)));
        }
        if f.sha256.len() != 64 || !f.sha256.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b)) {
            return Err(bad(format!("file {:?}: sha256 {:?} is not 64 lower-case hex digits", f.path, f.sha256)));
        }
        let is_graph = f.path.ends_with(".onnx");
        if is_graph != (f.inputs.is_some() && f.outputs.is_some()) {
            return Err(bad(format!("file {:?}: ONNX graphs (and only they) list their inputs and outputs", f.path)));
        }
    }
    let kind = manifest.kind;
    for g in graphs(kind) {
        let f = manifest
            .files
            .iter()
            .find(|f| f.path == g.path)
            .ok_or_else(|| bad(format!("a {kind} bundle needs {}, the manifest does not list it", g.path)))?;
        check_interface(&manifest_path, g, f)?;
    }
    for d in data_files(kind) {
        if !manifest.files.iter().any(|f| f.path == *d) {
            return Err(bad(format!("a {kind} bundle needs {d}, the manifest does not list it")));
        }
    }
    // Every file before any is trusted: a bundle with one bad file is refused whole.
    for f in &manifest.files {
        check_file(&dir.join(&f.path), f)?;
    }
    Ok(Verified { dir: dir.to_path_buf(), manifest })
}

fn check_interface(manifest_path: &Path, g: &Graph, f: &FileEntry) -> Result<()> {
    let check = |what: &str, declared: &[Tensor], expected: &[Expect], exact: bool| -> Result<()> {
        for x in expected {
            // "a|b": either name (Optimum's newer VAE encoders return `latent_parameters`, mean and log-variance).
            let t = x.name.split('|').find_map(|n| declared.iter().find(|t| t.name == n)).ok_or_else(|| {
                Error::asset(
                    manifest_path,
                    format!(
                        "{}: this code needs {what} {:?}, the manifest declares {}",
                        g.path,
                        x.name,
                        show(declared)
                    ),
                )
            })?;
            let rank_ok = if x.name == "timestep" { t.shape.len() <= 1 } else { t.shape.len() == x.dims.len() };
            let dims_ok = x.dims.iter().zip(&t.shape).all(|(want, have)| match (want, have) {
                (Some(n), Dim::Fixed(m)) => n == m,
                (Some(_), Dim::Dynamic(_)) => true,
                (None, _) => true,
            });
            if !x.dtypes.contains(&t.dtype.as_str()) || !rank_ok || !dims_ok {
                let want: Vec<String> = x.dims.iter().map(|d| d.map_or("*".into(), |n| n.to_string())).collect();
                return Err(Error::asset(
                    manifest_path,
                    format!(
                        "{}: {what} {t} is not what this code handles ({} [{}])",
                        g.path,
                        x.dtypes.join("|"),
                        want.join(",")
                    ),
                ));
            }
        }
        if exact && declared.len() != expected.len() {
            return Err(Error::asset(
                manifest_path,
                format!(
                    "{}: the manifest declares {what}s {}, this code feeds exactly [{}]",
                    g.path,
                    show(declared),
                    expected.iter().map(|x| x.name).collect::<Vec<_>>().join(", ")
                ),
            ));
        }
        Ok(())
    };
    check("input", f.inputs.as_deref().unwrap_or(&[]), g.inputs, true)?;
    check("output", f.outputs.as_deref().unwrap_or(&[]), g.outputs, false)
}

fn check_file(path: &Path, f: &FileEntry) -> Result<()> {
    let file = std::fs::File::open(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => {
            Error::asset(path, format!("missing bundle file: {MANIFEST_FILE} lists {:?} but it is not there", f.path))
        }
        _ => Error::io(path, e),
    })?;
    let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    if len != f.bytes {
        return Err(Error::asset(
            path,
            format!("file is {len} bytes, {MANIFEST_FILE} says {} (truncated or replaced file)", f.bytes),
        ));
    }
    // Streamed: a UNet's weights are gigabytes.
    let mut hasher = Sha256::new();
    let mut reader = std::io::BufReader::with_capacity(1 << 20, file);
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = reader.read(&mut buf).map_err(|e| Error::io(path, e))?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    let digest: String = hasher.finalize().iter().map(|b| format!("{b:02x}")).collect();
    if digest != f.sha256 {
        return Err(Error::asset(
            path,
            format!(
                "sha256 mismatch: the file has {digest}, {MANIFEST_FILE} says {} (corrupt, or not the file the \
                 manifest describes)",
                f.sha256
            ),
        ));
    }
    Ok(())
}

/// The element types a graph is fed.
pub enum Feed<'a> {
    F32(&'a [f32], Vec<i64>),
    I64(&'a [i64], Vec<i64>),
    I32(&'a [i32], Vec<i64>),
}

/// One loaded graph of a bundle; runs are serialised per graph.
pub struct Model {
    path: PathBuf,
    pub inputs: Vec<Tensor>,
    pub outputs: Vec<Tensor>,
    session: Mutex<Session>,
}

impl fmt::Debug for Model {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Model").field("path", &self.path).finish()
    }
}

impl Model {
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The declared dtype of input `name`.
    pub fn input_dtype(&self, name: &str) -> Option<&str> {
        self.inputs.iter().find(|t| t.name == name).map(|t| t.dtype.as_str())
    }

    pub fn input(&self, name: &str) -> Option<&Tensor> {
        self.inputs.iter().find(|t| t.name == name)
    }

    /// Runs the graph; returns the named outputs (shape, values) in the order asked.
    pub fn run(&self, feeds: &[(&str, Feed<'_>)], want: &[&str]) -> Result<Vec<(Vec<usize>, Vec<f32>)>> {
        let fail = |e: ort::Error| Error::Runtime(format!("{}: inference failed: {e}", self.path.display()));
        let mut inputs: Vec<(std::borrow::Cow<'_, str>, SessionInputValue<'_>)> = Vec::with_capacity(feeds.len());
        for (name, feed) in feeds {
            let dtype = self
                .input_dtype(name)
                .ok_or_else(|| Error::Invalid(format!("{}: the graph has no input {name:?}", self.path.display())))?;
            let value: SessionInputValue<'_> = match (feed, dtype) {
                (Feed::F32(v, s), "float32") => TensorRef::from_array_view((s.clone(), *v)).map_err(fail)?.into(),
                (Feed::F32(v, s), "float16") => {
                    let h: Vec<half::f16> = v.iter().map(|&x| half::f16::from_f32(x)).collect();
                    ort::value::Tensor::from_array((s.clone(), h)).map_err(fail)?.into()
                }
                (Feed::I64(v, s), "int64") => TensorRef::from_array_view((s.clone(), *v)).map_err(fail)?.into(),
                (Feed::I32(v, s), "int32") => TensorRef::from_array_view((s.clone(), *v)).map_err(fail)?.into(),
                _ => {
                    return Err(Error::Invalid(format!(
                        "{}: input {name:?} is {dtype}, fed another type",
                        self.path.display()
                    )));
                }
            };
            inputs.push((std::borrow::Cow::Owned(name.to_string()), value));
        }
        let mut session = self.session.lock().unwrap_or_else(|p| p.into_inner());
        let outputs = session.run(SessionInputs::from(inputs)).map_err(fail)?;
        want.iter()
            .map(|name| {
                let v = outputs.get(*name).ok_or_else(|| {
                    Error::Runtime(format!("{}: the run returned no output {name:?}", self.path.display()))
                })?;
                let half = self.outputs.iter().any(|t| t.name == *name && t.dtype == "float16");
                let (shape, data) = if half {
                    let (shape, data) = v.try_extract_tensor::<half::f16>().map_err(fail)?;
                    (shape.clone(), data.iter().map(|x| x.to_f32()).collect())
                } else {
                    let (shape, data) = v.try_extract_tensor::<f32>().map_err(fail)?;
                    (shape.clone(), data.to_vec())
                };
                Ok((shape.iter().map(|&d| d as usize).collect(), data))
            })
            .collect()
    }
}

/// The execution providers the loaded ONNX Runtime library offers, best first; empty means CPU only.
pub fn gpu_providers() -> Vec<&'static str> {
    let mut found = Vec::new();
    if ep::TensorRT::is_available().unwrap_or(false) {
        found.push(ep::TensorRT::NAME);
    }
    if ep::CUDA::is_available().unwrap_or(false) {
        found.push(ep::CUDA::NAME);
    }
    found
}

fn load_model(v: &Verified, path: &str) -> Result<Model> {
    let entry = v.entry(path);
    let file = v.file(path);
    let env = crate::person::ort_environment()?;
    let builder = Session::builder(&env)
        .map_err(|e| Error::Runtime(format!("{}: cannot create an ONNX Runtime session: {e}", file.display())))?;
    let mut providers = Vec::new();
    if ep::TensorRT::is_available().unwrap_or(false) {
        providers.push(ep::TensorRT::default().build());
    }
    if ep::CUDA::is_available().unwrap_or(false) {
        providers.push(ep::CUDA::default().build());
    }
    let mut builder = if providers.is_empty() {
        builder
    } else {
        builder.with_execution_providers(providers).map_err(|e| {
            Error::Runtime(format!("{}: cannot register the GPU execution providers: {e}", file.display()))
        })?
    };
    // From the file, not from memory: ONNX Runtime finds external weights (model.onnx_data) beside it. The file
    // was hashed in `verify`; a bundle folder is the operator's, not written while the booth runs.
    let session = builder
        .commit_from_file(&file)
        .map_err(|e| Error::asset(&file, format!("not a valid ONNX model: ONNX Runtime says: {e}")))?;
    let declared = (entry.inputs.clone().unwrap_or_default(), entry.outputs.clone().unwrap_or_default());
    let check = |what: &str, actual: &[Outlet], expected: &[Tensor]| -> Result<()> {
        let actual = describe(actual);
        let same = actual.len() == expected.len()
            && actual.iter().zip(expected).all(|(a, m)| {
                a.name == m.name
                    && a.dtype == m.dtype
                    && a.shape.len() == m.shape.len()
                    && a.shape.iter().zip(&m.shape).all(|(x, y)| match (x, y) {
                        (Dim::Fixed(p), Dim::Fixed(q)) => p == q,
                        (Dim::Dynamic(_), Dim::Dynamic(_)) => true,
                        _ => false,
                    })
            });
        if !same {
            return Err(Error::asset(
                &file,
                format!(
                    "graph {what} do not match {MANIFEST_FILE}: the graph has {}, the manifest says {}",
                    show(&actual),
                    show(expected)
                ),
            ));
        }
        Ok(())
    };
    check("inputs", session.inputs(), &declared.0)?;
    check("outputs", session.outputs(), &declared.1)?;
    Ok(Model { path: file, inputs: declared.0, outputs: declared.1, session: Mutex::new(session) })
}

fn describe(outlets: &[Outlet]) -> Vec<Tensor> {
    outlets
        .iter()
        .map(|o| match o.dtype() {
            ValueType::Tensor { ty, shape, dimension_symbols } => Tensor {
                name: o.name().to_string(),
                dtype: match ty {
                    TensorElementType::Float32 => "float32".into(),
                    TensorElementType::Float16 => "float16".into(),
                    TensorElementType::Int64 => "int64".into(),
                    TensorElementType::Int32 => "int32".into(),
                    other => other.to_string(),
                },
                shape: shape
                    .iter()
                    .zip(dimension_symbols.iter())
                    .map(|(&d, s)| if d < 0 { Dim::Dynamic(s.clone()) } else { Dim::Fixed(d) })
                    .collect(),
            },
            other => Tensor { name: o.name().to_string(), dtype: format!("{other:?}"), shape: Vec::new() },
        })
        .collect()
}

/// Loads every graph of `kind` (in the manifest's kind order), all or none.
fn load_graphs(v: &Verified) -> Result<HashMap<&'static str, Model>> {
    let mut out = HashMap::new();
    for g in graphs(v.manifest.kind) {
        out.insert(g.path, load_model(v, g.path)?);
    }
    Ok(out)
}

fn config<T: for<'de> Deserialize<'de>>(v: &Verified) -> Result<T> {
    serde_json::from_value(v.manifest.config.clone())
        .map_err(|e| Error::asset(v.dir.join(MANIFEST_FILE), format!("{} config: {e}", v.manifest.kind)))
}

fn expect_kind(v: &Verified, kind: Kind) -> Result<()> {
    if v.manifest.kind != kind {
        return Err(Error::asset(
            v.dir.join(MANIFEST_FILE),
            format!("this is a {} bundle, a {kind} bundle is needed here", v.manifest.kind),
        ));
    }
    Ok(())
}

/// What [`check`] found: a bundle verified and loaded whole.
#[derive(Clone, Debug)]
pub struct Checked {
    pub kind: Kind,
    pub name: String,
    pub files: usize,
    pub bytes: u64,
    /// The GPU execution providers its sessions use (empty: CPU).
    pub providers: Vec<&'static str>,
}

impl fmt::Display for Checked {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let on = if self.providers.is_empty() { "CPU".to_string() } else { self.providers.join(", ") };
        let size = match self.bytes {
            b if b >= 1_000_000_000 => format!("{:.2} GB", b as f64 / 1e9),
            b if b >= 1_000_000 => format!("{:.1} MB", b as f64 / 1e6),
            b => format!("{:.1} KB", b as f64 / 1e3),
        };
        write!(
            f,
            "{} bundle {:?}: {} files, {size}, every hash and tensor as the manifest says; loads on {on}",
            self.kind, self.name, self.files
        )
    }
}

/// Verifies and loads the bundle in `dir` as its manifest's kind says, for an operator who has just copied one
/// to a booth (`lifelike check-bundle`); the sessions are dropped again.
pub fn check(dir: &Path) -> Result<Checked> {
    let v = verify(dir)?;
    let checked = Checked {
        kind: v.manifest.kind,
        name: v.manifest.name.clone(),
        files: v.manifest.files.len(),
        bytes: v.manifest.files.iter().map(|f| f.bytes).sum(),
        providers: gpu_providers(),
    };
    match checked.kind {
        Kind::Diffusion => drop(DiffusionBundle::from_verified(v)?),
        Kind::Parser => drop(ParserBundle::from_verified(v)?),
        Kind::Vqa => drop(VqaBundle::from_verified(v)?),
    }
    Ok(checked)
}

// ---------------------------------------------------------------------------------------------------------------
// Diffusion

/// diffusers' scheduler config: what SDS needs of it.
#[derive(Clone, Debug, Deserialize)]
pub struct SchedulerConfig {
    pub num_train_timesteps: usize,
    pub beta_start: f64,
    pub beta_end: f64,
    pub beta_schedule: String,
    #[serde(default = "epsilon")]
    pub prediction_type: String,
}

fn epsilon() -> String {
    "epsilon".into()
}

impl SchedulerConfig {
    /// ᾱ_t for t = 0..N-1 (diffusers' `alphas_cumprod`).
    pub fn alphas_cumprod(&self) -> Vec<f64> {
        let n = self.num_train_timesteps;
        let lerp = |a: f64, b: f64, i: usize| if n == 1 { a } else { a + (b - a) * i as f64 / (n - 1) as f64 };
        let mut acc = 1.0;
        (0..n)
            .map(|i| {
                let beta = match self.beta_schedule.as_str() {
                    "scaled_linear" => lerp(self.beta_start.sqrt(), self.beta_end.sqrt(), i).powi(2),
                    _ => lerp(self.beta_start, self.beta_end, i),
                };
                acc *= 1.0 - beta;
                acc
            })
            .collect()
    }
}

#[derive(Debug, Deserialize)]
struct DiffusionConfig {
    resolution: u32,
}

#[derive(Debug, Deserialize, Default)]
struct VaeConfig {
    scaling_factor: Option<f32>,
}

/// A loaded Stable Diffusion class model.
pub struct DiffusionBundle {
    pub name: String,
    pub dir: PathBuf,
    pub text_encoder: Model,
    pub unet: Model,
    pub vae_encoder: Model,
    pub vae_decoder: Model,
    pub tokenizer: ClipTokenizer,
    pub scheduler: SchedulerConfig,
    /// The latent scaling of the VAE (0.18215 for SD 1.5; Optimum's graphs leave it to the pipeline).
    pub scaling_factor: f32,
    /// The square pixel size the VAE is fed.
    pub resolution: u32,
    /// The GPU providers sessions were created with (empty: CPU).
    pub providers: Vec<&'static str>,
}

impl fmt::Debug for DiffusionBundle {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("DiffusionBundle").field("name", &self.name).field("dir", &self.dir).finish()
    }
}

impl DiffusionBundle {
    pub fn load(dir: &Path) -> Result<Self> {
        Self::from_verified(verify(dir)?)
    }

    /// Loads a bundle [`verify`] has checked (its files are not hashed again).
    pub fn from_verified(v: Verified) -> Result<Self> {
        expect_kind(&v, Kind::Diffusion)?;
        let cfg: DiffusionConfig = config(&v)?;
        if cfg.resolution == 0 || !cfg.resolution.is_multiple_of(8) {
            return Err(Error::asset(
                v.dir.join(MANIFEST_FILE),
                "diffusion config: resolution must be a multiple of 8",
            ));
        }
        let scheduler: SchedulerConfig = v.read_json("scheduler/scheduler_config.json")?;
        let sched_path = v.file("scheduler/scheduler_config.json");
        if scheduler.num_train_timesteps < 2 || !matches!(scheduler.beta_schedule.as_str(), "scaled_linear" | "linear")
        {
            return Err(Error::asset(
                &sched_path,
                format!(
                    "beta_schedule {:?} with {} timesteps: this code knows scaled_linear and linear",
                    scheduler.beta_schedule, scheduler.num_train_timesteps
                ),
            ));
        }
        if !matches!(scheduler.prediction_type.as_str(), "epsilon" | "v_prediction") {
            return Err(Error::asset(
                &sched_path,
                format!("prediction_type {:?}: this code knows epsilon and v_prediction", scheduler.prediction_type),
            ));
        }
        let vae: VaeConfig = if v.manifest.files.iter().any(|f| f.path == "vae_encoder/config.json") {
            v.read_json("vae_encoder/config.json")?
        } else {
            VaeConfig::default()
        };
        let tokenizer = ClipTokenizer::from_files(
            &v.file("tokenizer/vocab.json"),
            &v.file("tokenizer/merges.txt"),
            v.manifest
                .files
                .iter()
                .any(|f| f.path == "tokenizer/tokenizer_config.json")
                .then(|| v.file("tokenizer/tokenizer_config.json"))
                .as_deref(),
        )?;
        // Sessions last: everything that can be refused without ONNX Runtime has been.
        let mut graphs = load_graphs(&v)?;
        let mut take = |p: &str| graphs.remove(p).expect("loaded");
        Ok(DiffusionBundle {
            name: v.manifest.name.clone(),
            dir: v.dir.clone(),
            text_encoder: take("text_encoder/model.onnx"),
            unet: take("unet/model.onnx"),
            vae_encoder: take("vae_encoder/model.onnx"),
            vae_decoder: take("vae_decoder/model.onnx"),
            tokenizer,
            scheduler,
            scaling_factor: vae.scaling_factor.unwrap_or(0.18215),
            resolution: cfg.resolution,
            providers: gpu_providers(),
        })
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Parser

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParserConfig {
    pub labels: Vec<String>,
    /// [height, width] the image is resized to.
    pub input_size: [u32; 2],
    pub mean: [f32; 3],
    pub std: [f32; 3],
}

/// A loaded human parser.
pub struct ParserBundle {
    pub name: String,
    pub model: Model,
    pub config: ParserConfig,
}

impl ParserBundle {
    pub fn load(dir: &Path) -> Result<Self> {
        Self::from_verified(verify(dir)?)
    }

    /// Loads a bundle [`verify`] has checked (its files are not hashed again).
    pub fn from_verified(v: Verified) -> Result<Self> {
        expect_kind(&v, Kind::Parser)?;
        let config: ParserConfig = config(&v)?;
        let logits = v.entry("model.onnx").outputs.as_ref().and_then(|o| o.iter().find(|t| t.name == "logits"));
        if let Some(Dim::Fixed(c)) = logits.and_then(|t| t.shape.get(1))
            && *c as usize != config.labels.len()
        {
            return Err(Error::asset(
                v.dir.join(MANIFEST_FILE),
                format!("model.onnx has {c} classes, the config names {}", config.labels.len()),
            ));
        }
        let mut graphs = load_graphs(&v)?;
        Ok(ParserBundle { name: v.manifest.name.clone(), model: graphs.remove("model.onnx").expect("loaded"), config })
    }

    /// The class of every logit cell for an sRGB image (`rgb`: row-major, 3 values in [0,1] per pixel), resized
    /// (bilinear) to the config's input size and normalised with its mean and std. Returns (labels, height, width)
    /// at the logits' resolution.
    pub fn parse(&self, rgb: &[f32], width: usize, height: usize) -> Result<(Vec<u16>, usize, usize)> {
        let [h, w] = self.config.input_size.map(|v| v as usize);
        let resized = super::resize::resize_bilinear(rgb, width, height, w, h, 3);
        let mut chw = vec![0.0f32; 3 * h * w];
        for p in 0..h * w {
            for c in 0..3 {
                chw[c * h * w + p] = (resized[3 * p + c] - self.config.mean[c]) / self.config.std[c];
            }
        }
        let out = self
            .model
            .run(&[("pixel_values", Feed::F32(&chw, vec![1, 3, h as i64, w as i64]))], &["logits"])?
            .remove(0);
        let (shape, logits) = out;
        if shape.len() != 4 || shape[1] != self.config.labels.len() {
            return Err(Error::Runtime(format!("{}: logits of shape {shape:?}", self.model.path.display())));
        }
        Ok((super::prompt::argmax_labels(&logits, shape[1], shape[2], shape[3]), shape[2], shape[3]))
    }

    /// TeCH's garment set G for an image and (optionally) its person mask at the image's size.
    pub fn garments(
        &self,
        rgb: &[f32],
        width: usize,
        height: usize,
        person: Option<&[bool]>,
    ) -> Result<Vec<super::prompt::Garment>> {
        let (labels, lh, lw) = self.parse(rgb, width, height)?;
        // The mask at the labels' resolution, nearest pixel (the code resizes its alpha the same way).
        let mask: Option<Vec<bool>> =
            person.map(|m| (0..lh * lw).map(|i| m[((i / lw) * height / lh) * width + (i % lw) * width / lw]).collect());
        Ok(super::prompt::garments_in(&labels, mask.as_deref(), &self.config.labels, 1))
    }
}

// ---------------------------------------------------------------------------------------------------------------
// VQA

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VqaConfig {
    pub input_size: [u32; 2],
    pub mean: [f32; 3],
    pub std: [f32; 3],
    pub bos_token_id: i64,
    pub eos_token_id: i64,
    pub pad_token_id: i64,
    pub max_answer_tokens: usize,
}

/// A loaded BLIP-style VQA model: greedy answers to questions about one image.
pub struct VqaBundle {
    pub name: String,
    pub vision: Model,
    pub text_encoder: Model,
    pub text_decoder: Model,
    pub tokenizer: WordPiece,
    pub config: VqaConfig,
}

/// The vision encoder's output for one image, computed once and asked many questions.
pub struct ImageEmbeds {
    values: Vec<f32>,
    shape: Vec<usize>,
}

impl VqaBundle {
    pub fn load(dir: &Path) -> Result<Self> {
        Self::from_verified(verify(dir)?)
    }

    /// Loads a bundle [`verify`] has checked (its files are not hashed again).
    pub fn from_verified(v: Verified) -> Result<Self> {
        expect_kind(&v, Kind::Vqa)?;
        let config: VqaConfig = config(&v)?;
        let vocab: Vec<String> = v.read_text("vocab.txt")?.lines().map(str::to_string).collect();
        for id in [config.bos_token_id, config.eos_token_id, config.pad_token_id] {
            if id < 0 || id as usize >= vocab.len() {
                return Err(Error::asset(
                    v.file("vocab.txt"),
                    format!("the config's token id {id} is outside the vocabulary of {}", vocab.len()),
                ));
            }
        }
        if config.max_answer_tokens == 0 {
            return Err(Error::asset(v.dir.join(MANIFEST_FILE), "vqa config: max_answer_tokens must be at least 1"));
        }
        let tokenizer = WordPiece::new(vocab)
            .ok_or_else(|| Error::asset(v.file("vocab.txt"), "the vocabulary lacks [UNK], [CLS] or [SEP]"))?;
        let mut graphs = load_graphs(&v)?;
        let mut take = |p: &str| graphs.remove(p).expect("loaded");
        Ok(VqaBundle {
            name: v.manifest.name.clone(),
            vision: take("vision_model.onnx"),
            text_encoder: take("text_encoder.onnx"),
            text_decoder: take("text_decoder.onnx"),
            tokenizer,
            config,
        })
    }

    /// The vision encoder on an sRGB image (`rgb`: row-major, 3 values in [0,1] per pixel), resized bilinearly to
    /// the config's size (BLIP's processor resizes bicubically) and normalised with its mean and std.
    pub fn embed_image(&self, rgb: &[f32], width: usize, height: usize) -> Result<ImageEmbeds> {
        let [h, w] = self.config.input_size.map(|v| v as usize);
        let resized = super::resize::resize_bilinear(rgb, width, height, w, h, 3);
        let mut chw = vec![0.0f32; 3 * h * w];
        for p in 0..h * w {
            for c in 0..3 {
                chw[c * h * w + p] = (resized[3 * p + c] - self.config.mean[c]) / self.config.std[c];
            }
        }
        let (shape, values) = self
            .vision
            .run(&[("pixel_values", Feed::F32(&chw, vec![1, 3, h as i64, w as i64]))], &["image_embeds"])?
            .remove(0);
        if shape.len() != 3 || shape[0] != 1 {
            return Err(Error::Runtime(format!("{}: image_embeds of shape {shape:?}", self.vision.path.display())));
        }
        Ok(ImageEmbeds { values, shape })
    }

    /// BLIP's answer: the question ([CLS] q [SEP]) encoded over the image, then the decoder run greedily from
    /// `bos_token_id` until `eos_token_id` or `max_answer_tokens` (no key-value cache: answers are 1-3 words).
    pub fn ask(&self, image: &ImageEmbeds, question: &str) -> Result<String> {
        let ids = self.tokenizer.encode_question(question);
        let s = ids.len();
        let ones = vec![1i64; s.max(self.config.max_answer_tokens + 1)];
        let (n, d) = (image.shape[1] as i64, image.shape[2] as i64);
        let (qs, q) = self
            .text_encoder
            .run(
                &[
                    ("input_ids", Feed::I64(&ids, vec![1, s as i64])),
                    ("attention_mask", Feed::I64(&ones[..s], vec![1, s as i64])),
                    ("encoder_hidden_states", Feed::F32(&image.values, vec![1, n, d])),
                ],
                &["last_hidden_state"],
            )?
            .remove(0);
        if qs.len() != 3 || qs[1] != s {
            return Err(Error::Runtime(format!(
                "{}: question states of shape {qs:?}",
                self.text_encoder.path.display()
            )));
        }
        let mut answer = vec![self.config.bos_token_id];
        for _ in 0..self.config.max_answer_tokens {
            let t = answer.len();
            let (ls, logits) = self
                .text_decoder
                .run(
                    &[
                        ("input_ids", Feed::I64(&answer, vec![1, t as i64])),
                        ("attention_mask", Feed::I64(&ones[..t], vec![1, t as i64])),
                        ("encoder_hidden_states", Feed::F32(&q, vec![1, s as i64, qs[2] as i64])),
                        ("encoder_attention_mask", Feed::I64(&ones[..s], vec![1, s as i64])),
                    ],
                    &["logits"],
                )?
                .remove(0);
            if ls.len() != 3 || ls[1] != t || ls[2] == 0 {
                return Err(Error::Runtime(format!("{}: logits of shape {ls:?}", self.text_decoder.path.display())));
            }
            let last = &logits[(t - 1) * ls[2]..t * ls[2]];
            let next = (0..last.len()).fold(0, |best, i| if last[i] > last[best] { i } else { best }) as i64;
            if next == self.config.eos_token_id {
                break;
            }
            answer.push(next);
        }
        Ok(self.tokenizer.decode(&answer[1..]))
    }
}

/// TeCH's text guidance end to end (section 3.1): the parser's garments inside the person mask, the questions
/// put to the VQA model about the image, and P with the subject `token`.
pub fn describe_image(
    parser: &ParserBundle,
    vqa: &VqaBundle,
    rgb: &[f32],
    width: usize,
    height: usize,
    person: Option<&[bool]>,
    token: &str,
) -> Result<super::prompt::Description> {
    let garments = parser.garments(rgb, width, height, person)?;
    let image = vqa.embed_image(rgb, width, height)?;
    super::prompt::describe(&garments, token, &mut |q: &str| vqa.ask(&image, q))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::guidance::prompt::Garment;
    use serde_json::Value;

    fn fixtures() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/fixtures")
    }

    /// A private copy of a fixture bundle to break.
    fn copy(kind: &str, tag: &str) -> PathBuf {
        fn walk(from: &Path, to: &Path) {
            std::fs::create_dir_all(to).unwrap();
            for e in std::fs::read_dir(from).unwrap() {
                let e = e.unwrap();
                let target = to.join(e.file_name());
                if e.file_type().unwrap().is_dir() {
                    walk(&e.path(), &target);
                } else {
                    std::fs::copy(e.path(), target).unwrap();
                }
            }
        }
        let dir = std::env::temp_dir().join(format!("lifelike-bundle-{kind}-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        walk(&fixtures().join(kind), &dir);
        dir
    }

    fn edit_manifest(dir: &Path, f: impl FnOnce(&mut Value)) {
        let p = dir.join(MANIFEST_FILE);
        let mut v: Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        f(&mut v);
        std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    }

    fn file_entry<'a>(v: &'a mut Value, path: &str) -> &'a mut Value {
        v["files"].as_array_mut().unwrap().iter_mut().find(|f| f["path"] == path).unwrap()
    }

    fn err_of<T>(r: Result<T>) -> String {
        match r {
            Ok(_) => panic!("the bundle was accepted"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn the_fixture_bundles_load() {
        let d = DiffusionBundle::load(&fixtures().join("diffusion")).unwrap();
        assert_eq!((d.resolution, d.scaling_factor, d.scheduler.num_train_timesteps), (64, 0.18215, 1000));
        assert_eq!(d.unet.input_dtype("timestep"), Some("int64"));
        assert!(d.providers.is_empty(), "the CPU wheel has no GPU providers: {:?}", d.providers);
        let p = ParserBundle::load(&fixtures().join("parser")).unwrap();
        assert_eq!(p.config.labels.len(), 18);
        let q = VqaBundle::load(&fixtures().join("vqa")).unwrap();
        assert_eq!((q.tokenizer.cls, q.tokenizer.sep), (101, 102));
    }

    #[test]
    fn a_bundle_that_does_not_match_its_manifest_is_refused_naming_the_file() {
        // (what is broken, how, the file the error must name, words it must contain)
        type Break = Box<dyn Fn(&Path)>;
        let cases: Vec<(&str, Break, &str, &str)> = vec![
            (
                "a changed byte",
                Box::new(|d| {
                    let p = d.join("unet/model.onnx");
                    let mut b = std::fs::read(&p).unwrap();
                    let last = b.len() - 1;
                    b[last] ^= 1;
                    std::fs::write(p, b).unwrap();
                }),
                "unet/model.onnx",
                "sha256 mismatch",
            ),
            (
                "a missing file",
                Box::new(|d| std::fs::remove_file(d.join("tokenizer/merges.txt")).unwrap()),
                "tokenizer/merges.txt",
                "missing bundle file",
            ),
            (
                "a truncated file",
                Box::new(|d| {
                    let p = d.join("vae_decoder/model.onnx");
                    let b = std::fs::read(&p).unwrap();
                    std::fs::write(p, &b[..b.len() / 2]).unwrap();
                }),
                "vae_decoder/model.onnx",
                "bytes",
            ),
            (
                "a required graph not listed",
                Box::new(|d| {
                    edit_manifest(d, |v| {
                        v["files"].as_array_mut().unwrap().retain(|f| f["path"] != "vae_encoder/model.onnx")
                    })
                }),
                "manifest.json",
                "vae_encoder/model.onnx",
            ),
            (
                "a renamed input",
                Box::new(|d| {
                    edit_manifest(d, |v| file_entry(v, "unet/model.onnx")["inputs"][0]["name"] = "latents".into())
                }),
                "manifest.json",
                "unet/model.onnx: this code needs input \"sample\"",
            ),
            (
                "a latent with 5 channels",
                Box::new(|d| {
                    edit_manifest(d, |v| file_entry(v, "unet/model.onnx")["inputs"][0]["shape"][1] = 5.into())
                }),
                "manifest.json",
                "sample float32[batch,5,height,width] is not what this code handles",
            ),
            (
                "a manifest shape the graph does not have",
                Box::new(|d| {
                    edit_manifest(d, |v| {
                        file_entry(v, "text_encoder/model.onnx")["outputs"][1]["shape"][1] = 512.into()
                    })
                }),
                "text_encoder/model.onnx",
                "graph outputs do not match",
            ),
            (
                "a manifest name the graph does not have",
                Box::new(|d| {
                    edit_manifest(d, |v| {
                        file_entry(v, "text_encoder/model.onnx")["outputs"][1]["name"] = "pooled".into()
                    })
                }),
                "text_encoder/model.onnx",
                "graph outputs do not match",
            ),
            (
                "a path outside the bundle",
                Box::new(|d| {
                    edit_manifest(d, |v| file_entry(v, "model_index.json")["path"] = "../model_index.json".into())
                }),
                "manifest.json",
                "inside the bundle",
            ),
            (
                "an unknown beta schedule",
                Box::new(|d| {
                    let p = d.join("scheduler/scheduler_config.json");
                    let text = std::fs::read_to_string(&p).unwrap().replace("scaled_linear", "squaredcos_cap_v2");
                    std::fs::write(&p, &text).unwrap();
                    let digest: String = Sha256::digest(text.as_bytes()).iter().map(|b| format!("{b:02x}")).collect();
                    edit_manifest(d, |v| {
                        let e = file_entry(v, "scheduler/scheduler_config.json");
                        e["sha256"] = digest.into();
                        e["bytes"] = text.len().into();
                    })
                }),
                "scheduler/scheduler_config.json",
                "beta_schedule",
            ),
        ];
        for (i, (what, breaks, file, words)) in cases.iter().enumerate() {
            let dir = copy("diffusion", &format!("break{i}"));
            breaks(&dir);
            let e = err_of(DiffusionBundle::load(&dir));
            assert!(e.contains(&dir.join(file).display().to_string()), "{what}: the error names {file}: {e}");
            assert!(e.contains(words), "{what}: {e}");
            std::fs::remove_dir_all(&dir).unwrap();
        }
    }

    #[test]
    fn every_file_is_checked_before_any_graph_is_loaded() {
        // The UNet is not an ONNX graph (its manifest entry updated to match) and the VAE decoder, listed after it,
        // has a wrong hash: the hash is what is reported, so no session was attempted before all files passed.
        let dir = copy("diffusion", "order");
        let junk = b"not an onnx graph".to_vec();
        std::fs::write(dir.join("unet/model.onnx"), &junk).unwrap();
        let digest: String = Sha256::digest(&junk).iter().map(|b| format!("{b:02x}")).collect();
        edit_manifest(&dir, |v| {
            let e = file_entry(v, "unet/model.onnx");
            e["sha256"] = digest.into();
            e["bytes"] = junk.len().into();
            file_entry(v, "vae_decoder/model.onnx")["sha256"] = "0".repeat(64).into();
        });
        let e = err_of(DiffusionBundle::load(&dir));
        assert!(e.contains("vae_decoder/model.onnx") && e.contains("sha256"), "{e}");
        // With the decoder's hash right again, the UNet is refused by ONNX Runtime, naming it.
        let good = copy("diffusion", "order-good");
        let manifest: Value =
            serde_json::from_str(&std::fs::read_to_string(good.join(MANIFEST_FILE)).unwrap()).unwrap();
        let right = manifest["files"]
            .as_array()
            .unwrap()
            .iter()
            .find(|f| f["path"] == "vae_decoder/model.onnx")
            .unwrap()["sha256"]
            .clone();
        edit_manifest(&dir, |v| file_entry(v, "vae_decoder/model.onnx")["sha256"] = right);
        let e = err_of(DiffusionBundle::load(&dir));
        assert!(e.contains("unet/model.onnx") && e.contains("not a valid ONNX model"), "{e}");
        for d in [dir, good] {
            std::fs::remove_dir_all(d).unwrap();
        }
    }

    #[test]
    fn every_fixture_bundle_checks() {
        for kind in ["diffusion", "diffusion-fp16", "diffusion-variants", "parser", "vqa"] {
            let c = check(&fixtures().join(kind)).unwrap();
            assert!(c.to_string().contains("loads on CPU"), "{c}");
        }
        let c = check(&fixtures().join("parser")).unwrap();
        assert_eq!((c.kind, c.files), (Kind::Parser, 2));
        assert!(check(&fixtures()).unwrap_err().to_string().contains("missing bundle manifest"));
    }

    #[test]
    fn a_bundle_of_another_kind_is_refused() {
        let e = err_of(ParserBundle::load(&fixtures().join("diffusion")));
        assert!(e.contains("this is a diffusion bundle, a parser bundle is needed"), "{e}");
        let e = err_of(DiffusionBundle::load(&fixtures().join("no-such-bundle")));
        assert!(e.contains("missing bundle manifest"), "{e}");
    }

    #[test]
    fn the_vqa_model_is_asked_greedily_and_its_answers_build_the_prompt() {
        // The fixture's decoder answers "yes" after [DEC] and stops after it: every answer is "yes".
        let vqa = VqaBundle::load(&fixtures().join("vqa")).unwrap();
        let image = vqa.embed_image(&[0.5; 8 * 8 * 3], 8, 8).unwrap();
        assert_eq!(vqa.ask(&image, "Is this person wearing hat?").unwrap(), "yes");
        let parser = ParserBundle::load(&fixtures().join("parser")).unwrap();
        let colours: HashMap<String, [f32; 3]> =
            serde_json::from_str(&std::fs::read_to_string(fixtures().join("parser/reference_colours.json")).unwrap())
                .unwrap();
        let img: Vec<f32> = (0..64 * 64).flat_map(|i| colours[if i < 64 * 32 { "hat" } else { "skirt" }]).collect();
        let d = describe_image(&parser, &vqa, &img, 64, 64, None, "sks").unwrap();
        assert_eq!(d.garments, [Garment::Hat, Garment::Skirt]);
        // "yes" for the gender is no class noun; the hat is confirmed ("yes"), the skirt needs no confirmation.
        assert_eq!(d.prompt, "a sks person, yes hair, yes, sks yes hat, sks yes skirt, yes beard, yes");
        assert_eq!(d.asked.len(), 14);
    }

    #[test]
    fn the_parser_finds_garments_from_its_classes() {
        // The fixture parser labels each 4x4 block with the nearest of its reference colours.
        let p = ParserBundle::load(&fixtures().join("parser")).unwrap();
        let colours: HashMap<String, [f32; 3]> =
            serde_json::from_str(&std::fs::read_to_string(fixtures().join("parser/reference_colours.json")).unwrap())
                .unwrap();
        // At the parser's input size (64 x 64) with parts on its 4 x 4 cells: a resize would blend neighbouring
        // colours into others (hat red next to a green top reads as the belt's brown).
        let (w, h) = (64usize, 64usize);
        let mut img = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            for x in 0..w {
                let class = if !(8..56).contains(&x) {
                    "background"
                } else if y < 16 {
                    "hat"
                } else if y < 40 {
                    "upper-clothes"
                } else {
                    "pants"
                };
                img.extend_from_slice(&colours[class]);
            }
        }
        let found = p.garments(&img, w, h, None).unwrap();
        assert_eq!(found, [Garment::Hat, Garment::UpperClothes, Garment::Pants]);
        // The hat outside the person mask does not count.
        let mask: Vec<bool> = (0..w * h).map(|i| i / w >= 16).collect();
        assert_eq!(p.garments(&img, w, h, Some(&mask)).unwrap(), [Garment::UpperClothes, Garment::Pants]);
    }
}
