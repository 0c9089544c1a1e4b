//! The integration suite: one test binary, one module per part of the system.

// Element-by-element checks read best as index loops over the expected values.
#![allow(clippy::needless_range_loop)]

mod augment;
mod checkpoint;
mod cli;
mod convert;
mod data;
mod docs;
mod experiment;
mod export;
mod folders;
mod fuzz_regressions;
mod gym;
mod learners;
mod mountain_car;
mod nn;
mod offline;
mod pendulum;
mod pipeline;
mod rebrac;
mod resume;
mod store;
mod support;
