#!/usr/bin/env bash
# The paper-size Kitchen datasets (issue 6): training sets of 3,920 All-Objects and 3,360 Sink
# scenes plus 200-scene test sets per split. Two chains, one worker each; rerunning resumes every
# dataset from its last complete shard. Usage: build_kitchen.sh [ROOT] (default: data); each
# chain prints its wall time to ROOT/logs/kitchen-<setting>.log.
set -u
cd "$(dirname "$0")/../.."
root=${1:-data}
mkdir -p "$root/logs"
run() { nice -n 19 python -m parl.cli data collect-kitchen "$@" --workers 1; }
(
  start=$SECONDS
  run all-objects "$root/kitchen-all-objects-train" --scenes 3920 --seed 0 --split paper/train
  run all-objects "$root/kitchen-all-objects-newenv-test" --scenes 200 --seed 1000000 --split new-environment/test
  run all-objects "$root/kitchen-all-objects-novelcomb-test" --scenes 200 --seed 2000000 --split novel-combination/test
  echo "all-objects chain: $((SECONDS - start)) s"
) > "$root/logs/kitchen-all-objects.log" 2>&1 &
(
  start=$SECONDS
  run sink "$root/kitchen-sink-train" --scenes 3360 --seed 0 --split paper/train
  run sink "$root/kitchen-sink-newenv-test" --scenes 200 --seed 1000000 --split new-environment/test
  run sink "$root/kitchen-sink-novelcomb-test" --scenes 200 --seed 2000000 --split novel-combination/test
  echo "sink chain: $((SECONDS - start)) s"
) > "$root/logs/kitchen-sink.log" 2>&1 &
wait
