//! The dfdx path: the same network through dfdx's tensor ops and tape (the
//! reference the fast path is tested against, `UADA_NN_BACKEND=dfdx`), and
//! [`Graph`] values whose losses backpropagate on dfdx's tape. This folder
//! is the only place that names dfdx: the rest of the crate sees
//! [`Mlp`](super::Mlp), [`Graph`], [`GradientSet`] and plain `f32` slices.
//!
//! Files: [`tensors`] (parameters on dfdx's device, graphs, gradients) and
//! [`net`] (the network's forward and backward passes on them).

pub mod net;
pub mod tensors;

pub use tensors::{matmul_gflops, DfdxParams, GradientSet, Graph};
