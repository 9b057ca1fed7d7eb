#!/usr/bin/env bash
# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
# The evidence runs of validation through ROS (results/ros_validated/): the lander trained
# through ROS with validation, as the in-process validated runs were (UA2-MDC, cvar_alpha 0.1,
# validation of 50 episodes every 50, until safe, at most 1000 training episodes).
#
#   bash scripts/train_ros_validated.sh SEED [PRECISION]
#
# One run of the train setup in its own namespace (lander_seed<SEED>): the recipe for runs on
# several hosts of one ROS domain. PRECISION, the trainer's: fp32 (the default) or bf16, whatever
# the CPU of a later start has. Training state stays under the user's cache folder, never in
# the repository; what a table reads (setup.log, validation.csv, best.pt, final.pt) is copied
# to results/ros_validated/seed<SEED>/ (bf16: seed<SEED>_bf16/) when the run ends (the two weights files stay out of git:
# .gitignore), and best.pt is then flown on the test episodes (evaluation_test.json, as the
# in-process runs'). Started again after an interruption,
# the trainer resumes from its resume.pt and the vehicle flies the training episodes left (the
# setup seeds a resumed run's vehicle and policy anew at each start: it flies new episodes, not
# those an unbroken run would fly, nor its first ones again).
set -euo pipefail
cd "$(dirname "$0")/.."
SEED=${1:?usage: train_ros_validated.sh SEED [fp32|bf16]}
PRECISION=${2:-fp32}
case "$PRECISION" in
  fp32) RUN="seed$SEED" ;;
  bf16) RUN="seed${SEED}_bf16" ;;
  *) echo "train_ros_validated.sh: PRECISION must be fp32 or bf16, got $PRECISION" >&2; exit 2 ;;
esac
EPISODES=1000
STATE="${XDG_CACHE_HOME:-$HOME/.cache}/ua2mdc_ros/ros_validated/$RUN"
OUT="results/ros_validated/$RUN"
mkdir -p "$STATE" "$OUT"
. scripts/ros_env.sh
# training episodes already flown: the monitor's landing lines of earlier starts
DONE=$(grep -c "lander_seed$SEED.monitor\]: landing " "$OUT/setup.log" 2>/dev/null || true)
LEFT=$((EPISODES - ${DONE:-0}))
echo "# $(date -u '+%F %T') seed $SEED: $LEFT of $EPISODES training episodes left" >> "$OUT/setup.log"
if [ "$LEFT" -gt 0 ]; then
  python -m ua2mdc_ros.ros.setups train seeds:="$SEED" namespace:="lander_seed$SEED" \
    config:='{"cvar_alpha": 0.1}' validate_every:=50 until_safe:=true episodes:="$LEFT" \
    precision:="$PRECISION" checkpoint_dir:="$STATE" >> "$OUT/setup.log" 2>&1
fi
# what a table reads, also of a run stopped before its end (the next start resumes it)
cp "$STATE/validation.csv" "$OUT/"
DONE=$(grep -c "lander_seed$SEED.monitor\]: landing " "$OUT/setup.log" || true)
if [ "${DONE:-0}" -ge "$EPISODES" ] || grep -q "lander_seed$SEED.trainer_node\]: validation safe" \
    "$OUT/setup.log"; then
  cp "$STATE/best.pt" "$OUT/"
  cp "$STATE/latest.pt" "$OUT/final.pt"
  echo "# $(date -u '+%F %T') seed $SEED: done" >> "$OUT/setup.log"
  # best.pt on the test episodes, as the in-process runs' (scripts/run_experiments.py)
  if [ ! -f "$OUT/evaluation_test.json" ]; then
    read -r TEST_SEED TEST_EPISODES < <(python -c "from sim_bridge.episode_seeds import \
TEST_EPISODES, TEST_SEED; print(TEST_SEED, TEST_EPISODES)")
    ARGS=(--seed "$TEST_SEED" --episodes "$TEST_EPISODES" --extreme-episodes "$TEST_EPISODES"
          --episode-rows outcomes)
    echo "# $(date -u '+%F %T') evaluate $OUT/best.pt ${ARGS[*]}" > "$OUT/evaluate_test.log"
    python -m ua2mdc_ros.tools.evaluate "$OUT/best.pt" "${ARGS[@]}" \
      --output "$OUT/evaluation_test.json.part" >> "$OUT/evaluate_test.log" 2>&1
    mv "$OUT/evaluation_test.json.part" "$OUT/evaluation_test.json"
  fi
else
  echo "# $(date -u '+%F %T') seed $SEED: stopped after $DONE training episodes; run this" \
    "script again to resume" >> "$OUT/setup.log"
fi
