#!/usr/bin/env bash
# The paper-size Kitchen datasets (issue 6): training sets of 3,920 All-Objects and 3,360 Sink
# scenes plus 200-scene test sets per split. Two chains, one worker each; rerunning resumes every
# dataset from its last complete shard. About 2.5 h on an idle 2-core machine.
set -u
cd "$(dirname "$0")/../.."
mkdir -p data/logs
run() { nice -n 19 python -m parl.cli data collect-kitchen "$@" --workers 1; }
(
  run all-objects data/kitchen-all-objects-train --scenes 3920 --seed 0 --split paper/train
  run all-objects data/kitchen-all-objects-newenv-test --scenes 200 --seed 1000000 --split new-environment/test
  run all-objects data/kitchen-all-objects-novelcomb-test --scenes 200 --seed 2000000 --split novel-combination/test
) > data/logs/kitchen-all-objects.log 2>&1 &
(
  run sink data/kitchen-sink-train --scenes 3360 --seed 0 --split paper/train
  run sink data/kitchen-sink-newenv-test --scenes 200 --seed 1000000 --split new-environment/test
  run sink data/kitchen-sink-novelcomb-test --scenes 200 --seed 2000000 --split novel-combination/test
) > data/logs/kitchen-sink.log 2>&1 &
wait
