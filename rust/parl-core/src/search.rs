//! Beam search over the abstract action space with min-feasibility scoring.
//!
//! At each depth every (beam node, action) pair is scored by the feasibility model, in batches of
//! at most `max_batch` (a model that scores all actions of a state in one row, such as a format-2
//! bundle, gets whole beam nodes instead: at most `max(1, max_batch / actions)` per call); a child's score is `min(parent score, feasibility)`. A child whose action
//! satisfies the goal is a finished candidate; of the others the best `beam_width` survive, and
//! only they are rolled forward by the transition model, in batches of at most
//! `transition_batch`. Ties break by (parent's beam position, action index). The result is the
//! best finished plan: among those scoring at least `accept_threshold` the shortest (then the
//! highest score), otherwise the highest score (then the shortest). A sequence scoring 0 holds a
//! certainly infeasible step and is no plan. Many roots can be searched together so that their
//! model calls share batches.
//! With `prune` (and unless `exhaustive`), children scoring at most the best finished plan so far are dropped before
//! they are rolled forward: no descendant of theirs can win, so plans are unchanged.
//! With `dedupe`, beam nodes whose feasibility signature repeats one already reached at least as
//! well are merged away. With `distinct_actions`, a child whose action is already on its path is
//! never made: no plan names an action twice. With `first_action_floor`, a first action scoring
//! below it is no child: the action executed next is rated at the observed state, later ones in
//! imagined latents. Feasibilities within `ROUNDING` outside [0, 1] are clamped; NaN or anything
//! further is a model error.

use std::cmp::Ordering;
use std::collections::HashMap;
use std::time::Instant;

use crate::error::{Error, Result};
use crate::model::{Model, PairBatch, StateBatch};

/// Search settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchConfig {
    /// Unfinished children kept per depth.
    pub beam_width: usize,
    /// Maximum plan length.
    pub horizon: usize,
    /// Most pairs per feasibility call (with an all-actions model: `max_batch / actions` beam
    /// nodes per call, at least one).
    pub max_batch: usize,
    /// Most states per transition call. A transition graph with a large per-cell intermediate
    /// (a snapped content's distances to every real cell) runs several times faster per state
    /// on small batches that stay in cache.
    pub transition_batch: usize,
    /// Plans scoring at least this are accepted, shortest first.
    pub accept_threshold: f32,
    /// Expand every depth up to the horizon even when no deeper plan can change the result
    /// (the result is the same either way; this only costs time).
    pub exhaustive: bool,
    /// Merge beam nodes the model cannot tell apart: a node whose feasibility signature (which
    /// actions score above 0.5) was already reached at a score at least as high is dropped
    /// before its children are made. Many orders of feasible but irrelevant actions lead to the
    /// same abstract state; without merging they fill the beam.
    pub dedupe: bool,
    /// Drop children that score at most the best finished plan before they are rolled forward
    /// (exact: plans are unchanged; off only to measure what it saves).
    pub prune: bool,
    /// Never extend a node by an action already on its path, so that no plan names an action
    /// twice (a property of the domain's actions, declared per bundle: in BabyAI an open door
    /// stays open and a key is needed once, so no shortest plan repeats an action).
    pub distinct_actions: bool,
    /// A first action scoring below this is neither extended nor a plan: the action executed
    /// next must be one the model, at the observed state, does not hold infeasible (later
    /// steps are scored in imagined latents and are not floored). 0 turns it off.
    pub first_action_floor: f32,
    /// Most MiB a call may need by [`estimate_memory`]; a search estimated above it is refused
    /// before it allocates ([`DEFAULT_MEMORY_BUDGET_MB`] by default).
    pub memory_budget_mb: usize,
}

/// The default of [`SearchConfig::memory_budget_mb`]: 4 GiB.
pub const DEFAULT_MEMORY_BUDGET_MB: usize = 4096;

impl Default for SearchConfig {
    fn default() -> Self {
        Self {
            beam_width: 16,
            horizon: 8,
            max_batch: 256,
            transition_batch: 256,
            accept_threshold: 0.5,
            exhaustive: false,
            dedupe: false,
            prune: true,
            distinct_actions: false,
            first_action_floor: 0.0,
            memory_budget_mb: DEFAULT_MEMORY_BUDGET_MB,
        }
    }
}

impl SearchConfig {
    /// Reject settings that cannot describe a search.
    pub fn validate(&self) -> Result<()> {
        if self.beam_width == 0 {
            return Err(Error::Input("beam_width must be at least 1, got 0".into()));
        }
        if self.horizon == 0 {
            return Err(Error::Input("horizon must be at least 1, got 0".into()));
        }
        if self.max_batch == 0 {
            return Err(Error::Input("max_batch must be at least 1, got 0".into()));
        }
        if self.transition_batch == 0 {
            return Err(Error::Input(
                "transition_batch must be at least 1, got 0".into(),
            ));
        }
        for (name, value) in [
            ("accept_threshold", self.accept_threshold),
            ("first_action_floor", self.first_action_floor),
        ] {
            if !(0.0..=1.0).contains(&value) {
                return Err(Error::Input(format!(
                    "{name} must be in [0, 1], got {value}"
                )));
            }
        }
        if self.memory_budget_mb == 0 {
            return Err(Error::Input(
                "memory_budget_mb must be at least 1, got 0".into(),
            ));
        }
        Ok(())
    }
}

/// One search: a root latent, its object mask, the goal and the actions excluded at the root.
#[derive(Debug, Clone, Copy)]
pub struct Query<'a> {
    /// The root's latent (`model.latent_len()` values).
    pub latent: &'a [f32],
    /// The root's object mask (`model.mask_len()` values; empty when the model takes none).
    pub mask: &'a [bool],
    /// `goal[i]` is true when action `i` satisfies the goal.
    pub goal: &'a [bool],
    /// Actions never chosen as the first step (e.g. one that just failed).
    pub exclude: &'a [usize],
}

/// What a search cost.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Stats {
    /// Feasibility evaluations (pairs scored).
    pub evaluations: u64,
    /// Transition evaluations (children rolled forward).
    pub transitions: u64,
    /// Deepest depth expanded.
    pub depth: usize,
    /// Beam nodes dropped as duplicates of an abstract state already reached (with `dedupe`).
    pub duplicates: u64,
    /// Children dropped because they score at most the best finished plan (unless `exhaustive`).
    pub pruned: u64,
    /// Seconds inside model calls (this root's share of shared batches).
    pub model_seconds: f64,
    /// Wall seconds of the call that made the plan.
    pub total_seconds: f64,
    /// Sizes of the feasibility batches this root took part in.
    pub feasibility_batches: Vec<usize>,
    /// Sizes of the transition batches this root took part in.
    pub transition_batches: Vec<usize>,
}

/// A search result. `actions` is empty when no sequence reaching the goal was found.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Action indices, first step first.
    pub actions: Vec<usize>,
    /// Feasibility of each step.
    pub scores: Vec<f32>,
    /// The plan's score: the minimum step feasibility (0 when no plan was found).
    pub score: f32,
    /// Search statistics.
    pub stats: Stats,
}

impl Plan {
    /// Whether a plan reaching the goal was found.
    pub fn found(&self) -> bool {
        !self.actions.is_empty()
    }

    /// Whether the plan scores at least `threshold`.
    pub fn accepted(&self, threshold: f32) -> bool {
        self.found() && self.score >= threshold
    }
}

const ROOT: u32 = u32::MAX;

/// How far outside [0, 1] a feasibility may stray by float rounding (a fused sigmoid can return
/// 1.0000001); such values are clamped, anything further is a model error.
const ROUNDING: f32 = 1e-5;

fn probability(f: f32, action: u32) -> Result<f32> {
    if f.is_nan() || !(-ROUNDING..=1.0 + ROUNDING).contains(&f) {
        return Err(Error::Model(format!(
            "the feasibility model returned {f} for action {action}; expected a probability in \
             [0, 1]"
        )));
    }
    Ok(f.clamp(0.0, 1.0))
}

#[derive(Debug, Clone, Copy)]
struct Node {
    parent: u32,
    action: u32,
    feasibility: f32,
    score: f32,
    depth: u32,
}

/// The state of one root's search between depths.
struct Search<'q> {
    query: Query<'q>,
    nodes: Vec<Node>,
    beam: Vec<u32>,
    /// Scores of the beam nodes (the root's is 1).
    beam_scores: Vec<f32>,
    /// `beam.len() * latent_len` latents of the beam nodes.
    beam_latents: Vec<f32>,
    root_actions: Vec<u32>,
    finished: Vec<u32>,
    /// Feasibility signatures reached so far and the best score each was reached with.
    closed: HashMap<Vec<u64>, f32>,
    done: bool,
    stats: Stats,
}

/// A pair to evaluate: which search, which beam position, which action.
#[derive(Debug, Clone, Copy)]
struct PairRef {
    search: u32,
    slot: u32,
    action: u32,
}

impl<'q> Search<'q> {
    fn new(query: Query<'q>, num_actions: usize) -> Self {
        let root_actions = (0..num_actions as u32)
            .filter(|a| !query.exclude.contains(&(*a as usize)))
            .collect();
        Self {
            query,
            nodes: Vec::new(),
            beam: vec![ROOT],
            beam_scores: vec![1.0],
            beam_latents: query.latent.to_vec(),
            root_actions,
            finished: Vec::new(),
            closed: HashMap::new(),
            done: false,
            stats: Stats::default(),
        }
    }

    /// Which beam slots are duplicates, given the feasibility `feas` of this search's `pairs`
    /// (grouped by slot, in beam order); records the new signatures.
    fn duplicates(&mut self, pairs: &[PairRef], feas: &[f32], num_actions: usize) -> Vec<bool> {
        let words = num_actions.div_ceil(64);
        let mut signatures = vec![vec![0u64; words]; self.beam.len()];
        for (p, f) in pairs.iter().zip(feas) {
            if *f > 0.5 {
                let a = p.action as usize;
                signatures[p.slot as usize][a / 64] |= 1 << (a % 64);
            }
        }
        let mut dup = vec![false; self.beam.len()];
        for (slot, signature) in signatures.into_iter().enumerate() {
            let score = self.beam_scores[slot];
            match self.closed.get_mut(&signature) {
                Some(best) if *best >= score => dup[slot] = true,
                Some(best) => *best = score,
                None => {
                    self.closed.insert(signature, score);
                }
            }
        }
        self.stats.duplicates += dup.iter().filter(|d| **d).count() as u64;
        dup
    }

    /// For each beam slot, the actions on its path from the root.
    fn beam_paths(&self) -> Vec<Vec<u32>> {
        self.beam
            .iter()
            .map(|&leaf| {
                let mut path = Vec::new();
                let mut id = leaf;
                while id != ROOT {
                    let n = &self.nodes[id as usize];
                    path.push(n.action);
                    id = n.parent;
                }
                path
            })
            .collect()
    }

    fn push(&mut self, node: Node) -> u32 {
        self.nodes.push(node);
        (self.nodes.len() - 1) as u32
    }

    fn best_finished(&self, threshold: f32) -> Option<u32> {
        let key = |id: &u32| {
            let n = &self.nodes[*id as usize];
            (n.score >= threshold, n)
        };
        // Finished nodes are in discovery order; `min_by` keeps the first of equals.
        self.finished.iter().copied().min_by(|a, b| {
            let (accept_a, na) = key(a);
            let (accept_b, nb) = key(b);
            accept_b.cmp(&accept_a).then_with(|| {
                if accept_a {
                    na.depth.cmp(&nb.depth).then(nb.score.total_cmp(&na.score))
                } else {
                    nb.score.total_cmp(&na.score).then(na.depth.cmp(&nb.depth))
                }
            })
        })
    }

    fn plan(&self, threshold: f32) -> Plan {
        let mut actions = Vec::new();
        let mut scores = Vec::new();
        let mut score = 0.0;
        if let Some(mut id) = self.best_finished(threshold) {
            score = self.nodes[id as usize].score;
            while id != ROOT {
                let n = &self.nodes[id as usize];
                actions.push(n.action as usize);
                scores.push(n.feasibility);
                id = n.parent;
            }
            actions.reverse();
            scores.reverse();
        }
        Plan {
            actions,
            scores,
            score,
            stats: self.stats.clone(),
        }
    }
}

/// Plan from one root.
pub fn plan(
    model: &dyn Model,
    token_table: &[i64],
    config: &SearchConfig,
    query: Query<'_>,
) -> Result<Plan> {
    Ok(plan_batch(model, token_table, config, &[query])?.remove(0))
}

/// Plan from many roots at once; their model calls share batches. Each plan equals the one
/// [`plan`] makes for its root alone.
pub fn plan_batch(
    model: &dyn Model,
    token_table: &[i64],
    config: &SearchConfig,
    queries: &[Query<'_>],
) -> Result<Vec<Plan>> {
    let start = Instant::now();
    config.validate()?;
    let num_actions = queries.first().map_or(0, |q| q.goal.len());
    if num_actions == 0 && !queries.is_empty() {
        return Err(Error::Input("the action space is empty".into()));
    }
    if !token_table.len().is_multiple_of(num_actions.max(1))
        || token_table.len() / num_actions.max(1) == 0
    {
        return Err(Error::Input(format!(
            "token table of {} ids does not hold {num_actions} actions",
            token_table.len()
        )));
    }
    let k = token_table.len() / num_actions.max(1);
    let (latent_len, mask_len) = (model.latent_len(), model.mask_len());
    check_memory(config, queries.len(), num_actions, latent_len, mask_len, k)?;
    for (i, q) in queries.iter().enumerate() {
        check_query(q, i, latent_len, mask_len, num_actions)?;
    }

    let mut searches: Vec<Search> = queries
        .iter()
        .map(|q| Search::new(*q, num_actions))
        .collect();
    let mut batcher = Batcher::new(latent_len, k, config);
    let all_actions: Vec<u32> = (0..num_actions as u32).collect();

    for depth in 1..=config.horizon {
        // Feasibility of every (beam node, action) pair of every active search.
        let mut pairs = Vec::new();
        for (si, s) in searches.iter_mut().enumerate().filter(|(_, s)| !s.done) {
            s.stats.depth = depth;
            let actions = if depth == 1 {
                &s.root_actions
            } else {
                &all_actions
            };
            for slot in 0..s.beam.len() as u32 {
                pairs.extend(actions.iter().map(|&action| PairRef {
                    search: si as u32,
                    slot,
                    action,
                }));
            }
        }
        if pairs.is_empty() {
            break;
        }
        let mut feas = if model.scores_all_actions() {
            batcher.run_nodes(model, &pairs, &mut searches, num_actions)?
        } else {
            batcher.run(model, Kind::Feasibility, &pairs, &mut searches, token_table)?
        };
        for (f, pair) in feas.iter_mut().zip(&pairs) {
            *f = probability(*f, pair.action)?;
        }

        // Score, collect finished candidates, keep the best unfinished children.
        let mut survivors = Vec::new();
        let mut start_pair = 0;
        for (si, s) in searches.iter_mut().enumerate() {
            let count = pairs[start_pair..]
                .iter()
                .take_while(|p| p.search as usize == si)
                .count();
            if count == 0 {
                continue;
            }
            let range = start_pair..start_pair + count;
            start_pair += count;
            s.stats.evaluations += count as u64;
            let dup = if config.dedupe {
                s.duplicates(&pairs[range.clone()], &feas[range.clone()], num_actions)
            } else {
                Vec::new()
            };
            let paths = if config.distinct_actions {
                s.beam_paths()
            } else {
                Vec::new()
            };
            let mut open: Vec<(f32, usize)> = Vec::new();
            for p in range {
                let (pair, f) = (pairs[p], feas[p]);
                if dup.get(pair.slot as usize).copied().unwrap_or(false) {
                    continue; // the same abstract state was reached before, at least as well
                }
                if paths
                    .get(pair.slot as usize)
                    .is_some_and(|path| path.contains(&pair.action))
                {
                    continue; // the action is already on this path
                }
                if depth == 1 && f < config.first_action_floor {
                    continue; // held infeasible at the observed state
                }
                let score = s.beam_scores[pair.slot as usize].min(f);
                if s.query.goal[pair.action as usize] {
                    if score <= 0.0 {
                        continue; // a certainly infeasible step: not a plan
                    }
                    let parent = s.beam[pair.slot as usize];
                    let id = s.push(Node {
                        parent,
                        action: pair.action,
                        feasibility: f,
                        score,
                        depth: depth as u32,
                    });
                    s.finished.push(id);
                } else {
                    open.push((score, p));
                }
            }
            let by_rank = |a: &(f32, usize), b: &(f32, usize)| -> Ordering {
                b.0.total_cmp(&a.0).then(a.1.cmp(&b.1))
            };
            if open.len() > config.beam_width {
                open.select_nth_unstable_by(config.beam_width - 1, by_rank);
                open.truncate(config.beam_width);
            }
            open.sort_unstable_by(by_rank);

            let accepted = s
                .finished
                .iter()
                .any(|&id| s.nodes[id as usize].score >= config.accept_threshold);
            if config.prune && !config.exhaustive {
                // Exact pruning: a child scoring at most the best finished plan has no
                // descendant that can beat it (scores only fall, and a tie goes to the shorter).
                let best = s
                    .finished
                    .iter()
                    .map(|&id| s.nodes[id as usize].score)
                    .fold(0.0, f32::max);
                let keep = open.partition_point(|&(score, _)| score > best);
                s.stats.pruned += (open.len() - keep) as u64;
                open.truncate(keep);
            }
            if depth == config.horizon || open.is_empty() || (!config.exhaustive && accepted) {
                s.done = true;
                continue;
            }
            for &(score, p) in &open {
                let pair = pairs[p];
                let parent = s.beam[pair.slot as usize];
                let id = s.push(Node {
                    parent,
                    action: pair.action,
                    feasibility: feas[p],
                    score,
                    depth: depth as u32,
                });
                survivors.push((pair, id, score));
            }
        }
        if survivors.is_empty() {
            break;
        }

        // Roll only the survivors forward.
        let refs: Vec<PairRef> = survivors.iter().map(|s| s.0).collect();
        let next = batcher.run(model, Kind::Transition, &refs, &mut searches, token_table)?;
        let mut offset = 0;
        for (si, s) in searches.iter_mut().enumerate() {
            let mine: Vec<usize> = (offset..survivors.len())
                .take_while(|&i| survivors[i].0.search as usize == si)
                .collect();
            if mine.is_empty() {
                continue;
            }
            offset += mine.len();
            s.stats.transitions += mine.len() as u64;
            s.beam = mine.iter().map(|&i| survivors[i].1).collect();
            s.beam_scores = mine.iter().map(|&i| survivors[i].2).collect();
            s.beam_latents.clear();
            for &i in &mine {
                s.beam_latents
                    .extend_from_slice(&next[i * latent_len..(i + 1) * latent_len]);
            }
        }
    }

    let total = start.elapsed().as_secs_f64();
    Ok(searches
        .iter_mut()
        .map(|s| {
            s.stats.total_seconds = total;
            s.plan(config.accept_threshold)
        })
        .collect())
}

fn check_query(
    q: &Query<'_>,
    i: usize,
    latent_len: usize,
    mask_len: usize,
    num_actions: usize,
) -> Result<()> {
    if q.latent.len() != latent_len {
        return Err(Error::Input(format!(
            "root {i}: latent has {} values, the model expects {latent_len}",
            q.latent.len()
        )));
    }
    if q.mask.len() != mask_len {
        return Err(Error::Input(format!(
            "root {i}: object mask has {} values, the model expects {mask_len}",
            q.mask.len()
        )));
    }
    if mask_len > 0 && !q.mask.iter().any(|&m| m) {
        return Err(Error::Input(format!(
            "root {i}: the object mask hides every object (at least one slot must be present)"
        )));
    }
    if q.goal.len() != num_actions {
        return Err(Error::Input(format!(
            "root {i}: goal mask has {} entries, the action space has {num_actions}",
            q.goal.len()
        )));
    }
    if !q.goal.iter().any(|&g| g) {
        return Err(Error::Input(format!(
            "root {i}: the goal matches no action"
        )));
    }
    if let Some(&bad) = q.exclude.iter().find(|&&a| a >= num_actions) {
        return Err(Error::Input(format!(
            "root {i}: excluded action {bad} is outside the action space of {num_actions}"
        )));
    }
    Ok(())
}

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Feasibility,
    Transition,
}

/// Packs pairs into model batches (at most `max_batch` feasibility pairs, `transition_batch`
/// transition states), reusing its buffers.
struct Batcher {
    latent_len: usize,
    k: usize,
    max_batch: usize,
    transition_batch: usize,
    latents: Vec<f32>,
    masks: Vec<bool>,
    actions: Vec<i64>,
}

impl Batcher {
    fn new(latent_len: usize, k: usize, config: &SearchConfig) -> Self {
        Self {
            latent_len,
            k,
            max_batch: config.max_batch,
            transition_batch: config.transition_batch,
            latents: Vec::new(),
            masks: Vec::new(),
            actions: Vec::new(),
        }
    }

    /// Feasibility of `pairs` (grouped by search, then beam slot) from one all-actions row per
    /// beam node: each node's latent is copied once, at most `max(1, max_batch / num_actions)`
    /// nodes per call. Returns one feasibility per pair, in order.
    fn run_nodes(
        &mut self,
        model: &dyn Model,
        pairs: &[PairRef],
        searches: &mut [Search<'_>],
        num_actions: usize,
    ) -> Result<Vec<f32>> {
        // (first pair, end pair) of each node, in order.
        let mut nodes: Vec<(usize, usize)> = Vec::new();
        for (i, p) in pairs.iter().enumerate() {
            match nodes.last_mut() {
                Some((start, end))
                    if pairs[*start].search == p.search && pairs[*start].slot == p.slot =>
                {
                    *end = i + 1
                }
                _ => nodes.push((i, i + 1)),
            }
        }
        let per_call = (self.max_batch / num_actions.max(1)).max(1);
        let mut out = vec![0.0; pairs.len()];
        for chunk in nodes.chunks(per_call) {
            self.latents.clear();
            self.masks.clear();
            for &(start, _) in chunk {
                let p = pairs[start];
                let s = &searches[p.search as usize];
                let at = p.slot as usize * self.latent_len;
                self.latents
                    .extend_from_slice(&s.beam_latents[at..at + self.latent_len]);
                self.masks.extend_from_slice(s.query.mask);
            }
            let batch = StateBatch {
                latents: &self.latents,
                masks: &self.masks,
                n: chunk.len(),
            };
            let t = Instant::now();
            let rows = model.feasibility_all(&batch)?;
            let seconds = t.elapsed().as_secs_f64();
            if rows.len() != chunk.len() * num_actions {
                return Err(Error::Model(format!(
                    "the all-actions feasibility model returned {} values for {} states of {} \
                     actions; expected {}",
                    rows.len(),
                    chunk.len(),
                    num_actions,
                    chunk.len() * num_actions
                )));
            }
            for (row, &(start, end)) in rows.chunks(num_actions).zip(chunk) {
                for p in start..end {
                    out[p] = row[pairs[p].action as usize];
                }
            }
            let owners: Vec<u32> = chunk
                .iter()
                .map(|&(start, _)| pairs[start].search)
                .collect();
            record_call(
                searches,
                &owners,
                seconds,
                Kind::Feasibility,
                chunk.len() * num_actions,
            );
        }
        Ok(out)
    }

    /// Evaluate `pairs` (grouped by search, in order) and return the outputs in the same order:
    /// one feasibility each, or `latent_len` values each.
    fn run(
        &mut self,
        model: &dyn Model,
        kind: Kind,
        pairs: &[PairRef],
        searches: &mut [Search<'_>],
        token_table: &[i64],
    ) -> Result<Vec<f32>> {
        let (width, max_batch) = if kind == Kind::Feasibility {
            (1, self.max_batch)
        } else {
            (self.latent_len, self.transition_batch)
        };
        let mut out = Vec::with_capacity(pairs.len() * width);
        for chunk in pairs.chunks(max_batch) {
            self.latents.clear();
            self.masks.clear();
            self.actions.clear();
            for p in chunk {
                let s = &searches[p.search as usize];
                let at = p.slot as usize * self.latent_len;
                self.latents
                    .extend_from_slice(&s.beam_latents[at..at + self.latent_len]);
                self.masks.extend_from_slice(s.query.mask);
                let a = p.action as usize * self.k;
                self.actions.extend_from_slice(&token_table[a..a + self.k]);
            }
            let batch = PairBatch {
                latents: &self.latents,
                masks: &self.masks,
                actions: &self.actions,
                n: chunk.len(),
            };
            let t = Instant::now();
            let values = match kind {
                Kind::Feasibility => model.feasibility(&batch)?,
                Kind::Transition => model.transition(&batch)?,
            };
            let seconds = t.elapsed().as_secs_f64();
            if values.len() != chunk.len() * width {
                return Err(Error::Model(format!(
                    "the {} model returned {} values for {} pairs; expected {}",
                    if kind == Kind::Feasibility {
                        "feasibility"
                    } else {
                        "transition"
                    },
                    values.len(),
                    chunk.len(),
                    chunk.len() * width
                )));
            }
            out.extend_from_slice(&values);
            let owners: Vec<u32> = chunk.iter().map(|p| p.search).collect();
            record_call(searches, &owners, seconds, kind, chunk.len());
        }
        Ok(out)
    }
}

/// Apportion one model call's `seconds` to the searches in it (`owners`: the search of each of
/// its rows, grouped) by their share of rows, and record its `size` for each of them.
fn record_call(searches: &mut [Search<'_>], owners: &[u32], seconds: f64, kind: Kind, size: usize) {
    let mut i = 0;
    while i < owners.len() {
        let si = owners[i];
        let n = owners[i..].iter().take_while(|&&o| o == si).count();
        let stats = &mut searches[si as usize].stats;
        stats.model_seconds += seconds * n as f64 / owners.len() as f64;
        match kind {
            Kind::Feasibility => stats.feasibility_batches.push(size),
            Kind::Transition => stats.transition_batches.push(size),
        }
        i += n;
    }
}

/// Bytes a [`plan_batch`] call may hold at once, estimated from the settings before anything is
/// allocated, for `roots` searches over `num_actions` actions of `tokens` ids with latents of
/// `latent_len` floats and masks of `mask_len` booleans.
///
/// A depth keeps at most `w = min(beam_width, num_actions^(horizon - 1))` nodes per root (no depth
/// can hold more distinct children than that). Per root the estimate counts the beam's latents
/// and the rolled latents of the next beam (`2 w latent_len` floats), one depth's (node, action)
/// pairs with their feasibilities and ranking entries (`w num_actions` x 32 bytes), the nodes kept
/// over all depths (`horizon w` x 20 bytes) and, with `dedupe`, their feasibility signatures;
/// shared by all roots, one model batch's inputs (latents, masks, tokens) and one transition
/// call's output. What the model allocates inside a call (its activations) is not counted: keep
/// `max_batch` and `transition_batch` modest for large graphs.
pub fn estimate_memory(
    config: &SearchConfig,
    roots: usize,
    num_actions: usize,
    latent_len: usize,
    mask_len: usize,
    tokens: usize,
) -> f64 {
    let a = num_actions.max(1) as f64;
    let exponent = config.horizon.saturating_sub(1).min(i32::MAX as usize) as i32;
    let w = (config.beam_width as f64).min(a.powi(exponent)).max(1.0);
    let (l, h, n) = (latent_len as f64, config.horizon as f64, roots as f64);
    let latents = 2.0 * w * l * 4.0;
    let pairs = w * a * 32.0;
    let nodes = h * w * 20.0;
    let signatures = if config.dedupe {
        h * w * (8.0 * (a / 64.0).ceil() + 64.0)
    } else {
        0.0
    };
    let per_root = latents + pairs + nodes + signatures;
    let batch = (config.max_batch.max(config.transition_batch) as f64).min(n * w * a);
    let batch_inputs = batch * (l * 4.0 + mask_len as f64 + tokens as f64 * 8.0);
    let transition_output = (config.transition_batch as f64).min(n * w) * l * 4.0;
    n * per_root + batch_inputs + transition_output
}

/// Refuse a search whose [`estimate_memory`] exceeds `config.memory_budget_mb`, with the figure.
fn check_memory(
    config: &SearchConfig,
    roots: usize,
    num_actions: usize,
    latent_len: usize,
    mask_len: usize,
    tokens: usize,
) -> Result<()> {
    let bytes = estimate_memory(config, roots, num_actions, latent_len, mask_len, tokens);
    let mib = bytes / (1024.0 * 1024.0);
    if mib > config.memory_budget_mb as f64 {
        return Err(Error::Input(format!(
            "this search would need about {} (beam_width {} x {num_actions} actions x latents of \
             {latent_len} values, horizon {}, {roots} root{}), over the memory budget of {} MiB; \
             lower beam_width, horizon or the number of roots, or raise memory_budget_mb",
            if mib >= 1024.0 {
                format!("{:.1} GiB", mib / 1024.0)
            } else {
                format!("{mib:.0} MiB")
            },
            config.beam_width,
            config.horizon,
            if roots == 1 { "" } else { "s" },
            config.memory_budget_mb
        )));
    }
    Ok(())
}
