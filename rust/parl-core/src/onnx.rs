//! The ONNX Runtime model: a bundle's encoder, feasibility and transition graphs.
//!
//! ONNX Runtime is loaded at run time from an absolute path (the `onnxruntime` Python wheel ships
//! `capi/libonnxruntime.so.*`); nothing is downloaded or linked at build time. Loading a bundle
//! reads the manifest with [`read_manifest`] (containment, size caps, field types) and checks every
//! graph's input and output names, dtypes and shapes against it.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use ort::environment::Environment;
use ort::session::Session;
use ort::session::builder::GraphOptimizationLevel;
use ort::value::{TensorElementType, TensorRef, ValueType};

use crate::error::{Error, Result};
use crate::manifest::check_inputs;
pub use crate::manifest::{BUNDLE_FORMAT, BUNDLE_FORMATS, GraphIo, Manifest, read_manifest};
use crate::model::{Model, PairBatch, StateBatch};
use crate::schema::ActionSchema;

/// Most intra-op threads a session may ask for, whatever the machine.
pub const MAX_THREADS: usize = 64;

/// Most intra-op threads a session may ask for here: the CPUs this process may use (as the
/// standard library counts them, cgroup quotas and affinity included), at most [`MAX_THREADS`].
pub fn max_threads() -> usize {
    std::thread::available_parallelism()
        .map_or(1, usize::from)
        .min(MAX_THREADS)
}

static RUNTIME: OnceLock<std::result::Result<(PathBuf, Environment), String>> = OnceLock::new();

/// Load ONNX Runtime from `library` (an absolute path to `libonnxruntime.so*`), once per process.
/// Later calls return the first call's outcome.
pub fn init_runtime(library: &Path) -> Result<()> {
    let runtime = RUNTIME.get_or_init(|| {
        if !library.is_absolute() {
            return Err(format!(
                "the ONNX Runtime library path must be absolute, got {}",
                library.display()
            ));
        }
        if !library.is_file() {
            return Err(format!("no ONNX Runtime library at {}", library.display()));
        }
        let env = ort::init_from(library)
            .map_err(|e| format!("cannot load ONNX Runtime from {}: {e}", library.display()))?
            .with_name("parl")
            .build()
            .map_err(|e| format!("cannot start ONNX Runtime: {e}"))?;
        Ok((library.to_path_buf(), env))
    });
    runtime
        .as_ref()
        .map(|_| ())
        .map_err(|e| Error::Bundle(e.clone()))
}

fn environment() -> Result<&'static Environment> {
    match RUNTIME.get() {
        Some(Ok((_, env))) => Ok(env),
        Some(Err(e)) => Err(Error::Bundle(e.clone())),
        None => Err(Error::Bundle(
            "ONNX Runtime is not loaded: call init_runtime(path to libonnxruntime.so*) first"
                .into(),
        )),
    }
}

/// Session settings.
#[derive(Debug, Clone)]
pub struct SessionOptions {
    /// Intra-op threads per graph (0 = ONNX Runtime's default), at most [`max_threads`].
    pub threads: usize,
}

impl SessionOptions {
    /// Reject a thread count above what this machine offers ([`max_threads`]).
    pub fn validate(&self) -> Result<()> {
        let max = max_threads();
        if self.threads > max {
            return Err(Error::Input(format!(
                "threads must be at most {max} (the CPUs available here, capped at {MAX_THREADS}), \
                 got {}",
                self.threads
            )));
        }
        Ok(())
    }
}

impl Default for SessionOptions {
    fn default() -> Self {
        Self { threads: 1 }
    }
}

/// A loaded bundle: the manifest, the schema and the three graphs (four with format 2).
pub struct OnnxModel {
    manifest: Manifest,
    schema: ActionSchema,
    encoder: Graph,
    feasibility: Graph,
    transition: Graph,
    feasibility_all: Option<Graph>,
    latent_len: usize,
    mask_len: usize,
    observation_len: usize,
}

fn product(shape: &[usize]) -> usize {
    shape.iter().product()
}

impl OnnxModel {
    /// Load and validate the bundle in `dir`.
    pub fn load(dir: &Path, options: &SessionOptions) -> Result<Self> {
        options.validate()?;
        let env = environment()?;
        let manifest = read_manifest(dir)?;
        let schema = ActionSchema::from_value(&manifest.schema)?;
        let open = |io: &GraphIo| open_session(env, &io.path, options.threads);
        let encoder = open(&manifest.graphs.encoder)?;
        let feasibility = open(&manifest.graphs.feasibility)?;
        let transition = open(&manifest.graphs.transition)?;
        let feasibility_all = manifest
            .graphs
            .feasibility_all
            .as_ref()
            .map(open)
            .transpose()?;

        let k = schema.max_tokens();
        let obs = &manifest.observation_shape;
        let lat = &manifest.latent_shape;
        let n = manifest.num_objects;
        let mask_input = n.map(|n| ("object_mask", TensorElementType::Bool, vec![n]));
        let mut enc_in = vec![("observation", TensorElementType::Float32, obs.clone())];
        let mut pair_in = vec![("latent", TensorElementType::Float32, lat.clone())];
        enc_in.extend(mask_input.clone());
        pair_in.extend(mask_input);
        pair_in.push(("action", TensorElementType::Int64, vec![k]));
        check_graph(
            "encoder",
            &encoder,
            &manifest.graphs.encoder,
            &enc_in,
            &[("latent", lat.clone())],
        )?;
        check_graph(
            "feasibility",
            &feasibility,
            &manifest.graphs.feasibility,
            &pair_in,
            &[("feasibility", vec![])],
        )?;
        check_graph(
            "transition",
            &transition,
            &manifest.graphs.transition,
            &pair_in,
            &[("next_latent", lat.clone())],
        )?;
        if let (Some(session), Some(io)) = (&feasibility_all, &manifest.graphs.feasibility_all) {
            let state_in: Vec<Expected> = pair_in
                .iter()
                .filter(|e| e.0 != "action")
                .cloned()
                .collect();
            check_graph(
                "feasibility_all",
                session,
                io,
                &state_in,
                &[("feasibility", vec![schema.num_actions()])],
            )?;
        }
        let threads = options.threads;
        let graphs = &manifest.graphs;
        let encoder = Graph::new(encoder, &graphs.encoder, threads);
        let feasibility = Graph::new(feasibility, &graphs.feasibility, threads);
        let transition = Graph::new(transition, &graphs.transition, threads);
        let feasibility_all = feasibility_all
            .zip(graphs.feasibility_all.as_ref())
            .map(|(s, io)| Graph::new(s, io, threads));
        Ok(Self {
            latent_len: product(lat),
            mask_len: n.unwrap_or(0),
            observation_len: product(obs),
            manifest,
            schema,
            encoder,
            feasibility,
            transition,
            feasibility_all,
        })
    }

    /// The bundle's manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The bundle's action schema.
    pub fn schema(&self) -> &ActionSchema {
        &self.schema
    }

    /// Values per observation.
    pub fn observation_len(&self) -> usize {
        self.observation_len
    }

    /// Check latents given directly (to plan from): finite and inside the bundle's
    /// `input_range.latent`, else (without one) at most [`crate::manifest::INPUT_ABS_CAP`] in
    /// magnitude. Latents rolled by the search itself are not checked.
    pub fn check_latents(&self, latents: &[f32]) -> Result<()> {
        check_inputs(
            "latent",
            latents,
            &self.manifest.latent_shape,
            self.manifest.input_range.latent,
        )
    }

    /// Encode `n` observations (and their object masks) into latents. Every observation value
    /// must be finite and inside the bundle's `input_range.observation` (without one, at most
    /// [`crate::manifest::INPUT_ABS_CAP`] in magnitude).
    pub fn encode(&self, observations: &[f32], masks: &[bool], n: usize) -> Result<Vec<f32>> {
        if observations.len() != n * self.observation_len || masks.len() != n * self.mask_len {
            return Err(Error::Input(format!(
                "{n} observations need {} values and {} mask values, got {} and {}",
                n * self.observation_len,
                n * self.mask_len,
                observations.len(),
                masks.len()
            )));
        }
        check_inputs(
            "observation",
            observations,
            &self.manifest.observation_shape,
            self.manifest.input_range.observation,
        )?;
        let mut shape = vec![n];
        shape.extend(&self.manifest.observation_shape);
        self.encoder.with(|session| {
            let obs = tensor(&shape, observations)?;
            let out = if self.mask_len > 0 {
                let mask = tensor(&[n, self.mask_len], masks)?;
                session.run(ort::inputs!["observation" => obs, "object_mask" => mask])
            } else {
                session.run(ort::inputs!["observation" => obs])
            }
            .map_err(|e| Error::Model(format!("the encoder failed: {e}")))?;
            extract(&out["latent"], n * self.latent_len, "encoder")
        })
    }

    fn run_pairs(&self, which: &Graph, output: &str, b: &PairBatch<'_>) -> Result<Vec<f32>> {
        let mut lshape = vec![b.n];
        lshape.extend(&self.manifest.latent_shape);
        let k = self.schema.max_tokens();
        let width = if output == "feasibility" {
            1
        } else {
            self.latent_len
        };
        which.with(|session| {
            let latent = tensor(&lshape, b.latents)?;
            let action = tensor(&[b.n, k], b.actions)?;
            let out = if self.mask_len > 0 {
                let mask = tensor(&[b.n, self.mask_len], b.masks)?;
                session.run(
                    ort::inputs!["latent" => latent, "object_mask" => mask, "action" => action],
                )
            } else {
                session.run(ort::inputs!["latent" => latent, "action" => action])
            }
            .map_err(|e| Error::Model(format!("the {output} graph failed: {e}")))?;
            extract(&out[output], b.n * width, output)
        })
    }
}

fn poisoned() -> Error {
    Error::Model("a model session was poisoned by an earlier failure".into())
}

/// Open one session of the graph at `path` (already contained and size-checked by the loader).
fn open_session(env: &Environment, path: &Path, threads: usize) -> Result<Session> {
    let fail = |e: String| Error::Bundle(format!("cannot load {}: {e}", path.display()));
    Session::builder(env)
        .map_err(|e| fail(e.to_string()))?
        .with_optimization_level(GraphOptimizationLevel::All)
        .map_err(|e| fail(e.to_string()))?
        .with_intra_threads(threads)
        .map_err(|e| fail(e.to_string()))?
        .with_intra_op_spinning(false)
        .map_err(|e| fail(e.to_string()))?
        .commit_from_file(path)
        .map_err(|e| fail(e.to_string()))
}

/// One graph's sessions. `Session::run` needs exclusive use of a session, so each session serves
/// one call at a time: a call takes an idle session, or opens another when every one is busy,
/// and gives it back after. Threads sharing a model thus never wait on each other's inference;
/// the lock is held only to take or return a session. The pool grows to the number of calls
/// that ever ran at once.
struct Graph {
    path: PathBuf,
    threads: usize,
    idle: Mutex<Vec<Session>>,
}

impl Graph {
    fn new(first: Session, io: &GraphIo, threads: usize) -> Self {
        Self {
            path: io.path.clone(),
            threads,
            idle: Mutex::new(vec![first]),
        }
    }

    fn with<T>(&self, f: impl FnOnce(&mut Session) -> Result<T>) -> Result<T> {
        let taken = self.idle.lock().map_err(|_| poisoned())?.pop();
        let mut session = match taken {
            Some(session) => session,
            None => open_session(environment()?, &self.path, self.threads)?,
        };
        let out = f(&mut session);
        if let Ok(mut idle) = self.idle.lock() {
            idle.push(session);
        }
        out
    }
}

fn tensor<'a, T>(shape: &[usize], data: &'a [T]) -> Result<TensorRef<'a, T>>
where
    T: ort::value::PrimitiveTensorElementType + Clone + std::fmt::Debug + 'static,
{
    TensorRef::from_array_view((shape.to_vec(), data)).map_err(|e| {
        Error::Input(format!(
            "cannot build an input tensor of shape {shape:?}: {e}"
        ))
    })
}

fn extract(value: &ort::value::DynValue, expected: usize, graph: &str) -> Result<Vec<f32>> {
    let (_, data) = value
        .try_extract_tensor::<f32>()
        .map_err(|e| Error::Model(format!("the {graph} graph returned no float tensor: {e}")))?;
    if data.len() != expected {
        return Err(Error::Model(format!(
            "the {graph} graph returned {} values, expected {expected}",
            data.len()
        )));
    }
    Ok(data.to_vec())
}

fn element_name(t: TensorElementType) -> &'static str {
    match t {
        TensorElementType::Float32 => "float32",
        TensorElementType::Int64 => "int64",
        TensorElementType::Bool => "bool",
        _ => "another type",
    }
}

type Expected = (&'static str, TensorElementType, Vec<usize>);

/// Check a graph's signature: names as the manifest says and as the contract fixes, dtypes, and
/// every non-batch dimension either dynamic or equal to the manifest's.
fn check_graph(
    graph: &str,
    session: &Session,
    io: &GraphIo,
    inputs: &[Expected],
    outputs: &[(&'static str, Vec<usize>)],
) -> Result<()> {
    let expected_in: Vec<&str> = inputs.iter().map(|e| e.0).collect();
    if io.inputs != expected_in {
        return Err(Error::Bundle(format!(
            "the manifest lists {graph} inputs {:?}; a bundle of this kind has {expected_in:?}",
            io.inputs
        )));
    }
    let expected_out: Vec<&str> = outputs.iter().map(|e| e.0).collect();
    if io.outputs != expected_out {
        return Err(Error::Bundle(format!(
            "the manifest lists {graph} outputs {:?}; expected {expected_out:?}",
            io.outputs
        )));
    }
    let actual_in: Vec<&str> = session.inputs().iter().map(|o| o.name()).collect();
    let mut sorted_actual = actual_in.clone();
    let mut sorted_expected = expected_in.clone();
    sorted_actual.sort_unstable();
    sorted_expected.sort_unstable();
    if sorted_actual != sorted_expected {
        return Err(Error::Bundle(format!(
            "{}: the graph takes inputs {actual_in:?} but the manifest says {expected_in:?}",
            io.file
        )));
    }
    for (name, ty, shape) in inputs {
        let outlet = session
            .inputs()
            .iter()
            .find(|o| o.name() == *name)
            .expect("checked");
        check_value(&io.file, name, outlet.dtype(), Some(*ty), shape)?;
    }
    for (name, shape) in outputs {
        let outlet = session
            .outputs()
            .iter()
            .find(|o| o.name() == *name)
            .ok_or_else(|| {
                Error::Bundle(format!("{}: the graph has no output {name:?}", io.file))
            })?;
        check_value(
            &io.file,
            name,
            outlet.dtype(),
            Some(TensorElementType::Float32),
            shape,
        )?;
    }
    Ok(())
}

fn check_value(
    file: &str,
    name: &str,
    dtype: &ValueType,
    ty: Option<TensorElementType>,
    shape: &[usize],
) -> Result<()> {
    let ValueType::Tensor {
        ty: actual,
        shape: dims,
        ..
    } = dtype
    else {
        return Err(Error::Bundle(format!("{file}: {name:?} is not a tensor")));
    };
    if let Some(ty) = ty
        && *actual != ty
    {
        return Err(Error::Bundle(format!(
            "{file}: {name:?} is {}, expected {}",
            element_name(*actual),
            element_name(ty)
        )));
    }
    let dims: Vec<i64> = dims.iter().copied().collect();
    // A feasibility output may be [batch] or [batch, 1].
    let inner: &[i64] = if dims.is_empty() { &[] } else { &dims[1..] };
    let inner: Vec<i64> = if shape.is_empty() && inner == [1] {
        vec![]
    } else {
        inner.to_vec()
    };
    let fits = inner.len() == shape.len()
        && inner
            .iter()
            .zip(shape)
            .all(|(&d, &s)| d < 0 || d as usize == s);
    if !fits {
        return Err(Error::Bundle(format!(
            "{file}: {name:?} has shape {dims:?} but the manifest implies [batch, {}]",
            shape
                .iter()
                .map(|s| s.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    Ok(())
}

impl Model for OnnxModel {
    fn latent_len(&self) -> usize {
        self.latent_len
    }

    fn mask_len(&self) -> usize {
        self.mask_len
    }

    fn feasibility(&self, batch: &PairBatch<'_>) -> Result<Vec<f32>> {
        self.run_pairs(&self.feasibility, "feasibility", batch)
    }

    fn transition(&self, batch: &PairBatch<'_>) -> Result<Vec<f32>> {
        self.run_pairs(&self.transition, "next_latent", batch)
    }

    fn scores_all_actions(&self) -> bool {
        self.feasibility_all.is_some()
    }

    fn feasibility_all(&self, b: &StateBatch<'_>) -> Result<Vec<f32>> {
        let Some(which) = &self.feasibility_all else {
            return Err(Error::Model(
                "this bundle has no all-actions feasibility graph (format 1)".into(),
            ));
        };
        let mut lshape = vec![b.n];
        lshape.extend(&self.manifest.latent_shape);
        which.with(|session| {
            let latent = tensor(&lshape, b.latents)?;
            let out = if self.mask_len > 0 {
                let mask = tensor(&[b.n, self.mask_len], b.masks)?;
                session.run(ort::inputs!["latent" => latent, "object_mask" => mask])
            } else {
                session.run(ort::inputs!["latent" => latent])
            }
            .map_err(|e| Error::Model(format!("the feasibility_all graph failed: {e}")))?;
            extract(
                &out["feasibility"],
                b.n * self.schema.num_actions(),
                "feasibility_all",
            )
        })
    }
}
