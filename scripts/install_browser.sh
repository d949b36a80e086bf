#!/usr/bin/env bash
# Browser for the dashboard's end-to-end tests (tests/dashboard/test_dashboard_browser.py):
# Debian's chromium + chromium-driver from apt, and Playwright for Python in .venv, each only
# when missing. Playwright drives the system browser (executable_path=/usr/bin/chromium);
# `playwright install` is never run, so nothing is downloaded from outside the package registries.
set -euo pipefail
cd "$(dirname "$0")/.."

if [ ! -x /usr/bin/chromium ] || [ ! -x /usr/bin/chromedriver ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >/dev/null
    else
        echo "install_browser: chromium missing; run as root on Debian/Ubuntu:" >&2
        echo "  apt-get install -y chromium chromium-driver" >&2
        echo "  (the browser tests skip until /usr/bin/chromium exists)" >&2
    fi
fi

PY=.venv/bin/python
if [ ! -x "$PY" ]; then
    echo "install_browser: no .venv yet; run scripts/setup.sh first" >&2
    exit 1
fi
if ! "$PY" -c 'import playwright.sync_api' 2>/dev/null; then
    "$PY" -m pip install -q "playwright>=1.40"
fi
[ -x /usr/bin/chromium ] && /usr/bin/chromium --version 2>/dev/null | head -1 || true
"$PY" -c 'import importlib.metadata as m; print("playwright", m.version("playwright"))'
