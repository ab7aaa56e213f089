#!/bin/bash
# /work/wt-base is a git worktree at de6ed05, /work/wt-merge one at 761548f (both share one venv); table.txt names them by commit
# surgkb run side by side: de6ed05 and the current tree, same seed/backend/fault, one run at a time,
# tree order alternating per case. Prints: tree seed fault command_s loop_s sim_s
PY=/work/wt-merge/.venv/bin/python
i=0
for seed in 3210 3211; do for fault in none drop move; do
  if [ $((i % 2)) -eq 0 ]; then trees="wt-base wt-merge"; else trees="wt-merge wt-base"; fi
  i=$((i+1))
  for tree in $trees; do
    out=/work/evals/speed/$tree-$seed-$fault
    start=$(date +%s.%N)
    (cd /work/$tree && PYTHONPATH=/work/$tree $PY -m surgkb run --backend asp --seed $seed --inject $fault --out $out) > $out.log 2>&1
    end=$(date +%s.%N)
    python3 -c "import json;d=json.load(open('$out/result.json'));print('$tree $seed $fault', round($end-$start,2), round(d['wall_time'],2), d['sim_time'], d.get('success'))" >> /work/evals/speed/table.txt
  done
done; done
