//! parl-core: beam search over learned planning abstractions.
//!
//! An [`ActionSchema`] enumerates the abstract action space; a [`Model`] scores (latent, action)
//! pairs for feasibility and rolls latents forward; [`plan`] and [`plan_batch`] run the
//! min-feasibility beam search. With the `onnx` feature, [`onnx::OnnxModel`] runs a trained
//! bundle's graphs in ONNX Runtime; [`manifest::read_manifest`] reads and validates a bundle's
//! manifest.

pub mod error;
pub mod manifest;
pub mod model;
#[cfg(feature = "onnx")]
pub mod onnx;
pub mod schema;
pub mod search;
pub mod testing;

pub use error::{Error, Result};
pub use model::{Model, PairBatch, StateBatch};
pub use schema::{ActionSchema, GoalPattern};
pub use search::{
    DEFAULT_MEMORY_BUDGET_MB, Plan, Query, SearchConfig, Stats, estimate_memory, plan, plan_batch,
};
