# The versions CI tests with and the goldens (tests/data/) were recorded with: pip install -c constraints.txt ...
# Re-pin constraints.txt to what pip resolves today for the project and every extra, in a fresh
# virtual environment (torch first, as the README installs it). Run it on purpose, then the tests
# (`.venv/bin/pytest -q` and `-m learning`), and commit the new pins with what changed.
set -euo pipefail
cd "$(dirname "$0")/.."
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
python3 -m venv "$tmp/venv"
"$tmp/venv/bin/pip" install -q torch==2.13.0
"$tmp/venv/bin/pip" install -q -e ".[test,docs,ray,log,export]"
{
    echo "# The versions CI tests with and the goldens (tests/data/) were recorded with: pip install -c constraints.txt ..."
    echo "# Made by scripts/refresh-constraints.sh ($(date -u +%Y-%m-%d), Python $("$tmp/venv/bin/python" -c 'import platform; print(platform.python_version())'))."
    "$tmp/venv/bin/pip" freeze --exclude-editable | sed -E 's/^(torch==[^+]*)\+.*/\1/'
} > constraints.txt
echo "constraints.txt: $(grep -vc '^#' constraints.txt) pins"
