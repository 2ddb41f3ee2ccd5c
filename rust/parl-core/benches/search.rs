//! Search throughput at beam 32, horizon 6 (full depth), over 24 and 360 actions:
//! (a) with a near-zero-cost model, which measures the search's own overhead;
//! (b) with the ONNX fixture bundles (`python tests/fixtures/make_bundles.py target/fixtures`),
//!     loading ONNX Runtime from `PARL_ORT_DYLIB` (an absolute path to `libonnxruntime.so*`),
//!     full depth with the all-actions feasibility graph and pair by pair, and an early-stopping
//!     search with and without exact pruning.
//!     Without both, (b) is skipped with a message.

use std::path::PathBuf;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use parl_core::testing::{ZeroCost, babyai_schema, kitchen_schema};
use parl_core::{ActionSchema, Model, PairBatch, Query, Result, SearchConfig, plan};

fn config() -> SearchConfig {
    SearchConfig {
        beam_width: 32,
        horizon: 6,
        max_batch: 256,
        transition_batch: 256,
        accept_threshold: 0.5,
        exhaustive: true,
        dedupe: false,
        prune: true,
        distinct_actions: false,
        first_action_floor: 0.0,
        memory_budget_mb: parl_core::DEFAULT_MEMORY_BUDGET_MB,
    }
}

/// A model's per-pair graphs only (its all-actions graph hidden).
struct PairsOnly<'a>(&'a dyn Model);

impl Model for PairsOnly<'_> {
    fn latent_len(&self) -> usize {
        self.0.latent_len()
    }
    fn mask_len(&self) -> usize {
        self.0.mask_len()
    }
    fn feasibility(&self, b: &PairBatch<'_>) -> Result<Vec<f32>> {
        self.0.feasibility(b)
    }
    fn transition(&self, b: &PairBatch<'_>) -> Result<Vec<f32>> {
        self.0.transition(b)
    }
}

fn bench_model(
    c: &mut Criterion,
    name: &str,
    model: &dyn Model,
    schema: &ActionSchema,
    mask: &[bool],
    latent: &[f32],
    cfg: &SearchConfig,
) {
    let mut goal = vec![false; schema.num_actions()];
    goal[schema.num_actions() - 1] = true;
    let q = Query {
        latent,
        mask,
        goal: &goal,
        exclude: &[],
    };
    let first = plan(model, schema.token_table(), cfg, q).expect("search runs");
    eprintln!(
        "{name}: {} evaluations, {} transitions, total {:.4} s, model {:.4} s, total/model {:.4}",
        first.stats.evaluations,
        first.stats.transitions,
        first.stats.total_seconds,
        first.stats.model_seconds,
        first.stats.total_seconds / first.stats.model_seconds.max(1e-12)
    );
    let mut group = c.benchmark_group("search");
    group.throughput(Throughput::Elements(first.stats.evaluations));
    group.bench_function(name, |b| {
        b.iter(|| plan(model, schema.token_table(), cfg, q).unwrap())
    });
    group.finish();
}

fn zero_cost(c: &mut Criterion) {
    let model = ZeroCost { latent_len: 64 };
    let latent = vec![0.25; 64];
    for (name, schema) in [
        ("zero-cost/24", babyai_schema()),
        ("zero-cost/360", kitchen_schema()),
    ] {
        bench_model(c, name, &model, &schema, &[], &latent, &config());
    }
}

fn onnx(c: &mut Criterion) {
    use parl_core::onnx::{OnnxModel, SessionOptions, init_runtime};
    let Some(lib) =
        std::env::var_os("PARL_ORT_DYLIB").or_else(|| std::env::var_os("ORT_DYLIB_PATH"))
    else {
        eprintln!(
            "skipping the ONNX benches: set PARL_ORT_DYLIB to the absolute path of libonnxruntime.so*"
        );
        return;
    };
    let root = PathBuf::from(
        std::env::var_os("PARL_FIXTURES").unwrap_or_else(|| "../../target/fixtures".into()),
    );
    if !root.join("grid/manifest.json").is_file() {
        eprintln!(
            "skipping the ONNX benches: no fixture bundles under {} (run tests/fixtures/make_bundles.py)",
            root.display()
        );
        return;
    }
    init_runtime(&PathBuf::from(lib)).expect("ONNX Runtime loads");
    for (name, dir) in [("onnx-grid/24", "grid"), ("onnx-object/360", "object")] {
        let model =
            OnnxModel::load(&root.join(dir), &SessionOptions { threads: 1 }).expect("bundle loads");
        let n = model.observation_len();
        let obs: Vec<f32> = (0..n).map(|i| ((i * 7919) % 6) as f32 * 0.5).collect();
        let mask = vec![true; model.mask_len()];
        let latent = model.encode(&obs, &mask, 1).expect("encoder runs");
        let schema = model.schema().clone();
        bench_model(c, name, &model, &schema, &mask, &latent, &config());
        let pairs = PairsOnly(&model);
        let per_pair = format!("{name} per pair");
        bench_model(c, &per_pair, &pairs, &schema, &mask, &latent, &config());
        for prune in [true, false] {
            let early = SearchConfig {
                exhaustive: false,
                accept_threshold: 0.99,
                prune,
                ..config()
            };
            let label = format!("{name} early, prune {prune}");
            bench_model(c, &label, &model, &schema, &mask, &latent, &early);
        }
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(5));
    targets = zero_cost, onnx
}
criterion_main!(benches);
