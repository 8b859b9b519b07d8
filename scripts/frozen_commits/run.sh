#!/usr/bin/env bash
# Frozen-commit identity check (issue 33): the long tier's HalfCheetah trials, 15,000 steps (5,000 past the 10,000-step
# warm-up, an evaluation at 15,000), at f244627 and at 15a4625, same venv; then compare their files byte for byte.
cd /work/fzcheck
jobs=()
for algo in multi_td3 ddpg td3; do for c in a b; do jobs+=("$c $algo"); done; done
printf '%s\n' "${jobs[@]}" | xargs -P 2 -L 1 bash -c '
  c=$0; algo=$1; extra=""; [ $algo = multi_td3 ] && extra="algo.n_heads=10"
  cd /work/fz_$c && /usr/bin/time -f "%e s" /work/main/.venv/bin/python -m harness train algo=$algo env=halfcheetah budget=long seed=0 total_steps=15000 $extra run_dir=/work/fzcheck/$c/$algo > /work/fzcheck/$c.$algo.log 2>&1; echo "$c $algo exit $?"'
echo all done
