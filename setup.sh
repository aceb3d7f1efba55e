#!/usr/bin/env bash
# One-command set-up for coddyac's development and tests: `bash setup.sh [--with-browser]`.
#
# Installs what the tests use beside Rust (Debian 12):
#   - Debian packages libtinygltf-dev (tinygltf 2.7), draco (1.5.5), g++, fonts-dejavu-core (the
#     font of the `coddyac compare` charts); chromium only with
#     --with-browser or CODDYAC_BROWSER=1 (headless rendering tests). apt is skipped when all of
#     them are already installed.
#   - the pinned npm packages of tools/package-lock.json (Khronos glTF-Validator, gltfpack,
#     glTF-Transform, meshoptimizer, three.js, playwright-core) with `npm ci`, skipped when the
#     installed tree already matches the lock file.
#   - DracoPy and numpy (tools/requirements.txt, hash-pinned) in the venv tools/venv, for the
#     decoder benchmark's library-call Draco figure.
#   - the tinygltf checker, target/tools/tinygltf-check, from tests/tinygltf/check.cpp.
#   - the crate itself, `cargo build --release`.
# Idempotent: running it again only redoes what is missing or out of date.
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")"
ROOT=$(pwd)

usage() {
  echo "usage: bash setup.sh [--with-browser]"
  echo "  --with-browser   also install Debian's chromium (same as CODDYAC_BROWSER=1)"
}

WITH_BROWSER=${CODDYAC_BROWSER:-0}
for arg in "$@"; do
  case "$arg" in
    --with-browser) WITH_BROWSER=1 ;;
    -h | --help) usage; exit 0 ;;
    *) echo "setup.sh: unknown option '$arg'" >&2; usage >&2; exit 2 ;;
  esac
done

SETUP_START=$SECONDS
step_start=$SECONDS
step() {
  step_start=$SECONDS
  echo "== setup: $*"
}
step_done() {
  echo "   done in $((SECONDS - step_start)) s"
}

# --- Debian packages ------------------------------------------------------------------------
step "Debian packages"
packages=(libtinygltf-dev draco g++ fonts-dejavu-core)
if [[ "$WITH_BROWSER" == 1 ]]; then
  packages+=(chromium)
fi
missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed'; then
    missing+=("$p")
  fi
done
if ((${#missing[@]} == 0)); then
  echo "   already installed: ${packages[*]}"
else
  echo "   installing: ${missing[*]}"
  SUDO=()
  if [[ $(id -u) -ne 0 ]]; then
    if command -v sudo >/dev/null; then
      SUDO=(sudo)
    else
      echo "setup.sh: need root (or sudo) to install ${missing[*]}" >&2
      exit 1
    fi
  fi
  "${SUDO[@]}" apt-get update -q
  # No recommends: chromium alone would pull in hundreds of MB of desktop packages otherwise.
  DEBIAN_FRONTEND=noninteractive "${SUDO[@]}" apt-get install -y -q --no-install-recommends "${missing[@]}"
fi
if [[ "$WITH_BROWSER" == 1 ]]; then
  # Debian's launcher script prints a harmless shell warning on some machines: drop stderr.
  echo "   $(chromium --version 2>/dev/null)"
fi
step_done

# --- npm tools ------------------------------------------------------------------------------
step "npm packages (tools/)"
if ! command -v node >/dev/null || ! command -v npm >/dev/null; then
  echo "setup.sh: node and npm (Node.js >= 20) are required and not on PATH" >&2
  exit 1
fi
node_major=$(node -p 'process.versions.node.split(".")[0]')
if ((node_major < 20)); then
  echo "setup.sh: Node.js >= 20 required (found $(node --version)); Debian 12's nodejs is 18" >&2
  exit 1
fi
lock_sum=$(sha256sum tools/package-lock.json | cut -d' ' -f1)
stamp=tools/node_modules/.coddyac-lock-sha256
if [[ -f "$stamp" && "$(cat "$stamp")" == "$lock_sum" ]]; then
  echo "   up to date with tools/package-lock.json"
else
  (cd tools && npm ci --no-audit --no-fund --loglevel=error)
  echo "$lock_sum" >"$stamp"
fi
# A quick import proves the install is usable by the tests.
(cd tools && node --input-type=module -e \
  "import v from 'gltf-validator'; console.log('   gltf-validator ' + v.version())")
step_done

# --- Python venv (tools/venv): DracoPy for the decoder benchmark -------------------------------
step "Python packages (tools/venv)"
req_sum=$(sha256sum tools/requirements.txt | cut -d' ' -f1)
venv_stamp=tools/venv/.coddyac-requirements-sha256
if [[ -f "$venv_stamp" && "$(cat "$venv_stamp")" == "$req_sum" ]]; then
  echo "   up to date with tools/requirements.txt"
else
  rm -rf tools/venv
  python3 -m venv tools/venv
  tools/venv/bin/pip install -q --disable-pip-version-check --require-hashes --only-binary :all: -r tools/requirements.txt
  echo "$req_sum" >"$venv_stamp"
fi
echo "   $(tools/venv/bin/python -c 'import DracoPy, numpy; print("DracoPy", DracoPy.__version__ if hasattr(DracoPy, "__version__") else "2.2.0", "numpy", numpy.__version__)')"
step_done

# --- tinygltf checker -----------------------------------------------------------------------
step "tinygltf checker"
TARGET_DIR=${CARGO_TARGET_DIR:-target}
[[ "$TARGET_DIR" = /* ]] || TARGET_DIR="$ROOT/$TARGET_DIR"
checker="$TARGET_DIR/tools/tinygltf-check"
source_cpp=tests/tinygltf/check.cpp
if [[ -x "$checker" && "$checker" -nt "$source_cpp" ]]; then
  echo "   up to date: $checker"
else
  mkdir -p "$TARGET_DIR/tools"
  g++ -O2 -std=c++17 "$source_cpp" -o "$checker.tmp" -ltinygltf
  mv "$checker.tmp" "$checker"
  echo "   built $checker"
fi
step_done

# --- cargo-fuzz (the CI's fuzzing step, fuzz/) ----------------------------------------------
# Needs the nightly toolchain to run the targets; installing cargo-fuzz itself took 2 min 11 s
# on 2 cores (cargo install --locked, cargo-fuzz 0.13.2).
step "cargo-fuzz"
if cargo fuzz --version >/dev/null 2>&1; then
  echo "   already installed: $(cargo fuzz --version)"
else
  cargo install cargo-fuzz --locked
fi
if ! rustup toolchain list 2>/dev/null | grep -q '^nightly'; then
  rustup toolchain install nightly --profile minimal
fi
step_done

# --- the crate ------------------------------------------------------------------------------
step "cargo build --release"
cargo build --release
step_done

echo "== setup: finished in $((SECONDS - SETUP_START)) s"
