//! No build steps. The script exists for its build-dependency (Cargo.toml):
//! it turns on syn's `full` and `extra-traits` for the proc-macro crates of
//! every build, as PyO3's macros need, so `cargo build` and the Python
//! package's `maturin build` compile serde, polars, dfdx and the rest once
//! between them instead of twice (measured: without it, the wheel's build
//! recompiled every crate from syn up).
fn main() {
    println!("cargo:rerun-if-changed=build.rs");
}
