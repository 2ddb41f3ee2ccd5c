//! The model interface the search runs on: batched feasibility and transition over
//! (latent state, abstract action) pairs.

use crate::error::Result;

/// `n` (latent, action) pairs, flattened row-major.
#[derive(Debug, Clone, Copy)]
pub struct PairBatch<'a> {
    /// `n * latent_len` latent values.
    pub latents: &'a [f32],
    /// `n * mask_len` object-mask values (empty for models without an object mask).
    pub masks: &'a [bool],
    /// `n * K` action token ids.
    pub actions: &'a [i64],
    /// Number of pairs.
    pub n: usize,
}

/// `n` latent states (with their object masks), flattened row-major.
#[derive(Debug, Clone, Copy)]
pub struct StateBatch<'a> {
    /// `n * latent_len` latent values.
    pub latents: &'a [f32],
    /// `n * mask_len` object-mask values (empty for models without an object mask).
    pub masks: &'a [bool],
    /// Number of states.
    pub n: usize,
}

/// A learned (or rule-based) abstract model. Implementations must be deterministic: the same
/// pairs give the same outputs, whatever the batch they arrive in.
pub trait Model: Send + Sync {
    /// Values per latent state.
    fn latent_len(&self) -> usize;
    /// Values per object mask (0 when the model takes none).
    fn mask_len(&self) -> usize {
        0
    }
    /// Feasibility of each pair, a probability in `[0, 1]`; `n` values.
    fn feasibility(&self, batch: &PairBatch<'_>) -> Result<Vec<f32>>;
    /// The latent state after each pair's action; `n * latent_len` values.
    fn transition(&self, batch: &PairBatch<'_>) -> Result<Vec<f32>>;
    /// Whether [`Model::feasibility_all`] is available: then the search scores every action of
    /// a beam node in one row instead of pair by pair.
    fn scores_all_actions(&self) -> bool {
        false
    }
    /// Feasibility of every action (in the schema's order, the search's token table) in each
    /// state: `n * num_actions` values, equal to [`Model::feasibility`] on each pair.
    fn feasibility_all(&self, batch: &StateBatch<'_>) -> Result<Vec<f32>> {
        let _ = batch;
        Err(crate::error::Error::Model(
            "this model scores (state, action) pairs only".into(),
        ))
    }
}
