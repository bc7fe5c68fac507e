#!/usr/bin/env bash
# Set up everything eye-orbit needs, from a fresh Debian 12 machine to a built ROS 2 package:
#   1. Debian packages (apt-get, as root; otherwise prints what to install and stops),
#   2. .venv/ with Python 3.11,
#   3. the pinned Python requirements + this repo as an editable install (.venv/bin/eye-orbit),
#   4. `colcon build` of the ament_python package eye_orbit_ros into build/ install/ log/.
# Idempotent: every step is skipped when its inputs did not change, so a re-run takes ~1 s.
#
# Environment knobs:
#   PYTHON=/path/to/python3.11   interpreter for the venv (default: python3.11 on PATH)
#   EYE_ORBIT_SKIP_APT=1         do not check/install Debian packages (non-Debian systems)
#   EYE_ORBIT_FORCE=1            redo every step
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
VENV="$ROOT/.venv"
VPY="$VENV/bin/python"
FORCE="${EYE_ORBIT_FORCE:-0}"

say() { printf '[setup] %s\n' "$*"; }
die() { printf '[setup] ERROR: %s\n' "$*" >&2; exit 1; }

# Debian packages, with the reason each is needed.
DEB_PACKAGES=(
    # scikit-sparse 0.4.16 has no wheel: pip compiles its Cython extension against CHOLMOD
    gcc libc6-dev libsuitesparse-dev
    # fast multithreaded BLAS/LAPACK behind CHOLMOD (else Debian's slow reference BLAS)
    libopenblas0-pthread
    # shared libraries that the gmsh wheel's libgmsh.so links against (readelf -d NEEDED)
    libglu1-mesa libgl1 libx11-6 libxext6 libxrender1 libxcursor1 libxfixes3 libxft2
    libxinerama1 libfontconfig1 libgomp1
)

# --------------------------------------------------------------------------------------
# 1. Debian packages
# --------------------------------------------------------------------------------------
step_apt() {
    if [[ "${EYE_ORBIT_SKIP_APT:-0}" == 1 ]]; then
        say "skipping Debian package check (EYE_ORBIT_SKIP_APT=1)"
        return
    fi
    if ! command -v dpkg-query >/dev/null 2>&1; then
        say "WARNING: not a Debian system (no dpkg-query); make sure the equivalents of these are installed:"
        say "  ${DEB_PACKAGES[*]}"
        return
    fi
    local missing=() pkg status
    for pkg in "${DEB_PACKAGES[@]}"; do
        status="$(dpkg-query -W -f='${db:Status-Abbrev}' "$pkg" 2>/dev/null || true)"
        [[ "$status" == ii* ]] || missing+=("$pkg")
    done
    if ((${#missing[@]} == 0)); then
        return
    fi
    if [[ "$(id -u)" -ne 0 ]]; then
        {
            echo "[setup] ERROR: missing Debian packages: ${missing[*]}"
            echo "[setup] install them with:"
            echo "    sudo apt-get update && sudo apt-get install -y --no-install-recommends ${missing[*]}"
            echo "[setup] then run this script again (or set EYE_ORBIT_SKIP_APT=1 to skip this check)."
        } >&2
        exit 1
    fi
    say "installing Debian packages: ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${missing[@]}"
}

# --------------------------------------------------------------------------------------
# 2. virtualenv
# --------------------------------------------------------------------------------------
step_venv() {
    if [[ -x "$VPY" ]] && "$VPY" -c 'import sys; assert sys.version_info[:2] == (3, 11)' 2>/dev/null; then
        :
    else
        local py="${PYTHON:-python3.11}"
        command -v "$py" >/dev/null 2>&1 \
            || die "Python 3.11 not found: no '$py' on PATH (install it, e.g. with pyenv, or set PYTHON=/path/to/python3.11)"
        "$py" -c 'import sys, venv; assert sys.version_info[:2] == (3, 11), sys.version' \
            || die "'$py' is not a working CPython 3.11 with the venv module"
        if [[ -e "$VENV" ]]; then
            say "$VENV exists but its python does not run as 3.11: recreating it"
            rm -rf "$VENV"
        fi
        say "creating $VENV with $(command -v "$py") ($("$py" -c 'import sys; print(sys.version.split()[0])'))"
        "$py" -m venv "$VENV"
    fi
}

# colcon (run with --base-paths at the repo root) must not crawl into these.
ensure_colcon_ignore() {
    local d
    for d in "$VENV" "$ROOT/build" "$ROOT/install" "$ROOT/log"; do
        mkdir -p "$d"
        [[ -e "$d/COLCON_IGNORE" ]] || : > "$d/COLCON_IGNORE"
    done
}

# --------------------------------------------------------------------------------------
# 3. Python requirements and editable install
# --------------------------------------------------------------------------------------
hash_of() { cat "$@" | sha256sum | cut -d' ' -f1; }

# pip, minus the "Location 'file:///...' is ignored" lines that a pip config naming absent
# local indexes prints for every package (the exit status stays pip's: pipefail)
vpip() {
    "$VPY" -m pip --disable-pip-version-check "$@" 2>&1 \
        | { grep -v "^WARNING: Location 'file:.*' is ignored" || true; }
}

step_requirements() {
    local stamp="$VENV/.requirements.sha256" want
    want="$(hash_of requirements.txt)"
    if [[ "$FORCE" != 1 && -f "$stamp" && "$(cat "$stamp")" == "$want" ]]; then
        return
    fi
    say "installing Python requirements (requirements.txt changed or first run)"
    # pip/setuptools/wheel first, at their pinned versions, then everything.
    local tools
    tools="$(grep -E '^(pip|setuptools|wheel)==' requirements.txt | tr '\n' ' ')"
    # shellcheck disable=SC2086
    vpip install -q $tools
    vpip install -q -r requirements.txt
    echo "$want" > "$stamp"
}

step_editable() {
    local stamp="$VENV/.editable.sha256" want finder
    want="$(printf '%s\n' "$ROOT" | cat - setup.py setup.cfg pyproject.toml | sha256sum | cut -d' ' -f1)"
    # the PEP 660 editable install leaves a .pth (and a finder module pointing at this repo)
    finder="$(ls "$VENV"/lib/python3.11/site-packages/__editable__.eye_orbit_ros-*.pth 2>/dev/null | head -1 || true)"
    if [[ "$FORCE" != 1 && -f "$stamp" && "$(cat "$stamp")" == "$want" && -n "$finder" \
          && -x "$VENV/bin/eye-orbit" ]]; then
        return
    fi
    [[ -f eye_orbit_core/__init__.py ]] || die "eye_orbit_core/ is missing: nothing to install"
    say "installing this repo in editable mode (pip install -e .)"
    # --no-build-isolation: build with the venv's pinned setuptools, no download.
    vpip install -q --no-deps --no-build-isolation -e .
    [[ -x "$VENV/bin/eye-orbit" ]] || die "pip install -e . did not create $VENV/bin/eye-orbit"
    echo "$want" > "$stamp"
}

# --------------------------------------------------------------------------------------
# 4. colcon build of the ament_python package
# --------------------------------------------------------------------------------------
COLCON_INPUTS=(package.xml setup.py setup.cfg pyproject.toml resource config launch eye_orbit_core eye_orbit_ros)
INSTALLED_EXE="$ROOT/install/eye_orbit_ros/lib/eye_orbit_ros/eye-orbit"

colcon_input_files() {
    local existing=() p
    for p in "${COLCON_INPUTS[@]}"; do [[ -e "$p" ]] && existing+=("$p"); done
    if git -C "$ROOT" rev-parse --is-inside-work-tree >/dev/null 2>&1; then
        # tracked and untracked-but-not-ignored files
        git -C "$ROOT" ls-files -co --exclude-standard -- "${existing[@]}"
    else
        find "${existing[@]}" -type f ! -path '*/__pycache__/*' ! -name '*.pyc' ! -path '*.egg-info/*'
    fi | LC_ALL=C sort -u
}

step_colcon() {
    local stamp="$ROOT/build/.eye_orbit_colcon.stamp" files list_hash f newer=""
    files="$(colcon_input_files)"
    list_hash="$(printf '%s\n' "$files" | sha256sum | cut -d' ' -f1)"
    if [[ "$FORCE" != 1 && -f "$stamp" && -x "$INSTALLED_EXE" && "$(cat "$stamp")" == "$list_hash" ]]; then
        while IFS= read -r f; do
            if [[ -n "$f" && "$f" -nt "$stamp" ]]; then newer="$f"; break; fi
        done <<< "$files"
        [[ -z "$newer" ]] && return
        say "colcon build: $newer changed"
    else
        say "colcon build (first build, or the package's file list changed)"
    fi
    # the stamp gets the build's start time, so a file edited during the build triggers the next one
    local started="$stamp.started"
    mkdir -p "$ROOT/build" && : > "$started"
    # ament_python with --symlink-install works here (setuptools develop); the build links the
    # sources, so editing a .py needs no rebuild even though this script rebuilds anyway (~2 s).
    if ! "$VENV/bin/colcon" --log-base "$ROOT/log" build \
        --base-paths "$ROOT" --build-base "$ROOT/build" --install-base "$ROOT/install" \
        --symlink-install --packages-select eye_orbit_ros \
        --event-handlers console_start_end- console_stderr- summary- status- terminal_title- desktop_notification-; then
        cat "$ROOT/log/latest_build/eye_orbit_ros/stdout_stderr.log" >&2 2>/dev/null || true
        die "colcon build failed (log: $ROOT/log/latest_build/)"
    fi
    [[ -x "$INSTALLED_EXE" ]] || die "colcon build did not create $INSTALLED_EXE"
    local shebang
    shebang="$(head -1 "$INSTALLED_EXE")"
    [[ "$shebang" == "#!$VENV/bin/python"* ]] \
        || die "$INSTALLED_EXE has shebang '$shebang', expected the venv's python ($VENV/bin/python)"
    ensure_colcon_ignore
    echo "$list_hash" > "$stamp"
    touch -r "$started" "$stamp"
    rm -f "$started"
}

step_apt
step_venv
ensure_colcon_ignore
step_requirements
step_editable
step_colcon
say "ready: $VENV/bin/eye-orbit and $INSTALLED_EXE (for ros2 run: source install/setup.bash)"
