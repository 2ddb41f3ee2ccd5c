//! Test doubles: models whose optimal plans are known, and a near-zero-cost model for measuring
//! the search's own overhead. Used by the crate's tests and benches.

use crate::error::{Error, Result};
use crate::model::{Model, PairBatch};
use crate::schema::ActionSchema;

/// The BabyAI-shaped schema: 6 colours; `(pick-up colour key|ball|box)` and
/// `(open colour door)`, 24 actions.
pub fn babyai_schema() -> ActionSchema {
    let colors = r#"["red","green","blue","purple","yellow","grey"]"#;
    ActionSchema::from_json(&format!(
        r#"{{"vocabulary":["<pad>","pick-up","open","red","green","blue","purple","yellow","grey","key","ball","box","door"],
        "categories":[{{"name":"color","values":{colors}}},{{"name":"type","values":["key","ball","box","door"]}}],
        "verbs":[{{"name":"pick-up","slots":[[{{"category":"color","values":{colors}}},{{"category":"type","values":["key","ball","box"]}}]]}},
                 {{"name":"open","slots":[[{{"category":"color","values":{colors}}},{{"category":"type","values":["door"]}}]]}}],
        "max_tokens":4}}"#
    ))
    .expect("the built-in BabyAI schema is valid")
}

/// The Kitchen-shaped schema: 6 colours x 6 types x 5 locations for `pick` and `place`, 360
/// actions.
pub fn kitchen_schema() -> ActionSchema {
    let colors = r#"["red","green","blue","yellow","grey","brown"]"#;
    let types = r#"["bowl","mug","pan","medicine-bottle","water-bottle","food"]"#;
    let locs = r#"["left-counter","right-counter","top-shelf","sink","cabinet"]"#;
    let slots = format!(
        r#"[[{{"category":"color","values":{colors}}},{{"category":"type","values":{types}}}],[{{"category":"location","values":{locs}}}]]"#
    );
    ActionSchema::from_json(&format!(
        r#"{{"vocabulary":["<pad>","pick","place","red","green","blue","yellow","grey","brown","bowl","mug","pan","medicine-bottle","water-bottle","food","left-counter","right-counter","top-shelf","sink","cabinet"],
        "categories":[{{"name":"color","values":{colors}}},{{"name":"type","values":{types}}},{{"name":"location","values":{locs}}}],
        "verbs":[{{"name":"pick","slots":{slots}}},{{"name":"place","slots":{slots}}}],
        "max_tokens":4}}"#
    ))
    .expect("the built-in Kitchen schema is valid")
}

/// A symbolic key/door chain on the BabyAI schema. Door `i` (colour `i`) is locked and opens
/// with key `i`; key 0 lies in the agent's room and key `i > 0` behind door `i - 1`. The latent
/// holds one flag per colour for "key held" and one for "door open".
///
/// Feasibility of a possible key or door action is `0.9 - 0.01 * colour` (so lower-colour plans
/// score higher), of an impossible one `infeasible`. Picking up a ball or box of colour `c` is
/// possible whenever key `c` is, scores `distractor - 0.01 * colour` and changes nothing.
#[derive(Debug, Clone)]
pub struct KeyDoorChain {
    /// Number of doors in the chain (at most 6).
    pub doors: usize,
    /// Feasibility of an impossible action.
    pub infeasible: f32,
    /// Feasibility of picking up a ball or box of colour 0.
    pub distractor: f32,
}

const WORD_KEY: i64 = 9;
const WORD_DOOR: i64 = 12;
const FIRST_COLOR: i64 = 3;

impl KeyDoorChain {
    /// The root latent: nothing held, every door closed.
    pub fn root(&self) -> Vec<f32> {
        vec![0.0; 12]
    }

    fn possible(&self, latent: &[f32], action: &[i64]) -> bool {
        let c = (action[1] - FIRST_COLOR) as usize;
        let reachable = c == 0 || (c <= self.doors && latent[6 + c - 1] > 0.5);
        if action[2] == WORD_DOOR {
            c < self.doors && latent[c] > 0.5 && latent[6 + c] < 0.5
        } else {
            c < self.doors && reachable && (action[2] != WORD_KEY || latent[c] < 0.5)
        }
    }
}

impl Model for KeyDoorChain {
    fn latent_len(&self) -> usize {
        12
    }

    fn feasibility(&self, b: &PairBatch<'_>) -> Result<Vec<f32>> {
        Ok((0..b.n)
            .map(|i| {
                let (l, a) = (
                    &b.latents[i * 12..(i + 1) * 12],
                    &b.actions[i * 4..(i + 1) * 4],
                );
                let shade = 0.01 * (a[1] - FIRST_COLOR) as f32;
                if !self.possible(l, a) {
                    self.infeasible
                } else if a[2] == WORD_KEY || a[2] == WORD_DOOR {
                    0.9 - shade
                } else {
                    self.distractor - shade
                }
            })
            .collect())
    }

    fn transition(&self, b: &PairBatch<'_>) -> Result<Vec<f32>> {
        let mut out = b.latents[..b.n * 12].to_vec();
        for i in 0..b.n {
            let (l, a) = (
                &mut out[i * 12..(i + 1) * 12],
                &b.actions[i * 4..(i + 1) * 4],
            );
            let c = (a[1] - FIRST_COLOR) as usize;
            if self.possible(l, a) {
                match a[2] {
                    WORD_KEY => l[c] = 1.0,
                    WORD_DOOR => l[6 + c] = 1.0,
                    _ => {}
                }
            }
        }
        Ok(out)
    }
}

/// A model that costs next to nothing, for measuring the search's own overhead: feasibility is
/// a cheap hash of the action and the latent, the transition shifts the first latent value.
#[derive(Debug, Clone)]
pub struct ZeroCost {
    /// Values per latent.
    pub latent_len: usize,
}

impl Model for ZeroCost {
    fn latent_len(&self) -> usize {
        self.latent_len
    }

    fn feasibility(&self, b: &PairBatch<'_>) -> Result<Vec<f32>> {
        let k = b.actions.len() / b.n.max(1);
        Ok((0..b.n)
            .map(|i| {
                let h = (b.actions[i * k + 1] as u64 * 2654435761)
                    ^ (b.actions[i * k + 2] as u64 * 40503)
                    ^ b.latents[i * self.latent_len].to_bits() as u64;
                ((h % 1000) as f32) / 1000.0
            })
            .collect())
    }

    fn transition(&self, b: &PairBatch<'_>) -> Result<Vec<f32>> {
        let k = b.actions.len() / b.n.max(1);
        let mut out = b.latents[..b.n * self.latent_len].to_vec();
        for i in 0..b.n {
            out[i * self.latent_len] += b.actions[i * k + 1] as f32 + 0.5;
        }
        Ok(out)
    }
}

/// A model that returns a fixed feasibility for every pair (NaN, out of range, ...), to test
/// the search's validation of model outputs.
#[derive(Debug, Clone)]
pub struct Constant {
    pub value: f32,
}

impl Model for Constant {
    fn latent_len(&self) -> usize {
        1
    }
    fn feasibility(&self, b: &PairBatch<'_>) -> Result<Vec<f32>> {
        Ok(vec![self.value; b.n])
    }
    fn transition(&self, b: &PairBatch<'_>) -> Result<Vec<f32>> {
        if b.latents.len() < b.n {
            return Err(Error::Model("short latent batch".into()));
        }
        Ok(b.latents[..b.n].to_vec())
    }
}

/// `inner` with the all-actions feasibility ([`Model::feasibility_all`]) computed pair by pair
/// over `token_table`, to test that the search's per-node path gives the per-pair plans.
#[derive(Debug, Clone)]
pub struct AllActions<M> {
    /// The wrapped model.
    pub inner: M,
    /// `[num_actions * K]` token ids, the table the search is given.
    pub token_table: Vec<i64>,
    /// Words per action.
    pub k: usize,
}

impl<M: Model> Model for AllActions<M> {
    fn latent_len(&self) -> usize {
        self.inner.latent_len()
    }
    fn mask_len(&self) -> usize {
        self.inner.mask_len()
    }
    fn feasibility(&self, b: &PairBatch<'_>) -> Result<Vec<f32>> {
        self.inner.feasibility(b)
    }
    fn transition(&self, b: &PairBatch<'_>) -> Result<Vec<f32>> {
        self.inner.transition(b)
    }
    fn scores_all_actions(&self) -> bool {
        true
    }
    fn feasibility_all(&self, b: &crate::model::StateBatch<'_>) -> Result<Vec<f32>> {
        let (ll, ml) = (self.latent_len(), self.mask_len());
        let a = self.token_table.len() / self.k;
        let mut latents = Vec::with_capacity(b.n * a * ll);
        let mut masks = Vec::with_capacity(b.n * a * ml);
        for i in 0..b.n {
            for _ in 0..a {
                latents.extend_from_slice(&b.latents[i * ll..(i + 1) * ll]);
                masks.extend_from_slice(&b.masks[i * ml..(i + 1) * ml]);
            }
        }
        let actions: Vec<i64> = (0..b.n)
            .flat_map(|_| self.token_table.iter().copied())
            .collect();
        self.inner.feasibility(&PairBatch {
            latents: &latents,
            masks: &masks,
            actions: &actions,
            n: b.n * a,
        })
    }
}
