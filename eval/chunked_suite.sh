#!/bin/bash
# A large random navigation suite as chunks, run by parallel worker processes, resumable.
#
#   bash eval/chunked_suite.sh OUT [options]
#     --map M (paper-50)  --planner P (ghho-dwa)  --profile R (qbot2e)  --n N per chunk (2000)
#     --chunks "IDS" ("0 1 ... 49")  --seed0 S (100000)  --workers W (nproc)
#     --deadline SECONDS (none)  --min-left SECONDS (150)
#
# Chunk c is `nav_suites random` over seeds S + c*N ... S + (c+1)*N - 1, written to OUT/c<c>;
# a chunk whose batch file exists is not run again (nav_suites skips it), so the same command
# resumes an interrupted suite. Workers claim chunks in order; with --deadline none starts with
# less than --min-left seconds left, and a running one is stopped at the deadline (its chunk is
# then run again next time). Logs in OUT/logs (jobs.txt: one line per chunk). Join the chunks
# with `python -m ghho_jax.suites.nav_suites merge DIR OUT/c*`.
#
# The host-side set-up of a scenario (drawing it, its any-angle optimum, the exact way test of an
# episode that did not arrive) is Python, tens of ms each, so a 100,000-scenario suite needs
# many processes; the JAX work (GHHO, the episodes) of all of them shares the accelerator
# (XLA_PYTHON_CLIENT_PREALLOCATE=false, set here, lets several processes share one GPU).
set -u
OUT=${1:?usage: bash eval/chunked_suite.sh OUT [options]}; shift
MAP=paper-50; PL=ghho-dwa; PROF=qbot2e; N=2000; IDS=$(seq -s' ' 0 49); S0=100000
W=$(nproc); DEADLINE=0; MINL=150
while [ $# -gt 0 ]; do case $1 in
  --map) MAP=$2;; --planner) PL=$2;; --profile) PROF=$2;; --n) N=$2;; --chunks) IDS=$2;;
  --seed0) S0=$2;; --workers) W=$2;; --deadline) DEADLINE=$2;; --min-left) MINL=$2;;
  *) echo "chunked_suite.sh: unknown option $1" >&2; exit 2;; esac; shift 2; done
PY=${PYTHON:-python3}
export XLA_PYTHON_CLIENT_PREALLOCATE=false PYTHONUNBUFFERED=1
T0=$(date +%s); mkdir -p "$OUT/logs" "$OUT/locks.$T0"
left() { [ "$DEADLINE" -gt 0 ] && echo $(( DEADLINE - ($(date +%s) - T0) )) || echo 1000000000; }
worker() { for c in $IDS; do
    l=$(left); [ "$l" -gt "$MINL" ] || break
    mkdir "$OUT/locks.$T0/$c" 2>/dev/null || continue
    s=$((S0 + c * N))
    /usr/bin/time -f "%e s %M KB" timeout $((l > 10 ? l - 10 : 1)) $PY -m ghho_jax.suites.nav_suites \
      random --maps "$MAP" --n "$N" --seed0 "$s" --planners "$PL" --profile "$PROF" \
      --out "$OUT/c$c" > "$OUT/logs/c$c.log" 2>&1
    rc=$?; [ "$DEADLINE" -gt 0 ] && at="${l}s left" || at="no deadline"
    echo "c$c seed0=$s rc=$rc started with $at, ended at $(( $(date +%s) - T0 ))s" >> "$OUT/logs/jobs.txt"
  done; }
for w in $(seq 1 "$W"); do worker & sleep 0.3; done
wait
rm -rf "$OUT/locks.$T0"
echo "chunked_suite: $(ls "$OUT"/c*/*.json 2>/dev/null | wc -l) chunk files in $OUT after $(( $(date +%s) - T0 )) s"
