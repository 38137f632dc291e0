"""How the eval.csv rows 80k-100k of dense seeds 0 and 5 (cpu_50k_seated_neargoal) were restored, once, 2026-12-17.

A `git stash` in the checkout while the two runs went on replaced their metrics files; the rows they appended after
it went into the unlinked files (`CSVSink` now puts them back, with a warning). Rows 95k and 100k are re-evaluated
from the runs' checkpoints (tools/reeval_checkpoint.py: the same row the run writes, checked on seed 1); rows
80k-90k hold the two metrics the sweep printed (success_rate, progress_gt_final) and the schedule's counters, the
other cells empty. Every logged value is checked against the rows the files kept (55k-75k) and the re-evaluations.
Running it again refuses (the files now end at 100k).
"""

import csv
import io
import re
import subprocess
import sys
from pathlib import Path

R = Path("docs/results/lap_joint_sac/runs/cpu_50k_seated_neargoal/lap_joint/dense")
LOG = {  # the sweeps' console output, committed beside the runs
    0: "docs/results/lap_joint_sac/console/ninth_dense100k_seeds0-4.log",
    5: "docs/results/lap_joint_sac/console/ninth_dense100k_seeds5-9.log",
}
for seed in (0, 5):
    run = R / f"seed_{seed}"
    rows = list(csv.DictReader(open(run / "metrics" / "eval.csv")))
    cols = list(rows[0].keys())
    assert rows[-1]["env_steps"] == "75000", rows[-1]["env_steps"]
    # the console log of the sweep: '[eval] env_steps=N success_rate=x progress_gt_final=y' after 'resuming .../seed_k'
    cur, logged = None, {}
    for line in open(LOG[seed]):
        m = re.search(r"dense/seed_(\d+) at env step", line)
        if m:
            cur = int(m.group(1))
        m = re.match(r"\[eval\] env_steps=(\d+) success_rate=([\d.]+) progress_gt_final=([\d.]+)", line)
        if m and cur == seed:
            logged[int(m.group(1))] = (m.group(2), m.group(3))
    for steps in (55000, 60000, 65000, 70000, 75000):  # rows the file kept: the log agrees with them
        row = next(r for r in rows if int(r["env_steps"]) == steps)
        assert (
            f"{float(row['success_rate']):.2f}" == logged[steps][0]
            and f"{float(row['progress_gt_final']):.3f}" == logged[steps][1]
        ), steps
    out = subprocess.run(
        [sys.executable, "tools/reeval_checkpoint.py", str(run), "--frames", "95000", "--frames", "100000"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    full = {int(r["env_steps"]): r for r in csv.DictReader(io.StringIO(out))}
    for steps in (80000, 85000, 90000, 95000, 100000):
        if steps in full:  # re-evaluated from the checkpoint: the whole row
            r = full[steps]
            assert (
                f"{float(r['success_rate']):.2f}" == logged[steps][0]
                and f"{float(r['progress_gt_final']):.3f}" == logged[steps][1]
            ), (steps, r, logged[steps])
        else:  # from the log: the two metrics it prints, and the schedule's counters
            r = {c: "" for c in cols}
            r.update(
                env_steps=steps,
                epoch=steps / 1000,
                updates=steps - 4000,
                success_rate=float(logged[steps][0]),
                progress_gt_final=float(logged[steps][1]),
            )
        rows.append({c: r.get(c, "") for c in cols})
    with open(run / "metrics" / "eval.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
    print(seed, "restored", [r["env_steps"] for r in rows[-5:]])
