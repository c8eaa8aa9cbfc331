#!/usr/bin/env bash
# Set up everything ecorust needs on a fresh machine: system libraries for libsumo, a virtual
# environment in .venv (override with ECORUST_VENV), Python dependencies from PyPI, and the Rust
# extension built in release mode (maturin develop). Idempotent: a second run only rebuilds
# what changed.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
venv=${ECORUST_VENV:-"$root/.venv"}
python=${PYTHON:-python3}

# libsumo links against libGL/X11 (SUMO's GUI libraries); Debian ships them as below.
need_apt=()
for lib in libGL.so.1 libX11.so.6 libXext.so.6 libXrender.so.1 libglib-2.0.so.0; do
    ldconfig -p 2>/dev/null | grep -q "$lib" || need_apt+=("$lib")
done
if [ ${#need_apt[@]} -gt 0 ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "bootstrap: installing system libraries for libsumo (${need_apt[*]})"
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libgl1 libx11-6 libxext6 libxrender1 libglib2.0-0 >/dev/null
    else
        echo "bootstrap: missing ${need_apt[*]}; install libgl1 libx11-6 libxext6 libxrender1 (needs root)" >&2
    fi
fi

# A C compiler: the Rust linker calls `cc`, and zstd-sys (the Parquet writer's zstd) compiles C.
if ! command -v cc >/dev/null; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "bootstrap: installing a C compiler (gcc)"
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq gcc libc6-dev >/dev/null
    else
        echo "bootstrap: no C compiler (cc) found; install gcc (needs root)" >&2
    fi
fi

if [ ! -x "$venv/bin/python" ]; then
    "$python" -m venv "$venv"
fi
pip=("$venv/bin/python" -m pip)

# Re-resolve dependencies only when pyproject.toml changed.
stamp="$venv/.ecorust-deps-$(sha256sum pyproject.toml | cut -c1-16)"
if [ ! -e "$stamp" ]; then
    # A full install takes about 8 GB in the environment (torch and its CUDA wheels: ~5 GB) and
    # 3 GB for the Rust build; pip's own message on a full disk names neither.
    free_kb=$(df -Pk "$(dirname "$venv")" 2>/dev/null | awk 'NR == 2 {print $4}')
    if [ -n "${free_kb:-}" ] && [ "$free_kb" -lt $((12 * 1024 * 1024)) ]; then
        echo "bootstrap: only $((free_kb / 1024 / 1024)) GB free on the disk of $venv; the install needs about 12 GB" \
             "(Python packages ~8 GB, Rust build ~3 GB). Free some space or set ECORUST_VENV to another disk." >&2
    fi
    echo "bootstrap: installing Python dependencies into $venv (torch from PyPI is a large download)"
    "${pip[@]}" install -q --upgrade pip maturin
    # Install the declared dependencies and every extra (the README's commands install
    # everything) without building the package itself; `ecorust[...]` entries (the `all` extra)
    # name the package's own extras, which are listed anyway.
    "$venv/bin/python" - <<'PY' > "$venv/.ecorust-requirements.txt"
import tomllib
project = tomllib.load(open("pyproject.toml", "rb"))["project"]
deps = list(project["dependencies"])
for extra in project.get("optional-dependencies", {}).values():
    deps += [dep for dep in extra if not dep.replace(" ", "").startswith("ecorust[")]
print("\n".join(deps))
PY
    "${pip[@]}" install -q -r "$venv/.ecorust-requirements.txt"
    # neuralmoves pins numpy<2, which its code does not need (it only reads .pt files and CSVs);
    # ecorust reads its installed model files, so it is installed without its pins.
    "${pip[@]}" install -q --no-deps "neuralmoves>=0.4"
    rm -f "$venv"/.ecorust-deps-*
    touch "$stamp"
fi

echo "bootstrap: building the Rust extension (maturin develop --release)"
VIRTUAL_ENV="$venv" PATH="$venv/bin:$PATH" "$venv/bin/maturin" develop --release --extras dev,ray
