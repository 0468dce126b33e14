#!/usr/bin/env bash
# What the end-to-end tests need beside cargo, on a Debian or Ubuntu host: socat (the CAN tests'
# pty links), openssl (the tunnel's TLS test makes its certificates) and DejaVu Sans (the plots' text) from the distribution, and the Python readers of
# tests/requirements.txt in a virtual environment, .venv-tests/, that the tests find first on
# PATH (the README's test command puts it there). Safe to run again: it installs what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

missing=()
command -v socat >/dev/null || missing+=(socat)
command -v openssl >/dev/null || missing+=(openssl)
[ -e /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf ] || [ -e /usr/share/fonts/dejavu/DejaVuSans.ttf ] \
    || missing+=(fonts-dejavu-core)
python3 -c 'import venv, ensurepip' 2>/dev/null || missing+=(python3-venv)
if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" -eq 0 ]; then
        sudo=()
    elif command -v sudo >/dev/null && sudo -n true 2>/dev/null; then
        sudo=(sudo)
    else
        echo "test-setup: the tests need ${missing[*]}: install them as root, then run this again:" >&2
        echo "  sudo apt-get update && sudo apt-get install -y ${missing[*]}" >&2
        exit 1
    fi
    # a new image's package lists are empty or stale
    "${sudo[@]}" apt-get update -q
    DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -q "${missing[@]}"
fi

venv=.venv-tests
if [ ! -x "$venv/bin/python3" ]; then
    python3 -m venv "$venv"
fi
# quiet when everything is there already
"$venv/bin/python3" -m pip install -q --disable-pip-version-check -r tests/requirements.txt
echo "test-setup: ready ($venv: $("$venv/bin/python3" --version))"
