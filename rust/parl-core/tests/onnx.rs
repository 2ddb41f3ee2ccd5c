//! The ONNX model on the fixture bundles (`python tests/fixtures/make_bundles.py target/fixtures`),
//! with ONNX Runtime from `PARL_ORT_DYLIB`. Skipped with a message when either is missing, unless
//! `PARL_REQUIRE_ONNX=1` (as CI sets), which turns the skip into a failure.

use std::path::PathBuf;

use parl_core::onnx::{OnnxModel, SessionOptions, init_runtime};
use parl_core::{Error, Model, PairBatch, Query, SearchConfig, plan, plan_batch};

fn setup() -> Option<PathBuf> {
    let required = std::env::var("PARL_REQUIRE_ONNX").is_ok_and(|v| v == "1");
    let lib = std::env::var_os("PARL_ORT_DYLIB");
    let root = PathBuf::from(
        std::env::var_os("PARL_FIXTURES").unwrap_or_else(|| "../../target/fixtures".into()),
    );
    match lib {
        Some(lib) if root.join("grid/manifest.json").is_file() => {
            init_runtime(&PathBuf::from(lib)).expect("ONNX Runtime loads");
            Some(root)
        }
        _ => {
            assert!(
                !required,
                "PARL_REQUIRE_ONNX=1 but PARL_ORT_DYLIB or the fixtures are missing"
            );
            eprintln!("skipping: set PARL_ORT_DYLIB and build the fixture bundles");
            None
        }
    }
}

#[test]
fn fixture_bundles_load_encode_and_plan() {
    let Some(root) = setup() else { return };
    for dir in ["grid", "object"] {
        let model = OnnxModel::load(&root.join(dir), &SessionOptions::default()).unwrap();
        let n = model.observation_len();
        let obs: Vec<f32> = (0..2 * n).map(|i| ((i * 31) % 7) as f32 * 0.3).collect();
        let masks = vec![true; 2 * model.mask_len()];
        let latents = model.encode(&obs, &masks, 2).unwrap();
        assert_eq!(latents.len(), 2 * model.latent_len());
        let schema = model.schema().clone();
        let mut goal = vec![false; schema.num_actions()];
        goal[3] = true;
        let (ll, ml) = (model.latent_len(), model.mask_len());
        let queries: Vec<Query> = (0..2)
            .map(|i| Query {
                latent: &latents[i * ll..(i + 1) * ll],
                mask: &masks[i * ml..(i + 1) * ml],
                goal: &goal,
                exclude: &[],
            })
            .collect();
        let cfg = SearchConfig {
            beam_width: 4,
            horizon: 3,
            ..SearchConfig::default()
        };
        let together = plan_batch(&model, schema.token_table(), &cfg, &queries).unwrap();
        for (q, t) in queries.iter().zip(&together) {
            let alone = plan(&model, schema.token_table(), &cfg, *q).unwrap();
            assert_eq!(alone.actions, t.actions);
            assert!(alone.found() && alone.stats.model_seconds > 0.0);
        }
        // A wrong observation size is an input error, not a crash.
        assert!(matches!(
            model.encode(&obs[1..], &masks, 2),
            Err(Error::Input(_))
        ));
    }
}

#[test]
fn a_manifest_that_disagrees_with_its_graphs_is_rejected() {
    let Some(root) = setup() else { return };
    let dir = std::env::temp_dir().join(format!("parl-onnx-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for f in [
        "encoder.onnx",
        "feasibility.onnx",
        "transition.onnx",
        "feasibility_all.onnx",
    ] {
        std::fs::copy(root.join("grid").join(f), dir.join(f)).unwrap();
    }
    let text = std::fs::read_to_string(root.join("grid/manifest.json")).unwrap();
    let mut manifest: serde_json::Value = serde_json::from_str(&text).unwrap();
    manifest["latent_shape"] = serde_json::json!([16, 5, 5]);
    std::fs::write(dir.join("manifest.json"), manifest.to_string()).unwrap();
    match OnnxModel::load(&dir, &SessionOptions::default()) {
        Err(Error::Bundle(msg)) => assert!(msg.contains("latent"), "{msg}"),
        other => panic!("expected a bundle error, got {:?}", other.err()),
    }
    std::fs::write(dir.join("feasibility.onnx"), b"garbage").unwrap();
    manifest["latent_shape"] = serde_json::json!([16, 7, 7]);
    std::fs::write(dir.join("manifest.json"), manifest.to_string()).unwrap();
    match OnnxModel::load(&dir, &SessionOptions::default()) {
        Err(Error::Bundle(msg)) => assert!(msg.contains("feasibility.onnx"), "{msg}"),
        other => panic!("expected a bundle error, got {:?}", other.err()),
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// A model's per-pair graphs only (its all-actions graph hidden).
struct PairsOnly<'a>(&'a OnnxModel);

impl Model for PairsOnly<'_> {
    fn latent_len(&self) -> usize {
        self.0.latent_len()
    }
    fn mask_len(&self) -> usize {
        self.0.mask_len()
    }
    fn feasibility(&self, b: &PairBatch<'_>) -> parl_core::Result<Vec<f32>> {
        self.0.feasibility(b)
    }
    fn transition(&self, b: &PairBatch<'_>) -> parl_core::Result<Vec<f32>> {
        self.0.transition(b)
    }
}

#[test]
fn the_all_actions_graph_gives_the_per_pair_plans() {
    let Some(root) = setup() else { return };
    for dir in ["grid", "object"] {
        let model = OnnxModel::load(&root.join(dir), &SessionOptions::default()).unwrap();
        assert!(model.scores_all_actions(), "{dir}: a format-2 fixture");
        let n = 6;
        let len = model.observation_len();
        let obs: Vec<f32> = (0..n * len).map(|i| ((i * 37) % 6) as f32).collect();
        let ml = model.mask_len();
        let masks: Vec<bool> = (0..n * ml)
            .map(|i| i % ml.max(1) < 2 + i / ml.max(1) % 3)
            .collect();
        let latents = model.encode(&obs, &masks, n).unwrap();
        let schema = model.schema().clone();
        let a = schema.num_actions();
        let goals: Vec<Vec<bool>> = (0..n)
            .map(|i| (0..a).map(|j| j == (5 * i + 1) % a).collect())
            .collect();
        let ll = model.latent_len();
        let queries: Vec<Query> = (0..n)
            .map(|i| Query {
                latent: &latents[i * ll..(i + 1) * ll],
                mask: &masks[i * ml..(i + 1) * ml],
                goal: &goals[i],
                exclude: &[],
            })
            .collect();
        let cfg = SearchConfig {
            beam_width: 8,
            horizon: 4,
            accept_threshold: 0.99,
            ..SearchConfig::default()
        };
        let rows = plan_batch(&model, schema.token_table(), &cfg, &queries).unwrap();
        let pairs = plan_batch(&PairsOnly(&model), schema.token_table(), &cfg, &queries).unwrap();
        for (r, p) in rows.iter().zip(&pairs) {
            assert_eq!(r.actions, p.actions, "{dir}");
            for (x, y) in r.scores.iter().zip(&p.scores) {
                assert!((x - y).abs() < 1e-5, "{dir}: {x} vs {y}");
            }
        }
    }
}

#[test]
fn garbage_inputs_and_thread_counts_are_input_errors() {
    use parl_core::onnx::{MAX_THREADS, max_threads};
    let Some(root) = setup() else { return };
    let too_many = SessionOptions { threads: 1_000_000 };
    match OnnxModel::load(&root.join("grid"), &too_many) {
        Err(Error::Input(msg)) => assert!(msg.contains("threads must be at most"), "{msg}"),
        other => panic!("expected an input error, got {:?}", other.err()),
    }
    assert!(max_threads() >= 1 && max_threads() <= MAX_THREADS);
    let model = OnnxModel::load(&root.join("grid"), &SessionOptions::default()).unwrap();
    let n = model.observation_len();
    let range = model.manifest().input_range;
    assert!(
        range.observation.is_some() && range.latent.is_some(),
        "{range:?}"
    );
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 1e30, -1.0] {
        let mut obs = vec![0.0; 2 * n];
        obs[n + 7] = bad;
        match model.encode(&obs, &[], 2) {
            Err(Error::Input(msg)) => {
                assert!(
                    msg.contains("observation 1 has") && msg.contains("[0, 1, 3]"),
                    "{msg}"
                )
            }
            other => panic!("expected an input error for {bad}, got {other:?}"),
        }
    }
    let latents = model.encode(&vec![1.0; n], &[], 1).unwrap();
    assert!(model.check_latents(&latents).is_ok());
    let mut far = latents.clone();
    far[3] = 1e30;
    assert!(
        matches!(model.check_latents(&far), Err(Error::Input(msg)) if msg.contains("latent 0"))
    );
}

#[test]
fn threads_sharing_a_model_plan_at_once_as_one_thread_does() {
    let Some(root) = setup() else { return };
    let model = OnnxModel::load(&root.join("grid"), &SessionOptions::default()).unwrap();
    let schema = model.schema().clone();
    let n = model.observation_len();
    let latents: Vec<Vec<f32>> = (0..8)
        .map(|k| {
            let obs: Vec<f32> = (0..n).map(|i| ((i * 13 + k * 7) % 6) as f32).collect();
            model.encode(&obs, &[], 1).unwrap()
        })
        .collect();
    let a = schema.num_actions();
    let goals: Vec<Vec<bool>> = (0..8)
        .map(|k| (0..a).map(|j| j == (3 * k + 2) % a).collect())
        .collect();
    let cfg = SearchConfig {
        beam_width: 8,
        horizon: 4,
        accept_threshold: 0.99,
        ..SearchConfig::default()
    };
    let one = |k: usize| {
        let q = Query {
            latent: &latents[k],
            mask: &[],
            goal: &goals[k],
            exclude: &[],
        };
        plan(&model, schema.token_table(), &cfg, q).unwrap().actions
    };
    let alone: Vec<Vec<usize>> = (0..8).map(one).collect();
    let together: Vec<Vec<usize>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..8).map(|k| s.spawn(move || one(k))).collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert_eq!(alone, together);
}
