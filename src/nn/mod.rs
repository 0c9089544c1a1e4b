//! Networks with widths chosen at run time, their backward passes, and
//! what training them needs.
//!
//! dfdx's `nn` layers fix their widths at compile time, but datasets come in
//! many observation/action sizes, so this module builds MLPs from runtime
//! shapes (`Tensor<(usize, usize), f32, Cpu>`) and dfdx's tape. It is the only
//! module that names dfdx types: the rest of the crate sees [`Mlp`],
//! [`Adam`], [`Graph`] and plain `f32` slices.
//!
//! Weights are stored as `[out, in]`, like `torch.nn.Linear`, so checkpoints
//! load in PyTorch unchanged. Dropout (MC dropout) multiplies by a mask
//! hashed from a per-pass key and each element's position ([`mask`])
//! instead of dfdx's per-element ChaCha draw, so the AVX-512 kernel can
//! apply it as it stores each tile; a mask keeps an element with
//! probability `1 − p` and scales kept elements by `1/(1 − p)`.
//!
//! Files: [`spec`] (shapes, passes and the gradients a backward pass
//! makes), [`mlp`] (the network and its fast forward and backward passes),
//! [`params`] (its parameter list and checkpoint names), [`norm`] (LayerNorm),
//! [`dfdx`] (dfdx's tensor ops and tape for the same network, the reference
//! path, and [`Graph`] losses; the only folder that names dfdx),
//! [`matmul`] (the one multiply every layer calls, dispatched to [`sgemm`]
//! or the `gemm` crate), [`sgemm`] (the AVX-512 multiply, its fused
//! bias/ReLU/dropout epilogue and its start-up tuning), [`cpu`] (which
//! vector instructions the CPU has), [`peak`] (the cores' measured FMA
//! peak), [`mask`] (MC-dropout masks), [`rng`] (the generator of noise and
//! mask keys), [`backend`] (fast path or dfdx, per process or thread),
//! [`rows`] (row-block helpers), [`adam`] and [`safetensors`] (checkpoints
//! named as PyTorch names them).

pub mod adam;
pub mod backend;
pub mod cpu;
pub mod dfdx;
pub mod mask;
pub mod matmul;
pub mod mlp;
pub mod norm;
pub mod params;
pub mod peak;
pub mod rng;
pub mod rows;
pub mod safetensors;
#[cfg(target_arch = "x86_64")]
pub mod sgemm;
pub mod spec;

pub use adam::Adam;
pub use backend::{backend, set_thread_backend, with_backend, Backend};
pub use dfdx::{matmul_gflops, GradientSet, Graph};
pub use matmul::{join, macs_done, serial};
pub use mlp::{Mlp, Repeat};
pub use rng::{split_key, MaskRng};
pub use rows::{concat_rows, repeat_each};
pub use safetensors::Checkpoint;
pub use spec::{add_grads, Activation, MlpSpec, Needs, Pass, Vjp};
