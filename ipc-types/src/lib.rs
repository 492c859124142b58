//! What every conemap process agrees on: fixed capacities now, and the
//! `#[repr(C)]` zero-copy payloads and service names once the live pipeline
//! exists. Keeping the capacities here means a dataset, a model and a service
//! can never disagree on how many anchor slots a bin has.

/// Anchor slots per bin, per episode and per model input (the paper's `N_max`).
///
/// Every fixed-size array that carries per-anchor data is this long; a
/// dataset may use fewer slots, never more.
pub const N_MAX_ANCHORS: usize = 12;

/// Most distinct anchor ids one 0.1 s bin may hold before the binner refuses
/// more (twice the slot count, so a burst of unknown ids cannot push out the
/// ones that own slots before slot assignment decides).
pub const MAX_ANCHORS_PER_BIN: usize = 2 * N_MAX_ANCHORS;
