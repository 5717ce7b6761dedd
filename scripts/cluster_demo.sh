#!/usr/bin/env bash
# docs/cluster.md's recipe played on one machine, end to end, and its counts printed:
#   a PostgreSQL server in a temp folder (unix socket only), a Ray cluster on loopback (in a private network
#   namespace), two drivers on one grid (one with --executor ray, one plain `experiment run`), the Ray driver
#   killed (kill -9) mid-run, the plain one finishing the grid, and a rerun that finds nothing left to play.
# Usage: bash scripts/cluster_demo.sh        (needs setup.sh dev and the postgres extra; PYTHON overrides .venv/bin/python)
# Nothing listens on a network address: PostgreSQL on a socket in the temp folder, Ray inside `unshare -n`.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
PY="${PYTHON:-$ROOT/.venv/bin/python}"
export PYTHONPATH="$ROOT/src${PYTHONPATH:+:$PYTHONPATH}" RAY_USAGE_STATS_ENABLED=0
unset RAY_ADDRESS

if [ "${1:-}" = "--inside" ]; then  # the Ray part, in private network and process namespaces (see below)
  shift
  WORK=$1 URL=$2 PGURL=$3
  ip link set lo up
  RAY_BIN="$(dirname "$PY")/ray"
  [ -x "$RAY_BIN" ] || RAY_BIN="$PY -m ray.scripts.scripts"
  # Ray >= 2.61 starts a head with token authentication only: a token of this demo, read by the head and both drivers
  export RAY_AUTH_TOKEN_PATH="$WORK/ray-token"
  "$PY" -c 'import secrets; print(secrets.token_hex(32))' >"$RAY_AUTH_TOKEN_PATH"
  $RAY_BIN start --head --port 6399 --num-cpus 2 --include-dashboard=false --disable-usage-stats >"$WORK/ray.log" 2>&1 \
    || { echo "error: ray start failed:" >&2; tail -5 "$WORK/ray.log" >&2; exit 1; }
  echo "demo: Ray head on 127.0.0.1:6399 (private network namespace: only lo)"
  run() { "$PY" -m causalplan experiment run "$WORK/grid.yaml" --store "$URL" --no-progress "$@"; }
  driver() { exec "$PY" -m causalplan experiment run "$WORK/grid.yaml" --store "$URL" --no-progress "$@"; }  # as `driver … &`: $! is its pid
  count() { psql "$PGURL" -tAc "SELECT count(*) FROM episodes" 2>/dev/null || echo 0; }
  until_stored() {  # until N episodes are stored (or driver A ended; at most 1200 polls)
    for _ in $(seq 1200); do
      [ "$(count)" -ge "$1" ] && return 0
      kill -0 "$A" 2>/dev/null || return 0
      sleep 0.05
    done
  }
  driver --executor ray --ray-address 127.0.0.1:6399 >"$WORK/a.out" 2>"$WORK/a.err" &
  A=$!
  until_stored 4
  driver --workers 1 >"$WORK/b.out" 2>"$WORK/b.err" &  # "the same experiment run on another machine"
  B=$!
  until_stored 10
  kill -9 "$A" 2>/dev/null || true
  wait "$A" 2>/dev/null || true
  echo "demo: driver A (--executor ray) killed with SIGKILL at $(count) stored episodes"
  "$PY" -m causalplan status "$URL" | sed 's/^/  | /'
  wait "$B" || { echo "error: driver B failed:"; cat "$WORK/b.err"; exit 1; }
  echo "demo: driver B (plain experiment run): $(head -1 "$WORK/b.out")"
  run --executor ray --ray-address 127.0.0.1:6399 >"$WORK/c.out" 2>"$WORK/c.err" || { cat "$WORK/c.err"; exit 1; }
  echo "demo: rerun of driver A: $(head -1 "$WORK/c.out")"
  exit 0  # the namespace's first process ends: the kernel ends every Ray process with it
fi

command -v initdb >/dev/null 2>&1 || PATH="$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -1):$PATH"
command -v initdb >/dev/null 2>&1 && command -v psql >/dev/null 2>&1 || { echo "error: the demo needs PostgreSQL's initdb, pg_ctl and psql (Debian: apt-get install postgresql)" >&2; exit 2; }
"$PY" -c 'import psycopg, ray' 2>/dev/null || { echo "error: the demo needs psycopg and ray: bash scripts/setup.sh dev, then pip install 'causalplan[postgres]'" >&2; exit 2; }
if unshare -n true 2>/dev/null; then CONFINE=(unshare -n -p -f --mount-proc)
elif unshare -r -n true 2>/dev/null; then CONFINE=(unshare -r -n -p -f --mount-proc)
else echo "error: the demo runs Ray in a private network namespace (unshare -n) and cannot make one here; Ray would listen on every interface" >&2; exit 2
fi

WORK=$(mktemp -d "${TMPDIR:-/tmp}/causalplan-cluster-demo.XXXXXX")
chmod 755 "$WORK"
PGDATA="$WORK/pg" PGSOCK="$WORK/sock" PGPORT=5439
mkdir -p "$PGDATA" "$PGSOCK"
AS=()
if [ "$(id -u)" = 0 ]; then  # initdb refuses root: the server runs as the postgres user
  id postgres >/dev/null 2>&1 || { echo "error: running as root, the demo needs a 'postgres' user to run PostgreSQL" >&2; exit 2; }
  chown postgres "$PGDATA" "$PGSOCK"
  AS=(runuser -u postgres --)
fi
stop_all() {
  "${AS[@]}" pg_ctl -D "$PGDATA" -m immediate -w stop >/dev/null 2>&1 || true
  rm -rf "$WORK"
}
trap stop_all EXIT
"${AS[@]}" initdb -D "$PGDATA" -A trust -U postgres >"$WORK/initdb.log" 2>&1 || { cat "$WORK/initdb.log"; exit 1; }
"${AS[@]}" pg_ctl -D "$PGDATA" -l "$PGSOCK/server.log" -w \
  -o "-k $PGSOCK -c listen_addresses='' -p $PGPORT" start >/dev/null || { cat "$PGSOCK/server.log"; exit 1; }
"${AS[@]}" createdb -h "$PGSOCK" -p "$PGPORT" -U postgres causalplan
URL="postgresql+psycopg://postgres@/causalplan?host=$PGSOCK&port=$PGPORT"
echo "demo: PostgreSQL $("${AS[@]}" pg_ctl --version | awk '{print $3}') on the unix socket $PGSOCK (no TCP)"

cat >"$WORK/grid.yaml" <<'YAML'
name: cluster-demo
objects: [wall_lamp, flashlight]
tasks: [troubleshooting]
planners:
  - name: pomcp+hcm
    options: {simulations: 4000}
  - name: greedy
runs: 4
seed: 7
YAML

"${CONFINE[@]}" bash "$ROOT/scripts/cluster_demo.sh" --inside "$WORK" "$URL" "postgresql://postgres@/causalplan?host=$PGSOCK&port=$PGPORT"

"$PY" - "$URL" <<'PY'
import sys

import sqlalchemy as sa

from causalplan.experiments import Store, expand, load_config
from causalplan.experiments.progress import grid_size

st = Store(sys.argv[1], migrate=False)
[exp] = st.experiments()
with st.engine.connect() as conn:
    rows, keys = conn.execute(sa.text(
        "SELECT count(*), count(DISTINCT episode_key) FROM episodes WHERE experiment_id = :e"), {"e": exp.id}).one()
total = grid_size(exp.config)
print(f"demo: {rows} of {total} episodes stored, {rows - keys} duplicates, {len(st.leases())} leases left")
sys.exit(0 if rows == keys == total and not st.leases() else 1)
PY
