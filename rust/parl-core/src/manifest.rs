//! The bundle manifest: the one loader that reads and validates `manifest.json`.
//!
//! [`read_manifest`] checks, before any graph is opened, that
//! - the manifest itself and every graph file it names resolve inside the bundle directory: no
//!   absolute paths, no `..`, no symbolic link leading out of the directory;
//! - the manifest is at most [`MAX_MANIFEST_BYTES`] and each graph at most [`MAX_GRAPH_BYTES`];
//! - every field has the type the format gives it; an error names the field
//!   (`graphs.encoder.file`, `observation_shape`, ...) and what it must be;
//! - the action schema parses and enumerates at most [`MAX_ACTIONS`] actions, and the shapes hold
//!   at most [`MAX_SHAPE_VALUES`] values each.
//!
//! Formats `parl-bundle/1` and `parl-bundle/2` are read; format 2 adds the optional
//! `graphs.feasibility_all` graph (the feasibility of every action at once). The optional
//! `input_range` (`{"observation": [lo, hi], "latent": [lo, hi]}`) bounds the inputs a caller may
//! give ([`InputRange`]); without it inputs must still be finite and at most
//! [`INPUT_ABS_CAP`] in magnitude.

use std::fs::File;
use std::io::Read;
use std::path::{Component, Path, PathBuf};

use serde_json::{Map, Value};

use crate::error::{Error, Result};
use crate::schema::ActionSchema;

/// The bundle format the export writes (2: with the all-actions feasibility graph).
pub const BUNDLE_FORMAT: &str = "parl-bundle/2";
/// Every bundle format this crate reads.
pub const BUNDLE_FORMATS: [&str; 2] = ["parl-bundle/1", "parl-bundle/2"];
/// The manifest's file name inside a bundle directory.
pub const MANIFEST_FILE: &str = "manifest.json";
/// Largest manifest read (1 MiB; the shipped ones are under 10 kB).
pub const MAX_MANIFEST_BYTES: u64 = 1 << 20;
/// Largest graph file opened (1 GiB; ONNX's protobuf limit is 2 GiB).
pub const MAX_GRAPH_BYTES: u64 = 1 << 30;
/// Most values in one observation or one latent (`observation_shape`, `latent_shape`).
pub const MAX_SHAPE_VALUES: usize = 1 << 24;
/// Most dimensions of a shape.
pub const MAX_SHAPE_DIMS: usize = 8;
/// Most actions an action schema may enumerate.
pub const MAX_ACTIONS: usize = 1 << 20;
/// Most tokens per action (`max_tokens`).
pub const MAX_TOKENS: usize = 64;
/// Most objects per observation (`num_objects`).
pub const MAX_OBJECTS: usize = 1 << 16;
/// Largest magnitude of an observation or latent value when the bundle declares no
/// `input_range` for it.
pub const INPUT_ABS_CAP: f32 = 1e6;

/// One graph: its file (relative to the bundle directory) and input/output names.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphIo {
    /// The file name as the manifest gives it.
    pub file: String,
    /// The resolved file, inside the bundle directory (symbolic links followed).
    pub path: PathBuf,
    /// Input names, in the contract's order.
    pub inputs: Vec<String>,
    /// Output names.
    pub outputs: Vec<String>,
}

/// The graphs a bundle names.
#[derive(Debug, Clone, PartialEq)]
pub struct Graphs {
    /// `observation (, object_mask) -> latent`.
    pub encoder: GraphIo,
    /// `latent (, object_mask), action -> feasibility`.
    pub feasibility: GraphIo,
    /// `latent (, object_mask), action -> next_latent`.
    pub transition: GraphIo,
    /// Format 2, optional: `latent (, object_mask) -> feasibility` of every action at once.
    pub feasibility_all: Option<GraphIo>,
}

/// The value ranges a bundle accepts as inputs (`input_range`), each `[lo, hi]` inclusive.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct InputRange {
    /// Range of every observation value.
    pub observation: Option<(f32, f32)>,
    /// Range of every latent value given directly (planning from latents).
    pub latent: Option<(f32, f32)>,
}

/// A validated `manifest.json`: the fields the planner needs, and the whole text.
#[derive(Debug, Clone)]
pub struct Manifest {
    /// Format version, one of [`BUNDLE_FORMATS`].
    pub format: String,
    /// The domain the model was trained on (`babyai`, `kitchen`, ...).
    pub domain: String,
    /// The action schema (JSON), checked to parse.
    pub schema: Value,
    /// Shape of one observation.
    pub observation_shape: Vec<usize>,
    /// Shape of one latent state.
    pub latent_shape: Vec<usize>,
    /// Objects per observation for object-centric models (the object-mask length), else none.
    pub num_objects: Option<usize>,
    /// The graphs and their resolved files.
    pub graphs: Graphs,
    /// The declared input ranges (empty when the manifest has none).
    pub input_range: InputRange,
    /// The manifest's JSON text as read.
    pub text: String,
}

fn bundle_error(path: &Path, msg: impl std::fmt::Display) -> Error {
    Error::Bundle(format!("{}: {msg}", path.display()))
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// Field access on the manifest with errors that name the field.
struct Reader<'a> {
    path: &'a Path,
}

impl Reader<'_> {
    fn wrong(&self, field: &str, want: &str, got: &Value) -> Error {
        bundle_error(
            self.path,
            format!("field '{field}' must be {want}, got {}", kind(got)),
        )
    }

    fn required<'v>(&self, obj: &'v Map<String, Value>, field: &str) -> Result<&'v Value> {
        obj.get(field).ok_or_else(|| {
            bundle_error(
                self.path,
                format!("has no '{field}' field; is it a parl bundle manifest?"),
            )
        })
    }

    fn string<'v>(&self, v: &'v Value, field: &str) -> Result<&'v str> {
        v.as_str().ok_or_else(|| self.wrong(field, "a string", v))
    }

    fn object<'v>(&self, v: &'v Value, field: &str) -> Result<&'v Map<String, Value>> {
        v.as_object()
            .ok_or_else(|| self.wrong(field, "a JSON object", v))
    }

    fn count(&self, v: &Value, field: &str, max: usize) -> Result<usize> {
        let want = format!("an integer in 1..={max}");
        match v.as_u64() {
            Some(n) if n >= 1 && n <= max as u64 => Ok(n as usize),
            Some(_) => Err(bundle_error(
                self.path,
                format!("field '{field}' must be {want}, got {v}"),
            )),
            None if v.is_number() => Err(bundle_error(
                self.path,
                format!("field '{field}' must be {want}, got {v}"),
            )),
            None => Err(self.wrong(field, &want, v)),
        }
    }

    fn strings(&self, v: &Value, field: &str) -> Result<Vec<String>> {
        let items = v
            .as_array()
            .ok_or_else(|| self.wrong(field, "an array of strings", v))?;
        items
            .iter()
            .enumerate()
            .map(|(i, s)| {
                s.as_str()
                    .map(str::to_string)
                    .ok_or_else(|| self.wrong(&format!("{field}[{i}]"), "a string", s))
            })
            .collect()
    }

    fn shape(&self, v: &Value, field: &str) -> Result<Vec<usize>> {
        let items = v
            .as_array()
            .ok_or_else(|| self.wrong(field, "an array of positive integers", v))?;
        if items.is_empty() || items.len() > MAX_SHAPE_DIMS {
            return Err(bundle_error(
                self.path,
                format!(
                    "field '{field}' must have 1 to {MAX_SHAPE_DIMS} dimensions, got {}",
                    items.len()
                ),
            ));
        }
        let dims = items
            .iter()
            .enumerate()
            .map(|(i, d)| self.count(d, &format!("{field}[{i}]"), MAX_SHAPE_VALUES))
            .collect::<Result<Vec<usize>>>()?;
        let values = dims
            .iter()
            .try_fold(1usize, |acc, &d| acc.checked_mul(d))
            .filter(|&n| n <= MAX_SHAPE_VALUES);
        if values.is_none() {
            return Err(bundle_error(
                self.path,
                format!("field '{field}' {dims:?} holds more than {MAX_SHAPE_VALUES} values"),
            ));
        }
        Ok(dims)
    }

    fn range(&self, v: &Value, field: &str) -> Result<(f32, f32)> {
        let want = "an array [lo, hi] of two finite numbers with lo <= hi";
        let pair = v.as_array().ok_or_else(|| self.wrong(field, want, v))?;
        let nums: Vec<f64> = pair.iter().filter_map(Value::as_f64).collect();
        match nums[..] {
            [lo, hi]
                if pair.len() == 2
                    && lo <= hi
                    && (lo as f32).is_finite()
                    && (hi as f32).is_finite() =>
            {
                Ok((lo as f32, hi as f32))
            }
            _ => Err(bundle_error(
                self.path,
                format!("field '{field}' must be {want}, got {v}"),
            )),
        }
    }
}

/// `dir/file` resolved, after checking that it stays inside `dir` (canonical `root`): a relative
/// path without `..`, whose symbolic links (if any) resolve inside the directory, naming a regular
/// file of at most `cap` bytes. `field` names the manifest field that gives the path.
const OUTSIDE: &str = "a symbolic link that does not resolve to a file inside the bundle directory";

fn contained(root: &Path, dir: &Path, file: &str, field: &str, cap: u64) -> Result<PathBuf> {
    let manifest = dir.join(MANIFEST_FILE);
    let refuse = |why: &str| {
        let what = if field.is_empty() {
            format!("{MANIFEST_FILE} is")
        } else {
            format!("field '{field}' names {file:?},")
        };
        bundle_error(&manifest, format!("{what} {why}"))
    };
    let rel = Path::new(file);
    if file.is_empty() {
        return Err(refuse("an empty path"));
    }
    if rel.is_absolute() || rel.has_root() {
        return Err(refuse(
            "an absolute path; graph files must be named relative to the bundle directory",
        ));
    }
    if rel
        .components()
        .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
    {
        return Err(refuse(
            "a path with '..'; graph files must lie inside the bundle directory",
        ));
    }
    let joined = dir.join(rel);
    let resolved = match joined.canonicalize() {
        Ok(p) => p,
        Err(_) if joined.symlink_metadata().is_ok() => {
            // Said the same way as a link that leads out: no hint whether its target exists.
            return Err(refuse(OUTSIDE));
        }
        Err(_) => {
            return Err(Error::Bundle(format!(
                "the bundle has no {} (named in its manifest, field '{field}')",
                joined.display()
            )));
        }
    };
    if !resolved.starts_with(root) {
        return Err(refuse(OUTSIDE));
    }
    let meta = resolved
        .metadata()
        .map_err(|e| refuse(&format!("a file that cannot be read: {e}")))?;
    if !meta.is_file() {
        return Err(refuse("not a regular file"));
    }
    if meta.len() > cap {
        return Err(refuse(&format!(
            "a file of {} bytes, over the cap of {cap} bytes",
            meta.len()
        )));
    }
    Ok(resolved)
}

/// The names each graph must take and give (the contract of DESIGN.md), for a bundle with or
/// without object masks.
pub fn graph_contract(graph: &str, objects: bool) -> (Vec<&'static str>, Vec<&'static str>) {
    let mask: &[&'static str] = if objects { &["object_mask"] } else { &[] };
    let join = |a: &[&'static str], b: &[&'static str], c: &[&'static str]| {
        a.iter().chain(b).chain(c).copied().collect::<Vec<_>>()
    };
    match graph {
        "encoder" => (join(&["observation"], mask, &[]), vec!["latent"]),
        "feasibility" => (join(&["latent"], mask, &["action"]), vec!["feasibility"]),
        "transition" => (join(&["latent"], mask, &["action"]), vec!["next_latent"]),
        "feasibility_all" => (join(&["latent"], mask, &[]), vec!["feasibility"]),
        _ => (vec![], vec![]),
    }
}

/// How many actions a schema's JSON enumerates (saturating), read leniently: entries of the wrong
/// type count as one value (the schema parser reports them).
fn enumerated_actions(schema: &Value) -> usize {
    let verbs = schema.get("verbs").and_then(Value::as_array);
    verbs.map_or(0, |verbs| {
        verbs.iter().fold(0usize, |total, verb| {
            let slots = verb.get("slots").and_then(Value::as_array);
            let per_verb = slots.map_or(1usize, |slots| {
                slots
                    .iter()
                    .filter_map(Value::as_array)
                    .flatten()
                    .map(|entry| {
                        entry
                            .get("values")
                            .and_then(Value::as_array)
                            .map_or(1, |v| v.len().max(1))
                    })
                    .fold(1usize, usize::saturating_mul)
            });
            total.saturating_add(per_verb)
        })
    })
}

fn read_capped(path: &Path, cap: u64) -> std::io::Result<Vec<u8>> {
    let mut bytes = Vec::new();
    File::open(path)?.take(cap + 1).read_to_end(&mut bytes)?;
    Ok(bytes)
}

/// Read and validate the manifest of the bundle in `dir` (see the module docs): containment,
/// size caps, field types, the schema, the graphs' names and the input ranges. No graph is
/// opened.
pub fn read_manifest(dir: &Path) -> Result<Manifest> {
    if !dir.is_dir() {
        return Err(Error::Bundle(format!(
            "no bundle directory at {}",
            dir.display()
        )));
    }
    let root = dir.canonicalize().map_err(|e| {
        Error::Bundle(format!(
            "cannot resolve the bundle directory {}: {e}",
            dir.display()
        ))
    })?;
    let path = dir.join(MANIFEST_FILE);
    if path.symlink_metadata().is_err() {
        return Err(Error::Bundle(format!(
            "the bundle {} has no {MANIFEST_FILE}",
            dir.display()
        )));
    }
    let resolved = contained(&root, dir, MANIFEST_FILE, "", MAX_MANIFEST_BYTES)?;
    let bytes = read_capped(&resolved, MAX_MANIFEST_BYTES)
        .map_err(|e| bundle_error(&path, format!("cannot be read: {e}")))?;
    if bytes.len() as u64 > MAX_MANIFEST_BYTES {
        return Err(bundle_error(
            &path,
            format!("is over the cap of {MAX_MANIFEST_BYTES} bytes"),
        ));
    }
    let text = String::from_utf8(bytes)
        .map_err(|e| bundle_error(&path, format!("is not valid UTF-8: {e}")))?;
    let value: Value = serde_json::from_str(&text)
        .map_err(|e| bundle_error(&path, format!("is not valid JSON: {e}")))?;
    let r = Reader { path: &path };
    let top = value.as_object().ok_or_else(|| {
        bundle_error(
            &path,
            format!("must hold a JSON object, got {}", kind(&value)),
        )
    })?;

    let format = r.string(r.required(top, "format")?, "format")?.to_string();
    if !BUNDLE_FORMATS.contains(&format.as_str()) {
        return Err(Error::Bundle(format!(
            "bundle format {format:?}; this version of parl reads {}",
            BUNDLE_FORMATS
                .iter()
                .map(|f| format!("{f:?}"))
                .collect::<Vec<_>>()
                .join(" or ")
        )));
    }
    let domain = r.string(r.required(top, "domain")?, "domain")?.to_string();

    let schema = r.required(top, "schema")?;
    r.object(schema, "schema")?;
    let declared_tokens = schema.get("max_tokens").and_then(Value::as_u64);
    if declared_tokens.is_some_and(|k| k > MAX_TOKENS as u64) {
        return Err(bundle_error(
            &path,
            format!("field 'schema.max_tokens' must be at most {MAX_TOKENS}"),
        ));
    }
    let actions = enumerated_actions(schema);
    if actions > MAX_ACTIONS {
        return Err(bundle_error(
            &path,
            format!("field 'schema' enumerates more than {MAX_ACTIONS} actions"),
        ));
    }
    let parsed = ActionSchema::from_value(schema)
        .map_err(|e| bundle_error(&path, format!("field 'schema': {e}")))?;
    if let Some(k) = top.get("max_tokens") {
        let k = r.count(k, "max_tokens", MAX_TOKENS)?;
        if k != parsed.max_tokens() {
            return Err(bundle_error(
                &path,
                format!(
                    "field 'max_tokens' is {k} but the schema has {}",
                    parsed.max_tokens()
                ),
            ));
        }
    }

    let observation_shape = r.shape(r.required(top, "observation_shape")?, "observation_shape")?;
    let latent_shape = r.shape(r.required(top, "latent_shape")?, "latent_shape")?;
    let num_objects = match top.get("num_objects") {
        None | Some(Value::Null) => None,
        Some(v) => Some(r.count(v, "num_objects", MAX_OBJECTS)?),
    };

    let graphs = r.object(r.required(top, "graphs")?, "graphs")?;
    let mut names = vec!["encoder", "feasibility", "transition"];
    if format != BUNDLE_FORMATS[0] {
        names.push("feasibility_all");
    }
    if let Some(extra) = graphs.keys().find(|k| !names.contains(&k.as_str())) {
        let why = if extra == "feasibility_all" {
            format!("(added in format {:?})", BUNDLE_FORMATS[1])
        } else {
            format!("(graphs: {})", names.join(", "))
        };
        return Err(bundle_error(
            &path,
            format!("field 'graphs.{extra}' is not a graph of format {format:?} {why}"),
        ));
    }
    let graph = |name: &str| -> Result<Option<GraphIo>> {
        let Some(entry) = graphs.get(name) else {
            return Ok(None);
        };
        let field = format!("graphs.{name}");
        let entry = r.object(entry, &field)?;
        let get = |key: &str| {
            entry
                .get(key)
                .ok_or_else(|| bundle_error(&path, format!("field '{field}' has no '{key}'")))
        };
        let file = r
            .string(get("file")?, &format!("{field}.file"))?
            .to_string();
        let inputs = r.strings(get("inputs")?, &format!("{field}.inputs"))?;
        let outputs = r.strings(get("outputs")?, &format!("{field}.outputs"))?;
        let (want_in, want_out) = graph_contract(name, num_objects.is_some());
        for (key, got, want) in [
            ("inputs", &inputs, want_in),
            ("outputs", &outputs, want_out),
        ] {
            if *got != want {
                return Err(bundle_error(
                    &path,
                    format!(
                        "field '{field}.{key}': the manifest lists {name} {key} {got:?}; a bundle \
                         of this kind has {want:?}"
                    ),
                ));
            }
        }
        let resolved = contained(&root, dir, &file, &format!("{field}.file"), MAX_GRAPH_BYTES)?;
        Ok(Some(GraphIo {
            file,
            path: resolved,
            inputs,
            outputs,
        }))
    };
    let need = |name: &str| -> Result<GraphIo> {
        graph(name)?.ok_or_else(|| {
            bundle_error(
                &path,
                format!("names no {name} graph (field 'graphs.{name}')"),
            )
        })
    };
    let graphs = Graphs {
        encoder: need("encoder")?,
        feasibility: need("feasibility")?,
        transition: need("transition")?,
        feasibility_all: graph("feasibility_all")?,
    };

    let mut input_range = InputRange::default();
    match top.get("input_range") {
        None | Some(Value::Null) => {}
        Some(v) => {
            for (key, range) in r.object(v, "input_range")? {
                let field = format!("input_range.{key}");
                match key.as_str() {
                    "observation" => input_range.observation = Some(r.range(range, &field)?),
                    "latent" => input_range.latent = Some(r.range(range, &field)?),
                    _ => {
                        return Err(bundle_error(
                            &path,
                            format!("field '{field}' is not a known range (observation, latent)"),
                        ));
                    }
                }
            }
        }
    }
    for key in ["training", "data", "parity", "search", "supervision"] {
        if let Some(v) = top.get(key) {
            r.object(v, key)?;
        }
    }
    Ok(Manifest {
        format,
        domain,
        schema: schema.clone(),
        observation_shape,
        latent_shape,
        num_objects,
        graphs,
        input_range,
        text,
    })
}

/// Check that every value of `values` (items of `shape`, one after another) is finite and inside
/// `range` (or at most [`INPUT_ABS_CAP`] in magnitude without one). `what` names an item
/// (`observation`, `latent`); the error names the first offending entry, its index and value, and
/// the allowed range.
pub fn check_inputs(
    what: &str,
    values: &[f32],
    shape: &[usize],
    range: Option<(f32, f32)>,
) -> Result<()> {
    let (lo, hi) = range.unwrap_or((-INPUT_ABS_CAP, INPUT_ABS_CAP));
    let Some(at) = values
        .iter()
        .position(|v| !(v.is_finite() && *v >= lo && *v <= hi))
    else {
        return Ok(());
    };
    let width: usize = shape.iter().product::<usize>().max(1);
    let (item, mut flat) = (at / width, at % width);
    let mut index = vec![0; shape.len()];
    for (i, d) in shape.iter().enumerate().rev() {
        index[i] = flat % d.max(&1);
        flat /= d.max(&1);
    }
    let allowed = match range {
        Some((lo, hi)) => format!("finite and in [{lo}, {hi}] (the bundle's input_range)"),
        None => format!(
            "finite and at most {INPUT_ABS_CAP:e} in magnitude (the bundle declares no input_range)"
        ),
    };
    Err(Error::Input(format!(
        "{what} {item} has {} at index {index:?}; {what} values must be {allowed}",
        show(values[at])
    )))
}

/// A value as a message shows it: plain, or in exponent form when very large or small.
fn show(v: f32) -> String {
    let a = v.abs();
    if v.is_finite() && a != 0.0 && !(1e-4..1e6).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    static COUNTER: AtomicUsize = AtomicUsize::new(0);

    fn schema() -> Value {
        serde_json::json!({
            "vocabulary": ["<pad>", "pick-up", "red", "blue", "key", "ball"],
            "categories": [
                {"name": "color", "values": ["red", "blue"]},
                {"name": "type", "values": ["key", "ball"]}
            ],
            "verbs": [{"name": "pick-up", "slots": [[
                {"category": "color", "values": ["red", "blue"]},
                {"category": "type", "values": ["key", "ball"]}
            ]]}],
            "max_tokens": 3
        })
    }

    fn manifest() -> Value {
        let io = |file: &str, inputs: &[&str], output: &str| serde_json::json!({"file": file, "inputs": inputs, "outputs": [output]});
        serde_json::json!({
            "format": "parl-bundle/1",
            "domain": "test",
            "schema": schema(),
            "max_tokens": 3,
            "observation_shape": [3, 3, 2],
            "latent_shape": [4],
            "num_objects": null,
            "graphs": {
                "encoder": io("encoder.onnx", &["observation"], "latent"),
                "feasibility": io("feasibility.onnx", &["latent", "action"], "feasibility"),
                "transition": io("transition.onnx", &["latent", "action"], "next_latent"),
            },
            "training": {},
        })
    }

    /// A fresh bundle directory holding `manifest` and three small graph files.
    fn bundle(manifest: &Value) -> PathBuf {
        let n = COUNTER.fetch_add(1, Ordering::SeqCst);
        let dir = std::env::temp_dir().join(format!("parl-manifest-{}-{n}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for f in ["encoder.onnx", "feasibility.onnx", "transition.onnx"] {
            std::fs::write(dir.join(f), b"graph").unwrap();
        }
        std::fs::write(dir.join(MANIFEST_FILE), manifest.to_string()).unwrap();
        dir
    }

    fn bundle_err(manifest: &Value) -> String {
        let dir = bundle(manifest);
        let out = read_manifest(&dir);
        std::fs::remove_dir_all(&dir).ok();
        match out {
            Err(Error::Bundle(m)) => m,
            other => panic!("expected a bundle error, got {other:?}"),
        }
    }

    fn with(path: &[&str], value: Value) -> Value {
        let mut m = manifest();
        let mut at = &mut m;
        for key in &path[..path.len() - 1] {
            at = &mut at[*key];
        }
        at[path[path.len() - 1]] = value;
        m
    }

    #[test]
    fn a_valid_manifest_loads_in_both_formats() {
        let dir = bundle(&manifest());
        let m = read_manifest(&dir).unwrap();
        assert_eq!(m.format, "parl-bundle/1");
        assert_eq!(m.observation_shape, vec![3, 3, 2]);
        assert_eq!(
            m.graphs.encoder.path,
            dir.canonicalize().unwrap().join("encoder.onnx")
        );
        assert!(m.graphs.feasibility_all.is_none());
        assert_eq!(m.input_range, InputRange::default());

        let mut v2 = with(&["format"], "parl-bundle/2".into());
        v2["graphs"]["feasibility_all"] = serde_json::json!(
            {"file": "all.onnx", "inputs": ["latent"], "outputs": ["feasibility"]}
        );
        v2["input_range"] = serde_json::json!({"observation": [0, 15], "latent": [-8.5, 8.5]});
        std::fs::write(dir.join("all.onnx"), b"graph").unwrap();
        std::fs::write(dir.join(MANIFEST_FILE), v2.to_string()).unwrap();
        let m = read_manifest(&dir).unwrap();
        assert_eq!(m.graphs.feasibility_all.unwrap().file, "all.onnx");
        assert_eq!(m.input_range.observation, Some((0.0, 15.0)));
        assert_eq!(m.input_range.latent, Some((-8.5, 8.5)));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn graph_paths_must_stay_inside_the_bundle() {
        for (file, why) in [
            ("/etc/passwd", "absolute path"),
            ("../../etc/passwd", "'..'"),
            ("sub/../encoder.onnx", "'..'"),
            ("", "empty path"),
        ] {
            let msg = bundle_err(&with(&["graphs", "encoder", "file"], file.into()));
            assert!(
                msg.contains("graphs.encoder.file") && msg.contains(why),
                "{msg}"
            );
        }
        // A symbolic link leading out is refused; one staying inside is followed.
        let dir = bundle(&manifest());
        let outside = dir.with_extension("outside.onnx");
        std::fs::write(&outside, b"graph").unwrap();
        std::fs::remove_file(dir.join("transition.onnx")).unwrap();
        std::os::unix::fs::symlink(&outside, dir.join("transition.onnx")).unwrap();
        let msg = read_manifest(&dir).unwrap_err().to_string();
        assert!(
            msg.contains("graphs.transition.file") && msg.contains("symbolic link"),
            "{msg}"
        );
        std::fs::remove_file(dir.join("transition.onnx")).unwrap();
        std::os::unix::fs::symlink("encoder.onnx", dir.join("transition.onnx")).unwrap();
        assert!(read_manifest(&dir).is_ok());
        // So is a manifest that is itself a link out of the directory.
        let text = std::fs::read_to_string(dir.join(MANIFEST_FILE)).unwrap();
        std::fs::write(&outside, text).unwrap();
        std::fs::remove_file(dir.join(MANIFEST_FILE)).unwrap();
        std::os::unix::fs::symlink(&outside, dir.join(MANIFEST_FILE)).unwrap();
        let msg = read_manifest(&dir).unwrap_err().to_string();
        assert!(msg.contains("symbolic link"), "{msg}");
        std::fs::remove_dir_all(&dir).ok();
        std::fs::remove_file(&outside).ok();
    }

    #[test]
    fn the_optional_graph_is_contained_too_and_only_in_format_2() {
        let mut v2 = with(&["format"], "parl-bundle/2".into());
        v2["graphs"]["feasibility_all"] = serde_json::json!(
            {"file": "../all.onnx", "inputs": ["latent"], "outputs": ["feasibility"]}
        );
        let msg = bundle_err(&v2);
        assert!(
            msg.contains("graphs.feasibility_all.file") && msg.contains("'..'"),
            "{msg}"
        );
        let mut v1 = manifest();
        v1["graphs"]["feasibility_all"] = v2["graphs"]["feasibility_all"].clone();
        let msg = bundle_err(&v1);
        assert!(
            msg.contains("graphs.feasibility_all") && msg.contains("parl-bundle/2"),
            "{msg}"
        );
        v2["graphs"]["feasibility_all"]["inputs"] = serde_json::json!(["latent", "action"]);
        let msg = bundle_err(&v2);
        assert!(msg.contains("graphs.feasibility_all.inputs"), "{msg}");
    }

    #[test]
    fn oversized_manifests_and_graphs_are_refused() {
        let mut big = manifest();
        big["training"] = serde_json::json!({"pad": "x".repeat(MAX_MANIFEST_BYTES as usize)});
        let msg = bundle_err(&big);
        assert!(msg.contains("cap"), "{msg}");
        // A graph over the cap (a sparse file: nothing is written or read).
        let dir = bundle(&manifest());
        let f = File::options()
            .write(true)
            .open(dir.join("transition.onnx"))
            .unwrap();
        f.set_len(MAX_GRAPH_BYTES + 1).unwrap();
        let msg = read_manifest(&dir).unwrap_err().to_string();
        assert!(
            msg.contains("graphs.transition.file") && msg.contains("over the cap"),
            "{msg}"
        );
        std::fs::remove_dir_all(&dir).ok();
        let msg = bundle_err(&with(
            &["latent_shape"],
            serde_json::json!([4096, 4096, 4096]),
        ));
        assert!(msg.contains("latent_shape"), "{msg}");
        let msg = bundle_err(&with(
            &["schema", "max_tokens"],
            serde_json::json!(1_000_000_000),
        ));
        assert!(msg.contains("schema.max_tokens"), "{msg}");
        // 40 verbs x 40^4 argument combinations: refused before enumerating.
        let mut schema = schema();
        let values: Vec<String> = (0..40).map(|i| format!("w{i}")).collect();
        let mut vocabulary: Vec<String> = vec!["<pad>".into(), "v".into()];
        vocabulary.extend(values.iter().cloned());
        schema["vocabulary"] = serde_json::json!(vocabulary);
        schema["categories"] = serde_json::json!([{"name": "c", "values": values}]);
        let entry = serde_json::json!({"category": "c", "values": values});
        schema["verbs"] =
            serde_json::json!([{"name": "v", "slots": [[entry, entry, entry, entry]]}]);
        schema["max_tokens"] = serde_json::json!(5);
        let mut m = with(&["schema"], schema);
        m["max_tokens"] = serde_json::json!(5);
        let msg = bundle_err(&m);
        assert!(msg.contains("enumerates more than"), "{msg}");
    }

    #[test]
    fn wrong_json_types_name_the_field() {
        for (path, value, field) in [
            (
                &["format"][..],
                serde_json::json!(1),
                "'format' must be a string",
            ),
            (
                &["domain"][..],
                serde_json::json!(["babyai"]),
                "'domain' must be a string",
            ),
            (
                &["schema"][..],
                serde_json::json!("schema"),
                "'schema' must be a JSON object",
            ),
            (
                &["schema", "verbs"][..],
                serde_json::json!(3),
                "field 'schema'",
            ),
            (
                &["observation_shape"][..],
                serde_json::json!("13x13"),
                "'observation_shape'",
            ),
            (
                &["observation_shape"][..],
                serde_json::json!([13, -1]),
                "'observation_shape[1]'",
            ),
            (
                &["latent_shape"][..],
                serde_json::json!([1.5]),
                "'latent_shape[0]'",
            ),
            (
                &["num_objects"][..],
                serde_json::json!("6"),
                "'num_objects'",
            ),
            (
                &["graphs"][..],
                serde_json::json!([]),
                "'graphs' must be a JSON object",
            ),
            (
                &["graphs", "encoder"][..],
                serde_json::json!("e.onnx"),
                "'graphs.encoder'",
            ),
            (
                &["graphs", "encoder", "file"][..],
                serde_json::json!(7),
                "'graphs.encoder.file'",
            ),
            (
                &["graphs", "encoder", "inputs"][..],
                serde_json::json!([1]),
                "'graphs.encoder.inputs[0]'",
            ),
            (
                &["max_tokens"][..],
                serde_json::json!(9),
                "'max_tokens' is 9",
            ),
            (
                &["training"][..],
                serde_json::json!(3),
                "'training' must be a JSON object",
            ),
            (
                &["input_range"][..],
                serde_json::json!([0, 1]),
                "'input_range'",
            ),
            (
                &["input_range"][..],
                serde_json::json!({"observation": [2, 1]}),
                "'input_range.observation'",
            ),
            (
                &["input_range"][..],
                serde_json::json!({"latent": ["a", 1]}),
                "'input_range.latent'",
            ),
            (
                &["input_range"][..],
                serde_json::json!({"action": [0, 1]}),
                "'input_range.action'",
            ),
        ] {
            let msg = bundle_err(&with(path, value));
            assert!(msg.contains(field), "{path:?}: {msg}");
        }
        let mut m = manifest();
        m.as_object_mut().unwrap().remove("graphs");
        assert!(bundle_err(&m).contains("no 'graphs' field"));
        let msg = bundle_err(&with(&["format"], "parl-bundle/0".into()));
        assert!(msg.contains("parl-bundle/1"), "{msg}");
        // Deep nesting is a parse error, not a stack overflow.
        let deep = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
        let dir = bundle(&manifest());
        std::fs::write(dir.join(MANIFEST_FILE), deep).unwrap();
        let msg = read_manifest(&dir).unwrap_err().to_string();
        assert!(msg.contains("not valid JSON"), "{msg}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn inputs_outside_the_range_name_the_first_offending_entry() {
        let shape = [2, 3];
        assert!(check_inputs("observation", &[0.0; 12], &shape, Some((0.0, 15.0))).is_ok());
        let mut v = vec![1.0f32; 12];
        v[10] = -1.0;
        let msg = check_inputs("observation", &v, &shape, Some((0.0, 15.0)))
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("observation 1 has -1 at index [1, 1]") && msg.contains("[0, 15]"),
            "{msg}"
        );
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 1e30] {
            v[10] = bad;
            let err = check_inputs("latent", &v, &shape, None).unwrap_err();
            assert!(matches!(err, Error::Input(_)));
            assert!(err.to_string().contains("no input_range"), "{err}");
        }
        v[10] = 1e5;
        assert!(check_inputs("latent", &v, &shape, None).is_ok());
    }
}
