//! `parl._core`: the Python binding of parl-core. A thin conversion layer: numpy arrays in and
//! out, the GIL released while planning, every error raised as the matching `parl.errors` class
//! and no panic crossing into Python.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2};
use parl_core::onnx::{OnnxModel, SessionOptions, init_runtime as core_init};
use parl_core::{DEFAULT_MEMORY_BUDGET_MB, Error, GoalPattern, Model, Query, SearchConfig};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyType};

/// Raise `err` as the `parl.errors` class of its kind.
fn to_py(py: Python<'_>, err: Error) -> PyErr {
    let (class, msg) = match err {
        Error::Schema(m) => ("SchemaError", m),
        Error::Input(m) => ("InputError", m),
        Error::Bundle(m) => ("BundleError", m),
        Error::Model(m) => ("ModelError", m),
    };
    match py
        .import("parl.errors")
        .and_then(|m| m.getattr(class))
        .and_then(|c| c.cast_into::<PyType>().map_err(PyErr::from))
    {
        Ok(cls) => PyErr::from_type(cls, msg),
        Err(e) => e,
    }
}

/// Run `f`, turning a panic into an `Error::Model` instead of unwinding into Python.
fn guarded<T>(f: impl FnOnce() -> Result<T, Error>) -> Result<T, Error> {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or_else(|payload| {
        let what = payload
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "unknown panic".into());
        Err(Error::Model(format!(
            "internal error in the planner: {what}"
        )))
    })
}

/// Load ONNX Runtime from the absolute path of a `libonnxruntime.so*`, once per process.
#[pyfunction]
fn init_runtime(py: Python<'_>, library: &str) -> PyResult<()> {
    guarded(|| core_init(Path::new(library))).map_err(|e| to_py(py, e))
}

/// Panic inside the guard (for the test that no panic crosses into Python).
#[pyfunction]
fn _panic_for_tests(py: Python<'_>) -> PyResult<()> {
    guarded(|| -> Result<(), Error> { panic!("deliberate test panic") }).map_err(|e| to_py(py, e))
}

/// Read and validate the manifest of the bundle in `bundle_dir` (containment, size caps, field
/// types; no graph is opened) and return its JSON text.
#[pyfunction]
fn read_manifest(py: Python<'_>, bundle_dir: &str) -> PyResult<String> {
    let dir = Path::new(bundle_dir).to_path_buf();
    py.detach(|| guarded(|| parl_core::manifest::read_manifest(&dir).map(|m| m.text)))
        .map_err(|e| to_py(py, e))
}

/// Most inference threads a planner may use on this machine.
#[pyfunction]
fn max_threads() -> usize {
    parl_core::onnx::max_threads()
}

/// One integer setting from `settings`, at least `min`, else an input error naming it.
fn count(settings: &Bound<'_, PyDict>, name: &str, min: usize) -> Result<usize, Error> {
    let bad = || {
        Error::Input(format!(
            "search setting {name} must be an integer of at least {min}"
        ))
    };
    let value = settings
        .get_item(name)
        .map_err(|_| bad())?
        .ok_or_else(|| Error::Input(format!("search setting {name} is missing")))?;
    if value.is_instance_of::<pyo3::types::PyBool>() {
        return Err(bad());
    }
    match value.extract::<usize>() {
        Ok(v) if v >= min => Ok(v),
        _ => Err(Error::Input(format!(
            "search setting {name} must be an integer of at least {min}, got {}",
            value.repr().map_or_else(|_| "?".into(), |r| r.to_string())
        ))),
    }
}

fn flag(settings: &Bound<'_, PyDict>, name: &str) -> Result<bool, Error> {
    let value = settings
        .get_item(name)
        .ok()
        .flatten()
        .ok_or_else(|| Error::Input(format!("search setting {name} is missing")))?;
    if !value.is_instance_of::<pyo3::types::PyBool>() {
        return Err(Error::Input(format!(
            "search setting {name} must be true or false"
        )));
    }
    value
        .extract::<bool>()
        .map_err(|_| Error::Input(format!("search setting {name} must be true or false")))
}

/// A setting that must be a number in [0, 1] (not a bool), else an input error naming it.
fn unit(settings: &Bound<'_, PyDict>, name: &str) -> Result<f32, Error> {
    settings
        .get_item(name)
        .ok()
        .flatten()
        .filter(|v| !v.is_instance_of::<pyo3::types::PyBool>())
        .and_then(|v| v.extract::<f64>().ok())
        .filter(|t| (0.0..=1.0).contains(t))
        .map(|t| t as f32)
        .ok_or_else(|| Error::Input(format!("search setting {name} must be in [0, 1]")))
}

/// The search settings of one call, from a dict of every field (`memory_budget_mb` optional),
/// each checked with an input error naming the field.
fn settings_from(settings: &Bound<'_, PyDict>) -> Result<SearchConfig, Error> {
    let budget = if settings
        .get_item("memory_budget_mb")
        .ok()
        .flatten()
        .is_some()
    {
        count(settings, "memory_budget_mb", 1)?
    } else {
        DEFAULT_MEMORY_BUDGET_MB
    };
    Ok(SearchConfig {
        beam_width: count(settings, "beam_width", 1)?,
        horizon: count(settings, "horizon", 1)?,
        max_batch: count(settings, "max_batch", 1)?,
        transition_batch: count(settings, "transition_batch", 1)?,
        accept_threshold: unit(settings, "accept_threshold")?,
        exhaustive: flag(settings, "exhaustive")?,
        dedupe: flag(settings, "dedupe")?,
        prune: flag(settings, "prune")?,
        distinct_actions: flag(settings, "distinct_actions")?,
        first_action_floor: unit(settings, "first_action_floor")?,
        memory_budget_mb: budget,
    })
}

/// A goal pattern as Python passes it: `(verb, [[concept, ...], ...])`.
type Goal = (String, Vec<Vec<String>>);

/// Goals `[(verb, [[concept, ...], ...]), ...]`, else an input error.
fn goals_from(goals: &Bound<'_, PyAny>) -> Result<Vec<Goal>, Error> {
    goals.extract().map_err(|_| {
        Error::Input(
            "goals must be a list of (verb, [[concept, ...], ...]) pairs, one per root".into(),
        )
    })
}

/// Excluded first actions, one list per root, each an action index of the schema.
fn excludes_from(
    excludes: &Bound<'_, PyAny>,
    num_actions: usize,
) -> Result<Vec<Vec<usize>>, Error> {
    let lists: Vec<Vec<i64>> = excludes.extract().map_err(|_| {
        Error::Input("excludes must be a list of lists of action indices, one per root".into())
    })?;
    lists
        .into_iter()
        .enumerate()
        .map(|(root, list)| {
            list.into_iter()
                .map(|a| {
                    usize::try_from(a)
                        .ok()
                        .filter(|&a| a < num_actions)
                        .ok_or_else(|| {
                            Error::Input(format!(
                                "root {root}: excluded action {a} is not an action index \
                                 (0..{num_actions})"
                            ))
                        })
                })
                .collect()
        })
        .collect()
}

/// A planner over one bundle. Thread-safe: searches from several threads share its sessions.
#[pyclass(frozen, module = "parl._core")]
struct Planner {
    model: OnnxModel,
    manifest_json: String,
}

fn plan_dict<'py>(
    py: Python<'py>,
    plan: &parl_core::Plan,
    encode_seconds: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("actions", plan.actions.clone())?;
    d.set_item("scores", plan.scores.clone())?;
    d.set_item("score", plan.score)?;
    let s = PyDict::new(py);
    s.set_item("evaluations", plan.stats.evaluations)?;
    s.set_item("transitions", plan.stats.transitions)?;
    s.set_item("depth", plan.stats.depth)?;
    s.set_item("duplicates", plan.stats.duplicates)?;
    s.set_item("pruned", plan.stats.pruned)?;
    s.set_item("model_seconds", plan.stats.model_seconds + encode_seconds)?;
    s.set_item("encode_seconds", encode_seconds)?;
    s.set_item("total_seconds", plan.stats.total_seconds + encode_seconds)?;
    s.set_item(
        "feasibility_batches",
        plan.stats.feasibility_batches.clone(),
    )?;
    s.set_item("transition_batches", plan.stats.transition_batches.clone())?;
    d.set_item("stats", s)?;
    Ok(d)
}

impl Planner {
    fn goal_masks(&self, goals: &[Goal]) -> Result<Vec<Vec<bool>>, Error> {
        goals
            .iter()
            .map(|(verb, args)| {
                self.model.schema().goal_mask(&GoalPattern {
                    verb: verb.clone(),
                    args: args.clone(),
                })
            })
            .collect()
    }

    /// Search from `n` roots given as latents; returns the plans and the encoder's seconds.
    fn search(
        &self,
        latents: &[f32],
        masks: &[bool],
        goals: &[Vec<bool>],
        excludes: &[Vec<usize>],
        config: &SearchConfig,
    ) -> Result<Vec<parl_core::Plan>, Error> {
        let (ll, ml) = (self.model.latent_len(), self.model.mask_len());
        let queries: Vec<Query> = (0..goals.len())
            .map(|i| Query {
                latent: &latents[i * ll..(i + 1) * ll],
                mask: &masks[i * ml..(i + 1) * ml],
                goal: &goals[i],
                exclude: &excludes[i],
            })
            .collect();
        parl_core::plan_batch(
            &self.model,
            self.model.schema().token_table(),
            config,
            &queries,
        )
    }
}

fn check_rows(what: &str, rows: usize, expected: usize) -> Result<(), Error> {
    if rows != expected {
        return Err(Error::Input(format!(
            "{what} has {rows} rows, expected {expected} (one per root)"
        )));
    }
    Ok(())
}

#[pymethods]
impl Planner {
    #[new]
    #[pyo3(signature = (bundle_dir, threads = None))]
    fn new(py: Python<'_>, bundle_dir: &str, threads: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let dir = Path::new(bundle_dir).to_path_buf();
        let threads = threads
            .map_or(Some(1), |t| {
                t.extract::<i64>()
                    .ok()
                    .filter(|_| !t.is_instance_of::<pyo3::types::PyBool>())
            })
            .and_then(|t| usize::try_from(t).ok())
            .ok_or_else(|| {
                to_py(
                    py,
                    Error::Input("threads must be a non-negative integer".into()),
                )
            })?;
        let model = py
            .detach(|| guarded(|| OnnxModel::load(&dir, &SessionOptions { threads })))
            .map_err(|e| to_py(py, e))?;
        let manifest_json = model.manifest().text.clone();
        Ok(Self {
            model,
            manifest_json,
        })
    }

    /// The manifest as loaded (JSON text).
    #[getter]
    fn manifest_json(&self) -> &str {
        &self.manifest_json
    }

    /// Number of enumerated actions.
    #[getter]
    fn num_actions(&self) -> usize {
        self.model.schema().num_actions()
    }

    /// `[num_actions, K]` token ids of every action.
    fn token_table<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let k = self.model.schema().max_tokens();
        let rows: Vec<Vec<i64>> = self
            .model
            .schema()
            .token_table()
            .chunks(k)
            .map(<[i64]>::to_vec)
            .collect();
        Ok(PyArray2::from_vec2(py, &rows)?)
    }

    /// The goal mask over actions of a pattern `(verb, [[concept, ...], ...])`.
    fn goal_mask<'py>(
        &self,
        py: Python<'py>,
        verb: String,
        args: Vec<Vec<String>>,
    ) -> PyResult<Bound<'py, PyArray1<bool>>> {
        let mask = self
            .goal_masks(&[(verb, args)])
            .map_err(|e| to_py(py, e))?
            .remove(0);
        Ok(mask.into_pyarray(py))
    }

    /// Encode `[n, obs_len]` observations (with `[n, N]` masks for object models) to
    /// `[n, latent_len]` latents.
    #[pyo3(signature = (observations, masks = None))]
    fn encode<'py>(
        &self,
        py: Python<'py>,
        observations: PyReadonlyArray2<'py, f32>,
        masks: Option<PyReadonlyArray2<'py, bool>>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let n = observations.as_array().shape()[0];
        let obs = observations.as_array().as_standard_layout().into_owned();
        let mask = masks.map(|m| m.as_array().as_standard_layout().into_owned());
        let ll = self.model.latent_len();
        let out = py
            .detach(|| {
                guarded(|| {
                    let m = mask
                        .as_ref()
                        .map_or(&[][..], |m| m.as_slice().unwrap_or(&[]));
                    self.model.encode(obs.as_slice().unwrap_or(&[]), m, n)
                })
            })
            .map_err(|e| to_py(py, e))?;
        let rows: Vec<Vec<f32>> = out.chunks(ll.max(1)).map(<[f32]>::to_vec).collect();
        if rows.is_empty() {
            return Ok(PyArray2::zeros(py, [0, ll], false));
        }
        Ok(PyArray2::from_vec2(py, &rows)?)
    }

    /// Plan from `n` roots. `observations` `[n, obs_len]` (or latents `[n, latent_len]` with
    /// `from_latents`), `masks` `[n, N]` for object models, one goal `(verb, args)` and one list
    /// of excluded first actions per root. Returns one dict per root.
    #[pyo3(signature = (observations, masks, goals, excludes, settings, from_latents = false))]
    #[allow(clippy::too_many_arguments)]
    fn plan_batch<'py>(
        &self,
        py: Python<'py>,
        observations: PyReadonlyArray2<'py, f32>,
        masks: Option<PyReadonlyArray2<'py, bool>>,
        goals: &Bound<'py, PyAny>,
        excludes: &Bound<'py, PyAny>,
        settings: &Bound<'py, PyDict>,
        from_latents: bool,
    ) -> PyResult<Bound<'py, PyList>> {
        let n = observations.as_array().shape()[0];
        let num_actions = self.model.schema().num_actions();
        let (config, goals, excludes) = (|| {
            Ok::<_, Error>((
                settings_from(settings)?,
                goals_from(goals)?,
                excludes_from(excludes, num_actions)?,
            ))
        })()
        .map_err(|e| to_py(py, e))?;
        let obs = observations.as_array().as_standard_layout().into_owned();
        let mask = masks.map(|m| m.as_array().as_standard_layout().into_owned());
        let (plans, encode_seconds) = py
            .detach(|| {
                guarded(|| {
                    if n == 0 {
                        return Err(Error::Input(
                            "no observations to plan from: give at least one".into(),
                        ));
                    }
                    check_rows("goals", goals.len(), n)?;
                    check_rows("excludes", excludes.len(), n)?;
                    config.validate()?;
                    let goal_masks = self.goal_masks(&goals)?;
                    let masks = mask
                        .as_ref()
                        .map_or(&[][..], |m| m.as_slice().unwrap_or(&[]));
                    let ml = self.model.mask_len();
                    if masks.len() != n * ml {
                        return Err(Error::Input(if ml == 0 {
                            "this bundle takes no object mask".to_string()
                        } else {
                            format!(
                                "object masks have {} values, expected {n} x {ml} (one mask of \
                                 {ml} per root)",
                                masks.len()
                            )
                        }));
                    }
                    let data = obs.as_slice().unwrap_or(&[]);
                    let t = std::time::Instant::now();
                    let latents = if from_latents {
                        if data.len() != n * self.model.latent_len() {
                            return Err(Error::Input(format!(
                                "latents have {} values per root, the model expects {}",
                                data.len() / n.max(1),
                                self.model.latent_len()
                            )));
                        }
                        self.model.check_latents(data)?;
                        data.to_vec()
                    } else {
                        self.model.encode(data, masks, n)?
                    };
                    let encode_seconds = if from_latents {
                        0.0
                    } else {
                        t.elapsed().as_secs_f64()
                    };
                    let plans = self.search(&latents, masks, &goal_masks, &excludes, &config)?;
                    Ok((plans, encode_seconds))
                })
            })
            .map_err(|e| to_py(py, e))?;
        let out = PyList::empty(py);
        for p in &plans {
            out.append(plan_dict(py, p, encode_seconds / n.max(1) as f64)?)?;
        }
        Ok(out)
    }
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(init_runtime, m)?)?;
    m.add_function(wrap_pyfunction!(_panic_for_tests, m)?)?;
    m.add_function(wrap_pyfunction!(read_manifest, m)?)?;
    m.add_function(wrap_pyfunction!(max_threads, m)?)?;
    m.add_class::<Planner>()?;
    m.add("BUNDLE_FORMAT", parl_core::manifest::BUNDLE_FORMAT)?;
    m.add(
        "BUNDLE_FORMATS",
        parl_core::manifest::BUNDLE_FORMATS.to_vec(),
    )?;
    m.add("DEFAULT_MEMORY_BUDGET_MB", DEFAULT_MEMORY_BUDGET_MB)?;
    Ok(())
}
