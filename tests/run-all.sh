#!/usr/bin/env bash
# The single test command (README, .ci/run): installs what the build and the harness need, builds the
# workspace, packages the FMUs, runs every Rust test and the Python harness (fmpy, scipy, myokit, ...).
# Usage: tests/run-all.sh            (from anywhere; exits non-zero on the first failing stage)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
export CARGO_TERM_COLOR=${CARGO_TERM_COLOR:-never}

# 1. System packages: SUNDIALS for myokit (the cell-model references), gcc for the C test FMU and
#    the master's logger trampoline (the build needs no libclang: master/src/fmi2_sys.rs), Slurm for
#    the study test.
NEED=""
ldconfig -p 2>/dev/null | grep -q 'libsundials_cvodes' || NEED="$NEED libsundials-dev"
command -v gcc >/dev/null || NEED="$NEED gcc"
# slurm-wlm + munge: master/tests/study_slurm.rs starts a one-node Slurm cluster for `cosim study --slurm`.
[ -x /usr/sbin/slurmctld ] || command -v slurmctld >/dev/null || NEED="$NEED slurm-wlm"
[ -x /usr/sbin/munged ] || command -v munged >/dev/null || NEED="$NEED munge"
if [ -n "$NEED" ]; then
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    $SUDO apt-get update -qq && $SUDO apt-get install -y -qq --no-install-recommends $NEED >/dev/null
fi

# 2. Python harness in a venv under target/.
VENV="$ROOT/target/venv"
if [ ! -x "$VENV/bin/python" ]; then python3 -m venv "$VENV"; fi
"$VENV/bin/pip" install -q --disable-pip-version-check -r tests/python/requirements.txt

# 3. Build everything (release: the numerical tests are written for optimised code) and package every
#    FMU crate of the workspace into target/fmu/ (`cosim package`).
cargo build --release --workspace --all-targets
"${CARGO_TARGET_DIR:-target}/release/cosim" package

# 4. Rust tests, then the Python harness.
cargo test --release --workspace
cd tests/python
"$VENV/bin/python" -m pytest -q -p no:cacheprovider .
