#!/usr/bin/env bash
# Set up EV-Shield on a fresh machine: .venv with Python 3.12, every pinned dependency,
# the project's packages (non-editable, so ament_python packages register in the ament
# index), and ANDES's one-time code generation. Idempotent: a second run only reinstalls
# what changed.
set -euo pipefail
cd "$(dirname "$0")"

PACKAGES=(offline_synthesis evshield_base grid_sim_node observer_node defender_node cms_ocpp_bridge evcs_sim attacker_node evshield)
VENV=.venv

find_python() {
    local c
    for c in "${PYTHON312:-}" "$(pyenv root 2>/dev/null)"/versions/3.12*/bin/python3.12 \
             "$(command -v python3.12 || true)"; do
        if [ -n "$c" ] && [ -x "$c" ] && "$c" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))'; then
            echo "$c"; return 0
        fi
    done
    echo "bootstrap: no Python 3.12 interpreter found (pyenv install 3.12, or set PYTHON312)" >&2
    return 1
}

if [ ! -x "$VENV/bin/python" ]; then
    py=$(find_python)
    echo "bootstrap: creating $VENV with $py"
    "$py" -m venv "$VENV"
fi

stamp() { cat requirements.txt constraints.txt | sha256sum | cut -c1-16; }
if [ "$(cat "$VENV/.deps-stamp" 2>/dev/null)" != "$(stamp)" ]; then
    echo "bootstrap: installing pinned dependencies (requirements.txt, constraints.txt)"
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check \
        -r requirements.txt -c constraints.txt
    stamp > "$VENV/.deps-stamp"
fi

for pkg in "${PACKAGES[@]}"; do
    [ -d "$pkg" ] || continue
    src=$(find "$pkg" -type f \( -name '*.py' -o -name '*.yaml' -o -name '*.xml' -o -name '*.cfg' \
          -o -name '*.toml' -o -name '*.xlsx' -o -name '*.npz' -o -name '*.json' -o -path "*/resource/*" \) \
          -not -path '*/__pycache__/*' -not -path '*/build/*' -not -path '*.egg-info*' | sort | xargs sha256sum | sha256sum | cut -c1-16)
    if [ "$(cat "$VENV/.stamp-$pkg" 2>/dev/null)" != "$src" ]; then
        echo "bootstrap: installing $pkg"
        "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps \
            --no-build-isolation --force-reinstall "./$pkg"
        rm -rf "$pkg/build" "$pkg"/*.egg-info
        echo "$src" > "$VENV/.stamp-$pkg"
    fi
done

# ANDES generates its model code into ~/.andes on first load (about 20 s), and numba compiles
# the models of the shipped cases into its cache beside it (about 60 s): pay both here once.
"$VENV/bin/python" - <<'PY'
from offline_synthesis.case_spec import PACKAGED
from offline_synthesis.grid import DEFAULT_CASE, compile_models
compile_models((*PACKAGED, DEFAULT_CASE.with_name("ieee39_static_exciters.xlsx")))
print("bootstrap: ANDES cases load, their models compiled; environment ready")
PY
