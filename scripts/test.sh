#!/usr/bin/env bash
# Set up a fresh virtual environment with rtdst and its test tools, then run the whole suite,
# one pytest worker per core (pytest-xdist). Extra arguments go to pytest (`-n 0`: one process).
# openseespy (the independent reference in tests) needs Debian's libblas3 and liblapack3.
set -euo pipefail
cd "$(dirname "$0")/.."
if command -v apt-get >/dev/null 2>&1 && ! ldconfig -p | grep -q liblapack.so.3; then
    if [ "$(id -u)" = 0 ]; then
        # At first boot something else often holds the apt lock for a while: wait for it.
        apt=(apt-get -o DPkg::Lock::Timeout=300 -qq)
        if ! { "${apt[@]}" update && "${apt[@]}" install -y libblas3 liblapack3 >/dev/null; }; then
            echo "error: could not install libblas3 liblapack3 with apt-get (see above);" \
                 "the OpenSees reference tests need them" >&2
            exit 1
        fi
    else
        echo "note: libblas3/liblapack3 missing; OpenSees reference tests will be skipped" >&2
    fi
fi
python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[test,docs]"
.venv/bin/ruff check src tests bench examples
# API reference from the docstrings (docs/api, mkdocs.yml): any warning fails the build
site=$(mktemp -d)
.venv/bin/mkdocs build --strict --quiet --site-dir "$site"
rm -rf "$site"
status=0
.venv/bin/python -m pytest -q -n auto --dist loadfile "$@" || status=$?
if [ "$status" = 5 ]; then
    echo "error: pytest collected no tests (exit 5); check the arguments: $*" >&2
fi
exit "$status"
