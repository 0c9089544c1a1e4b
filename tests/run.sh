#!/usr/bin/env bash
# The test command (README): makes the Python environments the Gymnasium
# bridge tests use, from PyPI, checks formatting (rustfmt), the house rules
# (tests/house.py: no import cycle, no over-long function or file) and lints
# (clippy, warnings are errors), then runs the whole suite with them required.
#
#   target/pyenv            gymnasium[mujoco] (the bridge's tests, benches)
#   target/pyenv-nomujoco   gymnasium alone (the "no MuJoCo" error case)
#   target/pyenv-uada       maturin, pyarrow, pytest, ray[data], tensorboard and
#                           minari[hdf5,arrow] (with h5py and gymnasium), rliable
#                           (with the arch and pandas it works with): the
#                           Python package (python/) is built there as a
#                           wheel, installed, and its tests run with pytest
#                           after cargo's (a local Ray cluster included)
#
# Both live under target/, so `cargo clean` removes them; they are reused
# when present. PYTHON names the interpreter that makes them (python3).
set -euo pipefail
cd "$(dirname "$0")/.."
python=${PYTHON:-python3}
gym_pin="gymnasium==1.4.0"
gym_mujoco_pin="gymnasium[mujoco]==1.4.0"
mujoco_pin="mujoco==4.0.1"
make_venv() { # dir check packages...
  local dir=$1 check=$2
  shift 2
  if ! "$dir/bin/python" -c "$check" 2>/dev/null; then
    rm -rf "$dir"
    "$python" -m venv "$dir"
    "$dir/bin/python" -m pip install --quiet --disable-pip-version-check "$@"
  fi
}
start=$(date +%s)
make_venv target/pyenv "import gymnasium, mujoco, imageio" "$gym_mujoco_pin" "$mujoco_pin"
make_venv target/pyenv-nomujoco "import gymnasium" "$gym_pin"
make_venv target/pyenv-uada "import maturin, pyarrow, pytest, ray.data, tensorboard, minari, h5py, rliable, tqdm, polars, nbclient, ipykernel, matplotlib, mypy" \
  "maturin==1.16.0" "pyarrow==26.0.1" "pytest==9.0.*" "ray[data]==2.61.0" "tensorboard==2.22.0" \
  "minari[hdf5,arrow]==0.5.4" "h5py==3.16.0" "rliable==1.2.0" "arch==7.2.0" "pandas==2.3.3" "$gym_pin" \
  "tqdm==4.67.1" "polars==2.2.0" "nbclient==0.11.0" "nbformat==5.11.1" "ipykernel==7.4.0" "matplotlib==3.11.2" \
  "mypy==2.5.0"
echo "tests/run.sh: Python environments ready in $(( $(date +%s) - start )) s"
export UADA_PYTHON="$PWD/target/pyenv/bin/python"
export UADA_PYTHON_NO_MUJOCO="$PWD/target/pyenv-nomujoco/bin/python"
export UADA_REQUIRE_GYMNASIUM=1
# The house style and lints, before anything runs (clippy checks in the
# release profile, so it shares the build scripts the release build compiled).
start=$(date +%s)
cargo fmt --check
# the learner files are declared by the registry's macro, which cargo fmt
# does not follow: every source file is also checked on its own
rustfmt --edition 2021 --check $(git ls-files 'src/*.rs' 'src/**/*.rs')
"$python" tests/house.py src   # no import cycle; functions ≤ 120 lines, files ≤ 500
cargo clippy --release --all-targets --quiet -- -D warnings
echo "tests/run.sh: rustfmt, house rules and clippy clean in $(( $(date +%s) - start )) s"
cargo test --release "$@"
case " $* " in *" --no-run "*) exit 0 ;; esac
# The Python package: the wheel in the release profile (sharing the build
# above), installed into its environment, then its tests against the CLI
# that cargo just built.
start=$(date +%s)
rm -rf target/wheels
target/pyenv-uada/bin/maturin build --release --quiet -m python/Cargo.toml -i target/pyenv-uada/bin/python -o target/wheels
target/pyenv-uada/bin/pip install --quiet --disable-pip-version-check --force-reinstall --no-deps target/wheels/uada-*.whl
echo "tests/run.sh: wheel built and installed in $(( $(date +%s) - start )) s"
UADA_BIN="$PWD/target/release/uada" target/pyenv-uada/bin/python -m pytest -q python/tests
# docs/python.md's examples, as doctests, against the installed package
target/pyenv-uada/bin/python -m pytest -q --doctest-glob='*.md' docs/python.md
# the package's docstring examples, as doctests, against the installed package
target/pyenv-uada/bin/python -m pytest -q --doctest-modules --pyargs uada.training uada.data
