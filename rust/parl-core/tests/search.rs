//! Beam search on rule-based models whose optimal plans are known.

use parl_core::testing::{
    AllActions, Constant, KeyDoorChain, ZeroCost, babyai_schema, kitchen_schema,
};
use parl_core::{ActionSchema, Error, GoalPattern, Plan, Query, SearchConfig, plan, plan_batch};

fn words(schema: &ActionSchema, plan: &Plan) -> Vec<String> {
    plan.actions
        .iter()
        .map(|&a| schema.words(a).join(" "))
        .collect()
}

fn index(schema: &ActionSchema, verb: &str, words: &[&str]) -> usize {
    let mask = schema.goal_mask(&GoalPattern::new(verb, &[words])).unwrap();
    assert_eq!(mask.iter().filter(|&&m| m).count(), 1);
    mask.iter().position(|&m| m).unwrap()
}

fn chain(doors: usize, infeasible: f32) -> KeyDoorChain {
    KeyDoorChain {
        doors,
        infeasible,
        distractor: 0.8,
    }
}

fn run(
    model: &KeyDoorChain,
    goal: (&str, &[&str]),
    config: &SearchConfig,
    exclude: &[usize],
) -> Plan {
    let schema = babyai_schema();
    let mask = schema
        .goal_mask(&GoalPattern::new(goal.0, &[goal.1]))
        .unwrap();
    let root = model.root();
    let q = Query {
        latent: &root,
        mask: &[],
        goal: &mask,
        exclude,
    };
    plan(model, schema.token_table(), config, q).unwrap()
}

fn config(beam_width: usize, horizon: usize) -> SearchConfig {
    SearchConfig {
        beam_width,
        horizon,
        ..SearchConfig::default()
    }
}

#[test]
fn finds_the_optimal_key_door_chain() {
    let schema = babyai_schema();
    let p = run(
        &chain(3, 0.05),
        ("open", &["blue", "door"]),
        &config(4, 8),
        &[],
    );
    assert_eq!(
        words(&schema, &p),
        [
            "pick-up red key",
            "open red door",
            "pick-up green key",
            "open green door",
            "pick-up blue key",
            "open blue door"
        ]
    );
    let min = p.scores.iter().copied().fold(f32::INFINITY, f32::min);
    assert_eq!(p.score, min, "score = min feasibility");
    assert!((p.score - 0.88).abs() < 1e-6);
    assert!(p.accepted(0.5));
}

#[test]
fn respects_the_horizon() {
    let p = run(
        &chain(3, 0.0),
        ("open", &["blue", "door"]),
        &config(8, 5),
        &[],
    );
    assert!(
        !p.found(),
        "a 6-step goal has no plan within 5 steps: {p:?}"
    );
    assert!(p.stats.depth <= 5);
    // With a small infeasibility the best sequence within 5 steps is returned, unaccepted.
    let p = run(
        &chain(3, 0.05),
        ("open", &["blue", "door"]),
        &config(8, 5),
        &[],
    );
    assert!(p.found() && p.actions.len() <= 5 && !p.accepted(0.5));
    assert!((p.score - 0.05).abs() < 1e-6);
}

#[test]
fn no_plan_when_the_goal_is_unreachable() {
    // Only two doors exist; the blue door never opens.
    let p = run(
        &chain(2, 0.0),
        ("open", &["blue", "door"]),
        &config(16, 8),
        &[],
    );
    assert!(!p.found());
    assert_eq!(p.score, 0.0);
    assert!(p.actions.is_empty() && p.scores.is_empty());
}

#[test]
fn ties_break_by_action_index_and_repeat() {
    let schema = babyai_schema();
    // Red key, ball and box all score 0.9: the first in enumeration order wins.
    let m = KeyDoorChain {
        distractor: 0.9,
        ..chain(3, 0.05)
    };
    let p = run(&m, ("pick-up", &["red"]), &config(4, 3), &[]);
    assert_eq!(words(&schema, &p), ["pick-up red key"]);
    // Longer sequences tie with the shortest (distractors also score 0.9); the shortest wins,
    // and repeated searches return the same plan.
    let p = run(&m, ("open", &["red", "door"]), &config(16, 6), &[]);
    assert_eq!(words(&schema, &p), ["pick-up red key", "open red door"]);
    for _ in 0..5 {
        let q = run(&m, ("open", &["red", "door"]), &config(16, 6), &[]);
        assert_eq!((&q.actions, &q.scores), (&p.actions, &p.scores));
    }
    // Masking the winner at the root gives the next in order.
    let red_key = index(&schema, "pick-up", &["red", "key"]);
    let p = run(&m, ("pick-up", &["red"]), &config(4, 3), &[red_key]);
    assert_eq!(words(&schema, &p), ["pick-up red ball"]);
}

#[test]
fn masked_root_actions_are_never_chosen() {
    let schema = babyai_schema();
    let m = chain(3, 0.05);
    let red_key = index(&schema, "pick-up", &["red", "key"]);
    for beam in [1, 2, 4, 16] {
        let p = run(
            &m,
            ("open", &["green", "door"]),
            &config(beam, 8),
            &[red_key],
        );
        assert!(p.found());
        assert_ne!(
            p.actions[0],
            red_key,
            "beam {beam}: {:?}",
            words(&schema, &p)
        );
    }
    // The key is still fetched, after a first step that is not the masked one.
    let p = run(&m, ("open", &["green", "door"]), &config(16, 8), &[red_key]);
    assert_eq!(p.actions.len(), 5);
    assert!(p.actions[1..].contains(&red_key));
}

#[test]
fn shortest_accepted_plan_wins_over_a_higher_scoring_longer_one() {
    // Infeasible actions score 0.6 >= threshold 0.5: opening the red door at once (0.6) is
    // accepted and shorter than fetching the key first (0.9, 0.9).
    let schema = babyai_schema();
    let p = run(
        &chain(3, 0.6),
        ("open", &["red", "door"]),
        &config(4, 4),
        &[],
    );
    assert_eq!(words(&schema, &p), ["open red door"]);
    // Above the threshold's reach, the highest score wins.
    let strict = SearchConfig {
        accept_threshold: 0.95,
        ..config(4, 4)
    };
    let p = run(&chain(3, 0.6), ("open", &["red", "door"]), &strict, &[]);
    assert_eq!(words(&schema, &p), ["pick-up red key", "open red door"]);
}

fn zero_cost_queries(
    n: usize,
    latent_len: usize,
    actions: usize,
) -> (Vec<Vec<f32>>, Vec<Vec<bool>>) {
    let latents = (0..n).map(|i| vec![i as f32 * 0.37; latent_len]).collect();
    let goals = (0..n)
        .map(|i| (0..actions).map(|a| a == (i * 7) % actions).collect())
        .collect();
    (latents, goals)
}

#[test]
fn early_stopping_and_exhaustive_search_agree() {
    let mut pruned = 0;
    for schema in [babyai_schema(), kitchen_schema()] {
        let model = ZeroCost { latent_len: 8 };
        let (latents, goals) = zero_cost_queries(20, 8, schema.num_actions());
        for (l, g) in latents.iter().zip(&goals) {
            let q = Query {
                latent: l,
                mask: &[],
                goal: g,
                exclude: &[],
            };
            for threshold in [0.0, 0.5, 0.9, 1.0] {
                let base = SearchConfig {
                    accept_threshold: threshold,
                    ..config(8, 5)
                };
                let full = SearchConfig {
                    exhaustive: true,
                    ..base.clone()
                };
                let unpruned = SearchConfig {
                    prune: false,
                    ..base.clone()
                };
                let a = plan(&model, schema.token_table(), &base, q).unwrap();
                let b = plan(&model, schema.token_table(), &full, q).unwrap();
                let c = plan(&model, schema.token_table(), &unpruned, q).unwrap();
                assert_eq!((&a.actions, &a.scores), (&b.actions, &b.scores));
                assert_eq!((&a.actions, &a.scores), (&c.actions, &c.scores));
                assert!(a.stats.transitions <= c.stats.transitions);
                assert_eq!(c.stats.pruned, 0);
                assert!(a.stats.evaluations <= b.stats.evaluations);
                assert!(a.stats.transitions <= b.stats.transitions);
                assert_eq!(b.stats.pruned, 0, "an exhaustive search prunes nothing");
                pruned += a.stats.pruned;
            }
        }
    }
    assert!(pruned > 0, "pruning never applied");
}

#[test]
fn plan_batch_equals_plans_made_one_by_one() {
    let schema = kitchen_schema();
    let model = ZeroCost { latent_len: 8 };
    let (latents, goals) = zero_cost_queries(12, 8, schema.num_actions());
    let excludes: Vec<Vec<usize>> = (0..12)
        .map(|i| if i % 3 == 0 { vec![i] } else { vec![] })
        .collect();
    let queries: Vec<Query> = (0..12)
        .map(|i| Query {
            latent: &latents[i],
            mask: &[],
            goal: &goals[i],
            exclude: &excludes[i],
        })
        .collect();
    let cfg = SearchConfig {
        max_batch: 100,
        transition_batch: 5,
        accept_threshold: 0.97,
        ..config(6, 4)
    };
    let together = plan_batch(&model, schema.token_table(), &cfg, &queries).unwrap();
    for (q, t) in queries.iter().zip(&together) {
        let alone = plan(&model, schema.token_table(), &cfg, *q).unwrap();
        assert_eq!(
            (&alone.actions, &alone.scores, alone.score),
            (&t.actions, &t.scores, t.score)
        );
        assert_eq!(alone.stats.evaluations, t.stats.evaluations);
    }
    assert!(
        together
            .iter()
            .all(|p| p.stats.feasibility_batches.iter().all(|&b| b <= 100))
    );
    let transition_batches: Vec<usize> = together
        .iter()
        .flat_map(|p| p.stats.transition_batches.iter().copied())
        .collect();
    assert!(transition_batches.iter().all(|&b| b <= 5));
    assert!(
        transition_batches.contains(&5),
        "full batches of 5: {transition_batches:?}"
    );
    let wide = plan_batch(
        &model,
        schema.token_table(),
        &SearchConfig {
            transition_batch: 256,
            ..cfg.clone()
        },
        &queries,
    )
    .unwrap();
    for (a, b) in together.iter().zip(&wide) {
        assert_eq!((&a.actions, &a.scores), (&b.actions, &b.scores)); // batching changes nothing else
    }
}

#[test]
fn only_survivors_are_rolled_forward() {
    let schema = kitchen_schema();
    let model = ZeroCost { latent_len: 4 };
    let (latents, goals) = zero_cost_queries(1, 4, schema.num_actions());
    let q = Query {
        latent: &latents[0],
        mask: &[],
        goal: &goals[0],
        exclude: &[],
    };
    let cfg = SearchConfig {
        exhaustive: true,
        ..config(32, 6)
    };
    let p = plan(&model, schema.token_table(), &cfg, q).unwrap();
    assert_eq!(p.stats.depth, 6);
    assert_eq!(p.stats.evaluations, 360 + 5 * 32 * 360);
    assert_eq!(
        p.stats.transitions,
        5 * 32,
        "beam_width per depth, none at the last depth"
    );
}

#[test]
fn bad_settings_and_models_are_errors() {
    let schema = babyai_schema();
    let m = chain(3, 0.05);
    let root = m.root();
    let goal = schema
        .goal_mask(&GoalPattern::new("open", &[&["red", "door"]]))
        .unwrap();
    let q = Query {
        latent: &root,
        mask: &[],
        goal: &goal,
        exclude: &[],
    };
    let t = schema.token_table();
    for (cfg, needle) in [
        (config(0, 4), "beam_width"),
        (config(4, 0), "horizon"),
        (
            SearchConfig {
                max_batch: 0,
                ..config(4, 4)
            },
            "max_batch",
        ),
        (
            SearchConfig {
                transition_batch: 0,
                ..config(4, 4)
            },
            "transition_batch",
        ),
        (
            SearchConfig {
                accept_threshold: f32::NAN,
                ..config(4, 4)
            },
            "accept_threshold",
        ),
    ] {
        match plan(&m, t, &cfg, q) {
            Err(Error::Input(msg)) => assert!(msg.contains(needle), "{msg}"),
            other => panic!("expected an input error, got {other:?}"),
        }
    }
    let short = vec![0.0; 3];
    let bad = Query {
        latent: &short,
        ..q
    };
    assert!(matches!(
        plan(&m, t, &config(4, 4), bad),
        Err(Error::Input(_))
    ));
    let nowhere = vec![false; 24];
    assert!(matches!(
        plan(
            &m,
            t,
            &config(4, 4),
            Query {
                goal: &nowhere,
                ..q
            }
        ),
        Err(Error::Input(_))
    ));
    let one = vec![0.0];
    for value in [f32::NAN, 1.5, -0.1] {
        let model = Constant { value };
        match plan(&model, t, &config(4, 4), Query { latent: &one, ..q }) {
            Err(Error::Model(msg)) => assert!(msg.contains("feasibility"), "{msg}"),
            other => panic!("expected a model error for {value}, got {other:?}"),
        }
    }
    // Float rounding just past 1 (a fused sigmoid) is clamped, not an error.
    let model = Constant { value: 1.000_000_1 };
    let p = plan(&model, t, &config(4, 4), Query { latent: &one, ..q }).unwrap();
    assert!(p.found() && p.scores.iter().all(|&s| s == 1.0), "{p:?}");
}

#[test]
fn dedupe_keeps_the_chain_that_distractors_crowd_out_of_the_beam() {
    // Distractor pick-ups change nothing and outscore every key and door action, so a plain beam
    // of 5 fills with distractor sequences and never reaches the chain's end; merging the nodes
    // whose feasibility signature repeats one already reached frees the beam for the chain.
    let schema = babyai_schema();
    let model = KeyDoorChain {
        doors: 2,
        infeasible: 0.0,
        distractor: 0.95,
    };
    let goal = ("open", &["green", "door"][..]);
    let plain = run(&model, goal, &config(5, 8), &[]);
    assert!(
        !plain.found(),
        "distractors should crowd the plain beam: {plain:?}"
    );
    assert_eq!(plain.stats.duplicates, 0);
    let merged = SearchConfig {
        dedupe: true,
        ..config(5, 8)
    };
    let p = run(&model, goal, &merged, &[]);
    assert_eq!(
        words(&schema, &p),
        [
            "pick-up red key",
            "open red door",
            "pick-up green key",
            "open green door"
        ]
    );
    assert!(p.stats.duplicates > 0);
    // Without duplicates to merge, dedupe changes nothing.
    let clean = chain(3, 0.05);
    let blue = ("open", &["blue", "door"][..]);
    let a = run(&clean, blue, &config(4, 8), &[]);
    let b = run(
        &clean,
        blue,
        &SearchConfig {
            dedupe: true,
            ..config(4, 8)
        },
        &[],
    );
    assert_eq!(a.actions, b.actions);
}

#[test]
fn all_actions_rows_give_the_per_pair_plans() {
    for schema in [babyai_schema(), kitchen_schema()] {
        let pairs = ZeroCost { latent_len: 8 };
        let rows = AllActions {
            inner: pairs.clone(),
            token_table: schema.token_table().to_vec(),
            k: schema.max_tokens(),
        };
        let a = schema.num_actions();
        let (latents, goals) = zero_cost_queries(10, 8, a);
        let excludes: Vec<Vec<usize>> = (0..10).map(|i| vec![i, i + 3]).collect();
        let queries: Vec<Query> = (0..10)
            .map(|i| Query {
                latent: &latents[i],
                mask: &[],
                goal: &goals[i],
                exclude: &excludes[i],
            })
            .collect();
        for dedupe in [false, true] {
            let cfg = SearchConfig {
                dedupe,
                max_batch: 100,
                accept_threshold: 0.95,
                ..config(6, 4)
            };
            let by_pair = plan_batch(&pairs, schema.token_table(), &cfg, &queries).unwrap();
            let by_row = plan_batch(&rows, schema.token_table(), &cfg, &queries).unwrap();
            for (p, r) in by_pair.iter().zip(&by_row) {
                assert_eq!((&p.actions, &p.scores), (&r.actions, &r.scores));
                assert_eq!(p.stats.evaluations, r.stats.evaluations);
                let most = (100 / a).max(1) * a;
                assert!(r.stats.feasibility_batches.iter().all(|&b| b <= most));
            }
        }
    }
}

#[test]
fn a_search_over_the_memory_budget_is_refused_before_it_allocates() {
    use parl_core::estimate_memory;
    let schema = babyai_schema();
    let a = schema.num_actions();
    // A shipped-size latent (13 x 13 x 32 floats) and a beam of a million at horizon 5: over 13
    // GiB if it ran; refused with the figure, at once.
    let model = ZeroCost {
        latent_len: 13 * 13 * 32,
    };
    let root = vec![0.0; model.latent_len];
    let goal = schema
        .goal_mask(&GoalPattern::new("open", &[&["red", "door"]]))
        .unwrap();
    let q = Query {
        latent: &root,
        mask: &[],
        goal: &goal,
        exclude: &[],
    };
    let huge = SearchConfig {
        beam_width: 1_000_000,
        horizon: 5,
        exhaustive: true,
        ..SearchConfig::default()
    };
    let bytes = estimate_memory(&huge, 1, a, model.latent_len, 0, schema.max_tokens());
    assert!(bytes > 4096.0 * 1024.0 * 1024.0, "{bytes}");
    let t = std::time::Instant::now();
    match plan(&model, schema.token_table(), &huge, q) {
        Err(Error::Input(msg)) => {
            assert!(
                msg.contains("GiB") && msg.contains("memory budget of 4096 MiB"),
                "{msg}"
            );
            assert!(msg.contains("beam_width 1000000"), "{msg}");
        }
        other => panic!("expected an input error, got {other:?}"),
    }
    assert!(t.elapsed().as_secs_f64() < 1.0);
    // The beam is bounded by what the action space can fill: a short horizon needs little.
    let short = SearchConfig {
        horizon: 2,
        ..huge.clone()
    };
    let needed = estimate_memory(&short, 1, a, model.latent_len, 0, schema.max_tokens());
    assert!(needed < 64.0 * 1024.0 * 1024.0, "{needed}");
    assert!(plan(&model, schema.token_table(), &short, q).is_ok());
    // A budget is configurable: a tight one refuses an ordinary search, a zero one is invalid.
    let tight = SearchConfig {
        memory_budget_mb: 1,
        beam_width: 4096,
        horizon: 8,
        ..SearchConfig::default()
    };
    assert!(matches!(
        plan(&model, schema.token_table(), &tight, q),
        Err(Error::Input(msg)) if msg.contains("memory budget of 1 MiB")
    ));
    let zero = SearchConfig {
        memory_budget_mb: 0,
        ..SearchConfig::default()
    };
    assert!(matches!(
        plan(&model, schema.token_table(), &zero, q),
        Err(Error::Input(msg)) if msg.contains("memory_budget_mb")
    ));
    // The default settings fit many roots with room to spare.
    let default = estimate_memory(
        &SearchConfig::default(),
        1000,
        a,
        model.latent_len,
        0,
        schema.max_tokens(),
    );
    assert!(default < 1024.0 * 1024.0 * 1024.0, "{default}");
}

/// The goal's feasibility rises with every step taken before it (the latent counts them);
/// action 0 always scores 0.95, every other non-goal action 0.1. A model that rewards doing
/// action 0 again, as the learned models' repeated pick-ups do.
struct RewardsRepeats {
    goal: usize,
    table: Vec<i64>,
    k: usize,
}

impl parl_core::Model for RewardsRepeats {
    fn latent_len(&self) -> usize {
        1
    }
    fn feasibility(&self, b: &parl_core::PairBatch<'_>) -> parl_core::Result<Vec<f32>> {
        let table = &self.table;
        Ok((0..b.n)
            .map(|i| {
                let action = &b.actions[i * self.k..(i + 1) * self.k];
                let is = |a: usize| table[a * self.k..(a + 1) * self.k] == *action;
                if is(self.goal) {
                    (0.3 * (1.0 + b.latents[i])).min(0.9)
                } else if is(0) {
                    0.95
                } else {
                    0.1
                }
            })
            .collect())
    }
    fn transition(&self, b: &parl_core::PairBatch<'_>) -> parl_core::Result<Vec<f32>> {
        Ok(b.latents[..b.n].iter().map(|c| c + 1.0).collect())
    }
}

/// A root at latent 0 with no mask, no goal and nothing excluded.
const ROOT: Query<'static> = Query {
    latent: &[0.0],
    mask: &[],
    goal: &[],
    exclude: &[],
};

/// The schema, a [`RewardsRepeats`] model whose goal is `(open blue door)`, the goal's index and
/// its goal mask.
fn repeats_model() -> (ActionSchema, RewardsRepeats, usize, Vec<bool>) {
    let schema = babyai_schema();
    let goal = index(&schema, "open", &["blue", "door"]);
    let model = RewardsRepeats {
        goal,
        table: schema.token_table().to_vec(),
        k: schema.max_tokens(),
    };
    let mask = (0..schema.num_actions()).map(|a| a == goal).collect();
    (schema, model, goal, mask)
}

#[test]
fn distinct_actions_never_names_an_action_twice() {
    let (schema, model, goal_index, goal) = repeats_model();
    let q = Query {
        goal: &goal,
        ..ROOT
    };
    let base = SearchConfig {
        beam_width: 8,
        horizon: 4,
        accept_threshold: 0.99,
        ..SearchConfig::default()
    };
    let repeats = plan(&model, schema.token_table(), &base, q).unwrap();
    assert_eq!(repeats.actions, vec![0, 0, goal_index]);
    assert!((repeats.score - 0.9).abs() < 1e-6);
    for dedupe in [false, true] {
        let distinct = SearchConfig {
            distinct_actions: true,
            dedupe,
            ..base.clone()
        };
        let p = plan(&model, schema.token_table(), &distinct, q).unwrap();
        assert_eq!(p.actions, vec![0, goal_index], "dedupe {dedupe}");
        assert!((p.score - 0.6).abs() < 1e-6);
    }
}

#[test]
fn first_action_floor_bounds_only_the_first_action() {
    let (schema, model, goal_index, goal) = repeats_model();
    let q = Query {
        goal: &goal,
        ..ROOT
    };
    let with = |floor: f32| SearchConfig {
        beam_width: 8,
        horizon: 4,
        accept_threshold: 0.2,
        distinct_actions: true,
        first_action_floor: floor,
        ..SearchConfig::default()
    };
    // The goal scores 0.3 at the root: accepted alone, unless the floor is above it.
    let direct = plan(&model, schema.token_table(), &with(0.0), q).unwrap();
    assert_eq!(direct.actions, vec![goal_index]);
    // Only action 0 (0.95) clears 0.5 or 0.7 at the root; the goal after it scores 0.6, under
    // 0.7, and is kept: later steps are not floored.
    for floor in [0.5, 0.7] {
        let p = plan(&model, schema.token_table(), &with(floor), q).unwrap();
        assert_eq!(p.actions, vec![0, goal_index], "floor {floor}");
        assert!((p.score - 0.6).abs() < 1e-6);
    }
    // Above every first action: no plan.
    let none = plan(&model, schema.token_table(), &with(0.96), q).unwrap();
    assert!(none.actions.is_empty());
    assert!(matches!(
        plan(&model, schema.token_table(), &with(1.5), q),
        Err(Error::Input(msg)) if msg.contains("first_action_floor")
    ));
}
