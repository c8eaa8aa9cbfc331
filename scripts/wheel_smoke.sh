#!/usr/bin/env bash
# CI step (issue 16 "Installs anywhere"): build the wheel, install it non-editable with the core
# dependencies only (no extras, so no torch) into a temporary virtual environment, and run
# `ecorust assess --profile smoke` (the default dataset: the embedded real city salt-lake-city)
# and a short `ecorust simulate` on it from a temporary directory, where neither the checkout nor
# ../shared can be reached. Prints the time of each phase and the size of the core install.
#
# The core dependencies' wheels are kept in a wheelhouse (default ~/.cache/ecorust/wheelhouse,
# override with ECORUST_WHEELHOUSE) so a rerun on the same machine installs with --no-index;
# PyPI is asked only for what the wheelhouse lacks.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
venv=${ECORUST_VENV:-"$root/.venv"}
python=${PYTHON:-python3}
wheelhouse=${ECORUST_WHEELHOUSE:-"${XDG_CACHE_HOME:-$HOME/.cache}/ecorust/wheelhouse"}
work=$(mktemp -d "${TMPDIR:-/tmp}/ecorust-wheel.XXXXXX")
trap 'rm -rf "$work"' EXIT
mkdir -p "$wheelhouse" "$work/run"
phase_start=$SECONDS
phase() { echo "wheel-smoke: $1 took $((SECONDS - phase_start)) s"; phase_start=$SECONDS; }

# 1. Build (reuses target/ of maturin develop: only the extension is relinked).
VIRTUAL_ENV="$venv" PATH="$venv/bin:$PATH" "$venv/bin/maturin" build --release --quiet --out "$work/dist" >/dev/null
wheel=$(ls "$work"/dist/ecorust-*.whl)
echo "wheel-smoke: built $(basename "$wheel") ($(du -k "$wheel" | cut -f1) KiB)"
phase "build"

# 2. A fresh venv with the core only.
"$python" -m venv "$work/venv"
pip=("$work/venv/bin/python" -m pip --quiet)
if ! "${pip[@]}" install --no-compile --no-index --find-links "$wheelhouse" "$wheel" 2>/dev/null; then
    echo "wheel-smoke: filling the wheelhouse $wheelhouse from PyPI"
    "${pip[@]}" download --dest "$wheelhouse" "$wheel"
    rm -f "$wheelhouse"/ecorust-*.whl
    "${pip[@]}" install --no-compile --no-index --find-links "$wheelhouse" "$wheel"
fi
phase "install (core only)"
"$work/venv/bin/python" - "$work/venv" <<'PY'
import importlib.util, pathlib, sys
import ecorust, ecorust.datasets
venv = pathlib.Path(sys.argv[1]).resolve()
where = pathlib.Path(ecorust.__file__).resolve()
if venv not in where.parents:
    sys.exit(f"wheel-smoke: ecorust was imported from {where}, not from the wheel install in {venv}")
present = [name for name in ("torch", "pettingzoo", "gymnasium", "osmium", "rasterio", "numpyro", "ray", "pandas", "neuralmoves")
           if importlib.util.find_spec(name) is not None]
if present:
    sys.exit(f"wheel-smoke: the core install pulled in {present}")
print(f"wheel-smoke: ecorust {ecorust.__version__} from {where.parent}; data in {ecorust.datasets.data_dir()}")
PY
echo "wheel-smoke: core install size $(du -sm "$work/venv" | cut -f1) MiB"

# 3. Run from a directory that is neither the checkout nor beside ../shared.
cd "$work/run"
env -u ECORUST_INTERSECTIONZOO -u ECORUST_DATA_DIR -u ECORUST_POLICIES \
    "$work/venv/bin/ecorust" assess --profile smoke --output out >assess.log 2>&1 || { tail -40 assess.log; exit 1; }
test -s out/report.html || { echo "wheel-smoke: no out/report.html" >&2; exit 1; }
"$work/venv/bin/python" -c "import json, sys; sys.exit(json.load(open('out/summary.json')).get('dataset_origin') != 'real')" \
    || { tail -20 assess.log; echo "wheel-smoke: out/summary.json does not say the default city is real" >&2; exit 1; }
phase "ecorust assess --profile smoke"
env -u ECORUST_INTERSECTIONZOO -u ECORUST_DATA_DIR -u ECORUST_POLICIES \
    "$work/venv/bin/ecorust" simulate --dataset salt-lake-city --intersection 2 --controller glosa \
    --penetration 0.5 --seeds 1 --horizon 200 --workers 1 --output sim >simulate.log 2>&1 || { tail -40 simulate.log; exit 1; }
test -s sim/metrics.parquet || { echo "wheel-smoke: no sim/metrics.parquet" >&2; exit 1; }
phase "ecorust simulate --dataset salt-lake-city"
echo "wheel-smoke: ok"
