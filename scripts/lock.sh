#!/usr/bin/env bash
# Regenerate requirements/lock.txt: the newest versions pyproject.toml's ranges allow (with the
# test and docs extras), resolved once for every Python postcrash supports, with markers where a
# version differs by Python. uv comes from PyPI into a throwaway venv when it is not on the PATH.
set -euo pipefail
cd "$(dirname "$0")/.."
uv=$(command -v uv || true)
if [ -z "$uv" ]; then
    tool=$(mktemp -d)
    trap 'rm -rf "$tool"' EXIT
    python3 -m venv "$tool"
    "$tool/bin/pip" install --quiet uv
    uv=$tool/bin/uv
fi
# --python-version: the oldest supported, the lower bound of the universal resolution (uv would
# take the running interpreter's otherwise); --upgrade: ignore the old lock's pins.
"$uv" pip compile --universal --python-version 3.11 --upgrade --quiet \
    --custom-compile-command scripts/lock.sh pyproject.toml --extra test --extra docs \
    -o requirements/lock.txt
