#!/usr/bin/env bash
# gazelink's one set-up script:  ./run.sh demo [options]   |   ./run.sh test [pytest options]
# Creates .venv (Python >= 3.11), installs gazelink with its test extra, makes sure Mesa's
# EGL/GL libraries are present for headless rendering, then runs the demo or the tests.
set -euo pipefail
cd "$(dirname "$0")"

die() { echo "run.sh: $*" >&2; exit 1; }

find_python() {
  # stderr discarded: a pyenv shim for a version it does not have complains on every probe
  for py in python3.13 python3.12 python3.11 python3; do
    if command -v "$py" >/dev/null 2>&1 && "$py" -c 'import sys; sys.exit(sys.version_info < (3, 11))' >/dev/null 2>&1; then
      echo "$py"; return 0
    fi
  done
  return 1
}

have_mesa() {
  # libEGL/libGL (glvnd) plus Mesa's EGL vendor library and software rasteriser
  ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1' &&
  ldconfig -p 2>/dev/null | grep -q 'libGL.so.1' &&
  ldconfig -p 2>/dev/null | grep -q 'libEGL_mesa.so.0' &&
  compgen -G '/usr/lib/*/dri/swrast_dri.so' >/dev/null || compgen -G '/usr/lib*/dri/swrast_dri.so' >/dev/null
}

ensure_mesa() {
  have_mesa && return 0
  local pkgs="libegl1 libgl1 libgl1-mesa-dri"
  if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    echo "run.sh: installing Mesa EGL for headless rendering: $pkgs"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $pkgs >/dev/null
  elif command -v apt-get >/dev/null 2>&1 && command -v sudo >/dev/null 2>&1; then
    echo "run.sh: installing Mesa EGL for headless rendering (sudo): $pkgs"
    sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $pkgs >/dev/null
  else
    die "headless OpenGL needs Mesa's EGL. Install it, e.g. on Debian/Ubuntu: sudo apt-get install $pkgs"
  fi
  have_mesa || die "Mesa's EGL is still missing after installing $pkgs"
}

ensure_test_display() {
  # Xvfb + xwd + xdotool let the tests open, screenshot and type into a real window, and
  # Chromium opens the report page in a real browser; without them those tests skip.
  local missing=""
  command -v Xvfb >/dev/null 2>&1 && command -v xwd >/dev/null 2>&1 && command -v xdotool >/dev/null 2>&1 ||
    missing="xvfb x11-apps xdotool"
  command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 ||
    command -v google-chrome >/dev/null 2>&1 || missing="$missing chromium"
  missing=${missing# }
  [ -z "$missing" ] && return 0
  if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    echo "run.sh: installing $missing for the window and browser tests"
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing >/dev/null; } ||
      echo "run.sh: could not install $missing; the tests that need them will be skipped" >&2
  else
    echo "run.sh: missing $missing (apt-get install $missing); the tests that need them will be skipped" >&2
  fi
}

pip_install() {
  # setuptools notes on every editable install of a package-dir layout that folders named like
  # the package may shadow it; that is this layout by design (pyproject.toml), so that note, and
  # only it, is silenced
  PYTHONWARNINGS="ignore:Editable installation:UserWarning" .venv/bin/python -m pip install -q "$@"
}

ensure_venv() {
  local py stamp want
  py=$(find_python) || die "gazelink needs Python >= 3.11 (none found on PATH)"
  [ -x .venv/bin/python ] || "$py" -m venv .venv || die "cannot create .venv (on Debian: apt-get install python3-venv)"
  stamp=.venv/.gazelink-installed
  want=$(cat pyproject.toml | sha256sum | cut -d' ' -f1)
  if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    echo "run.sh: installing gazelink and its dependencies into .venv"
    pip_install --upgrade pip
    pip_install -e ".[test,window]"
    # the fast inference backend is optional: without it the sender runs on onnxruntime
    pip_install -e ".[fast]" 2>/dev/null ||
      echo "run.sh: OpenVINO is not installable here; the sender will use onnxruntime (slower)" >&2
    echo "$want" > "$stamp"
  fi
}

lint() {
  # the house's lint and type check (pyproject's [tool.ruff] and [tool.mypy]) before the tests
  echo "run.sh: ruff check"
  .venv/bin/ruff check --quiet . || die "ruff found the problems above"
  echo "run.sh: mypy (tools/typecheck.py)"
  .venv/bin/python tools/typecheck.py || die "mypy found the problems above"
}

cmd=${1:-}
[ -n "$cmd" ] && shift || true
case "$cmd" in
  demo) ensure_mesa; ensure_venv; exec .venv/bin/gazelink demo "$@" ;;
  # two workers (pytest-xdist): most tests wait on subprocesses, sockets and real-time clips, so two
  # run in less wall time even on a 2-core machine (README, "Tests and benchmarks"); `-n 0` after
  # it runs in one process
  test) ensure_mesa; ensure_test_display; ensure_venv; lint; exec .venv/bin/python -m pytest -n 2 "$@" ;;
  setup) ensure_mesa; ensure_venv; echo "run.sh: ready (.venv/bin/gazelink)" ;;
  *) echo "usage: ./run.sh demo [gazelink demo options] | ./run.sh test [pytest options] | ./run.sh setup" >&2; exit 2 ;;
esac
