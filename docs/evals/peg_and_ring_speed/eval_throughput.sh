#!/bin/bash
# /work/wt-base is a git worktree at de6ed05, /work/wt-merge one at 761548f (both share one venv); table.txt names them by commit
# eval throughput side by side: current tree then de6ed05, same seeds, machine otherwise idle
PY=/work/wt-merge/.venv/bin/python
for tree in wt-merge wt-base; do
  start=$(date +%s.%N)
  (cd /work/$tree && PYTHONPATH=/work/$tree $PY -m surgkb eval --backend asp,owl --inject none,drop,move --episodes 4 --seed 3300 --workers 2 --out /work/evals/thr/$tree) > /work/evals/thr/$tree.log 2>&1
  end=$(date +%s.%N)
  echo "$tree $(echo "$end - $start" | bc) s" >> /work/evals/thr/times.txt
done
