//! The integration suite: one test binary, one module per part of the system.

mod augment;
mod checkpoint;
mod cli;
mod convert;
mod data;
mod experiment;
mod gym;
mod fuzz_regressions;
mod learners;
mod mountain_car;
mod nn;
mod offline;
mod pendulum;
mod pipeline;
mod resume;
mod store;
mod support;
