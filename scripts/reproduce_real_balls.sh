#!/bin/bash
# The real-ball results of docs/real-balls.md and the README, as two queues run side by
# side (each job uses the cores it is given; two queues keep both cores busy on a 2-core machine).
# REPS runs at epsilon = 1.0: 20 iterations from the uniform gating over 47 primitives (0.899 on
# rally against 0.884 at the default 0.5, seed 1; docs/real-balls.md):
#   queue 1: the oracle on rally, plain REPS from uniform on rally (seeds 1-3, evaluated on 2,000
#            fresh episodes, sampled and greedy), a rally-trained gating on default, the starts;
#   queue 2: the remedy (re-use of 2 iterations + null-corrected fit) likewise, plain REPS from
#            uniform on default and its gating on rally, the oracle on default, REPS from distance.
# Usage: scripts/reproduce_real_balls.sh OUT_DIR   (about 40 min on 2 cores), then
#        python scripts/summarize_real_balls.py OUT_DIR
set -euo pipefail
O=$(realpath -m "${1:?usage: $0 OUT_DIR}")
mkdir -p "$O"
PY=${PYTHON:-python}
TT="$PY -m tabletennis.cli"
TRAIN="train --init uniform --iterations 20 --episodes-per-iteration 200 --epsilon 1.0 --json"
EVAL="evaluate --episodes 2000 --seed 100 --json"

queue1() {
  $TT oracle --launcher rally --episodes 300 --seed 0 --json > "$O/oracle-rally.json"
  for s in 1 2 3; do
    $TT $TRAIN --launcher rally --seed $s --out "$O/rally-plain-$s" > "$O/rally-plain-$s.json"
    $TT $EVAL --policy "$O/rally-plain-$s/policy.json" --launcher rally > "$O/rally-plain-$s-eval.json"
    $TT $EVAL --policy "$O/rally-plain-$s/policy.json" --launcher rally --greedy \
      > "$O/rally-plain-$s-greedy.json"
  done
  $TT $EVAL --policy "$O/rally-plain-1/policy.json" --launcher default > "$O/cross-rally-on-default.json"
  $TT $EVAL --init uniform --launcher rally > "$O/start-uniform-rally.json"
  $TT $EVAL --init distance --launcher rally > "$O/start-distance-rally.json"
}

queue2() {
  for s in 1 2 3; do
    $TT $TRAIN --launcher rally --reuse 2 --null-correction --seed $s --out "$O/rally-remedy-$s" \
      > "$O/rally-remedy-$s.json"
    $TT $EVAL --policy "$O/rally-remedy-$s/policy.json" --launcher rally > "$O/rally-remedy-$s-eval.json"
    $TT $EVAL --policy "$O/rally-remedy-$s/policy.json" --launcher rally --greedy \
      > "$O/rally-remedy-$s-greedy.json"
  done
  $TT $TRAIN --launcher default --seed 1 --out "$O/default-plain-1" > "$O/default-plain-1.json"
  $TT $EVAL --policy "$O/default-plain-1/policy.json" --launcher default > "$O/default-plain-1-eval.json"
  $TT $EVAL --policy "$O/default-plain-1/policy.json" --launcher rally > "$O/cross-default-on-rally.json"
  $TT oracle --launcher default --episodes 150 --seed 0 --json > "$O/oracle-default.json"
  $TT train --init distance --iterations 20 --episodes-per-iteration 200 --epsilon 1.0 --json \
    --launcher rally --seed 1 --out "$O/rally-distance-1" > "$O/rally-distance-1.json"
  $TT $EVAL --policy "$O/rally-distance-1/policy.json" --launcher rally > "$O/rally-distance-1-eval.json"
}

queue1 & first=$!
queue2
wait $first
