#!/usr/bin/env bash
# Regenerates the committed scores on a frozen test suite (docs/metrics.md, "Scores"):
# every entry at full durations, then `score --check` of each, then the leaderboard of them
# all, LEADERBOARD.md beside them. maryland-v1's go in benchmarks/scores, those of a later
# version in benchmarks/scores/SUITE (SUITE=maryland-v2 bash ...). Run from the repository root in the locked
# environment (requirements/lock.txt). An entry is NAME=CONTROLLER: a spec (hand-set and
# the paper track's presets) or a tuning file's TUNING.json:LABEL (the benchmark track,
# labelled by how it was tuned), or a policy file (maryland_mj/policies/*.npz, the learned
# baseline, labelled by how it was trained). About 55 s of simulation per PID-like entry (63 runs of
# 6-15 s and 18 twins), 1-1.5 min of wall time on this 2-core machine, 2-3x that for ctc.
#
#   bash benchmarks/scores/make_scores.sh                     # every entry
#   bash benchmarks/scores/make_scores.sh adrc bench_ctc      # some, by NAME
#   SUITE=maryland-v2 bash benchmarks/scores/make_scores.sh   # on maryland-v2
set -euo pipefail
suite=${SUITE:-maryland-v1}
out=benchmarks/scores
[ "$suite" = maryland-v1 ] || out=benchmarks/scores/$suite
mkdir -p "$out"
tuned=maryland_mj/tuned
entries=(
  stiff_pid=stiff_pid model_based=model_based ctc=ctc adrc=adrc lqr=lqr
  # the paper track: tuned by the paper's torque criterion (maryland_mj/tuned/tuned_*.json)
  tuned_pid_position=tuned_pid_position tuned_fopid_position=tuned_fopid_position
  tuned_ctc=tuned_ctc tuned_adrc=tuned_adrc tuned_lqr=tuned_lqr
  # the benchmark track: tuned by the score on the training split (PID/FOPID per seed)
  bench_pid_seed0="$tuned/benchmark_seed0.json:stiff_pid"
  bench_fopid_seed0="$tuned/benchmark_seed0.json:fopid"
  bench_pid_seed1="$tuned/benchmark_seed1.json:stiff_pid"
  bench_pid_seed2="$tuned/benchmark_seed2.json:stiff_pid"
  bench_fopid_seed1="$tuned/benchmark_seed1.json:fopid"
  bench_fopid_seed2="$tuned/benchmark_seed2.json:fopid"
  bench_adrc="$tuned/benchmark_baselines.json:adrc"
  bench_lqr="$tuned/benchmark_baselines.json:lqr"
  bench_ctc="$tuned/benchmark_baselines.json:ctc"
  # the learned baseline: a residual PPO policy on bench_pid_seed0, per training seed
  residual_seed0=maryland_mj/policies/ppo_residual_seed0.npz
  residual_seed1=maryland_mj/policies/ppo_residual_seed1.npz
  residual_seed2=maryland_mj/policies/ppo_residual_seed2.npz
)
chosen=()
for entry in "${entries[@]}"; do
  name=${entry%%=*}
  if [ $# -eq 0 ] || [[ " $* " == *" $name "* ]]; then
    chosen+=("$entry")
  fi
done
for entry in "${chosen[@]}"; do
  name=${entry%%=*} controller=${entry#*=}
  tmp=$(mktemp -d)
  # exit 1 (a failed task) still gives a valid score: keep it, the failure is in the file
  maryland-bench score "$controller" --suite "$suite" --out "$tmp" --baselines "$out" || true
  cp "$tmp/score.json" "$out/$name.json"
  cp "$tmp/scores.png" "$out/$name.png"
  rm -rf "$tmp"
done
for entry in "${chosen[@]}"; do
  maryland-bench score --check "$out/${entry%%=*}.json"
done
# the paper's question: the FOPID against the PID of the same tuning seed, task by task
versus=()
for seed in 0 1 2; do
  [ -f "$out/bench_fopid_seed$seed.json" ] && versus+=(--versus "bench_fopid_seed$seed,bench_pid_seed$seed")
done
# the learned baseline against the PID it is a residual on
for seed in 0 1 2; do
  [ -f "$out/residual_seed$seed.json" ] && versus+=(--versus "residual_seed$seed,bench_pid_seed0")
done
maryland-bench leaderboard --scores "$out" --suite "$suite" "${versus[@]}" > "$out/LEADERBOARD.md"
