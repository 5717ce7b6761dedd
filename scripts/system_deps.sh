#!/usr/bin/env bash
# Install the system parts the tests use, where this machine lets us: Debian's PostgreSQL server binaries
# (the store tests start a throw-away cluster of their own: tests/pg_helpers.py), Chromium and chromedriver
# (the HTML report rendered in a browser, `causalplan serve` clicked through with Selenium).
# Used by both scripts/test.sh (the README's test command) and .ci/run, so a newcomer's machine gets what CI
# gets. Where it cannot install (not root, no apt-get), it says so in one line per part and exits 0: the
# suite still runs, and its closing lines name each group of tests skipped and why.
#
#   bash scripts/system_deps.sh          install what is missing (a no-op when everything is there)
#   bash scripts/system_deps.sh --check  only say what is missing (exit 1 if anything is)
set -uo pipefail

have_postgres() { ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || command -v initdb >/dev/null 2>&1; }
have_chromium() {
  { command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1; } \
    && command -v chromedriver >/dev/null 2>&1
}

missing=()   # Debian packages to install
have_postgres || missing+=(postgresql)
have_chromium || missing+=(chromium chromium-driver)

if [ "${#missing[@]}" -eq 0 ]; then
  exit 0
fi
if [ "${1:-}" = "--check" ]; then
  echo "system parts missing: ${missing[*]} (install: bash scripts/system_deps.sh, as root on Debian/Ubuntu)"
  exit 1
fi

why=""
if [ "$(id -u)" -ne 0 ]; then
  why="not root (run: sudo bash scripts/system_deps.sh)"
elif ! command -v apt-get >/dev/null 2>&1; then
  why="no apt-get on this machine (install them with its package manager)"
fi

if [ -z "$why" ]; then
  # Debian's postgresql package would create and start a cluster of its own; the tests need only the binaries.
  if [[ " ${missing[*]} " == *" postgresql "* ]] && [ ! -e /etc/postgresql-common/createcluster.conf ]; then
    mkdir -p /etc/postgresql-common && echo "create_main_cluster = false" >/etc/postgresql-common/createcluster.conf
  fi
  echo "installing system parts for the tests: ${missing[*]} (apt-get)"
  log="$(mktemp)"
  if (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}") >"$log" 2>&1; then
    rm -f "$log"
  else
    why="apt-get install failed ($(tail -1 "$log"))"
    rm -f "$log"
  fi
fi

if ! have_postgres; then
  echo "system parts: no PostgreSQL server binaries (initdb) — ${why:-not found after install}; the PostgreSQL store tests will be skipped (Debian: apt-get install postgresql)"
fi
if ! have_chromium; then
  echo "system parts: no chromium / chromedriver — ${why:-not found after install}; the browser tests will be skipped (Debian: apt-get install chromium chromium-driver)"
fi
exit 0
