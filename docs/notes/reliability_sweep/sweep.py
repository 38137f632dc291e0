"""The second reliability pass's sweep (issue 42): bad values and wrong files for every command, the quickstart and
the SAC recipe, each expected to end in one line on stderr, exit 2, and nothing written.

    python docs/notes/reliability_sweep/sweep.py WORKDIR

WORKDIR gets a 64 px lap-joint demo and a small TVFS dataset first (``demos``, ``pairs``); every case then runs in a
fresh process from WORKDIR and writes ``O`` (or ``O.hdf5``, ``O.txt``, ``runs/``), removed before the next one. A line
per case: ``OK`` (exit 2, one line, nothing left) or ``BAD`` with what it got.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
M = str(ROOT / "docs" / "results" / "models" / "lap_joint")
R = str(ROOT / "docs" / "results" / "lap_joint_sac" / "runs")
CLI = [
    # demo
    "demo --task lap_joint --episodes 0 --out O",
    "demo --task lap_joint --episodes -1 --out O",
    "demo --task lap_joint --image-size 0 --out O",
    "demo --task lap_joint --image-size 100000 --out O",
    "demo --task lap_joint --horizon -5 --out O",
    "demo --task lap_joint --seed -1 --episodes 1 --no-camera --horizon 2 --out O",
    "demo --task lap_joint --policy nope --out O",
    "demo --task door --policy failing --episodes 1 --out O --image-size 3",
    # sample
    "sample --demos demos --out O --interval 0",
    "sample --demos demos --out O --branches 0",
    "sample --demos demos --out O --steps 0",
    "sample --demos demos --out O --theta-max -1",
    "sample --demos demos --out O --theta-max 4",
    "sample --demos demos --out O --workers 0",
    "sample --demos demos --out O --workers -2",
    "sample --demos demos --out O --image-size 0",
    "sample --demos nodemos --out O",
    "sample --demos pairs --out O",
    "sample --demos demos --out O --task door",
    # train
    "train --data pairs --demos demos --out O --iterations 0",
    "train --data pairs --demos demos --out O --iterations -3",
    "train --data pairs --demos demos --out O --batch-size 0",
    "train --data pairs --demos demos --out O --lr 0",
    "train --data pairs --demos demos --out O --lr -1",
    "train --data pairs --demos demos --out O --lr nan",
    "train --data pairs --demos demos --out O --lambda-temporal -1",
    "train --data pairs --demos demos --out O --latent-dim 0",
    "train --data pairs --demos demos --out O --modalities rgbx",
    "train --data pairs --demos demos --out O --image-size 65",
    "train --data pairs --demos demos --out O --device tpu",
    "train --data pairs --demos demos --out O --eval-every 0",
    "train --data pairs --demos demos --out O --objective nope",
    "train --data pairs --demos demos --out O --vip-tvfs-share 2 --objective vip",
    "train --data pairs --demos demos --out O --vip-tvfs-share 0.5",
    "train --data pairs --demos demos --out O --logger nope",
    "train --data demos --demos demos --out O",
    "train --data pairs --demos pairs --out O",
    "train --data nopairs --demos demos --out O",
    # evaluate
    f"evaluate --model {M} --demos demos --out O --device tpu",
    f"evaluate --model {M} --demos nodemos --out O",
    "evaluate --model pairs --demos demos --out O",
    f"evaluate --model {M} --demos demos --out O --demo-tolerance -1",
    f"evaluate --model {M} --demos demos --out O --rollout-horizon 0",
    f"evaluate --model {M} --demos demos --out O --failures nofail",
    "evaluate --demos demos --out O --reward nope",
    # plot
    "plot nothere --out O",
    "plot /work/main/docs/results/lap_joint_sac/runs/comparison --out O --metric nope",
    "plot /work/main/docs/results/lap_joint_sac/runs/comparison --out O --seed -1",
    # import/export
    "import-robosuite nothere.hdf5 --out O",
    "import-robosuite demos/meta.json --out O",
    "export-robosuite --demos demos --out O.hdf5",
    "export-robosuite --demos nodemos --out O.hdf5",
    "sample --demos demos --out O --seed -1",
    "sample --demos demos --out O --theta-min 1 --theta-max 0.5",
    "sample --demos demos --out O --kernel piecewise --points 0:0",
    "sample --demos demos --out O --interval abc",
    "train --data pairs --demos demos --out O --seed -1",
    "train --data pairs --demos demos --out O --preset fast",
    "train --data pairs --demos demos --out O --latent-dim 100000000",
    f"evaluate --model {M} --demos demos --out O --rollouts 0",
    f"evaluate --model {M} --demos demos --out O --rollouts -1",
    f"evaluate --model {M} --demos demos --out O --tolerance -1",
    f"evaluate --model {M} --demos demos --out O --demo-weight -1",
    f"evaluate --model {M} --demos demos --out O --novelty-weight -1",
    f"evaluate --model {M} --demos demos --out O --demo-weight nan",
    f"evaluate --model {M} --demos demos --out O --device cuda",
    f"evaluate --model {M}/checkpoint.pt --demos demos/demo_0000/meta.json --out O",
    "evaluate --demos demos --out O",
    f"collect base=comparison/dense --runs {R} --budget 0 --out O",
    f"collect base=comparison/dense --runs {R} --budget -5 --out O",
    f"collect base=nope/dense --runs {R} --budget 5000 --out O",
    f"collect badformat --runs {R} --budget 5000 --out O",
    f"collect base=comparison/dense:abc --runs {R} --budget 5000 --out O",
    "collect base=comparison/dense --runs /nonexistent --budget 5000 --out O",
    f"plot {R}/comparison --out O --aggregate median",
    f"plot {R} --out O",
    "export-robosuite --demos demos --out O.txt",
    "import-robosuite demos --out O",
]
QUICKSTART = [
    "--seeds 0",
    "--seeds -1",
    "--jobs 0",
    "--workers -3",
    "--sac-frames 0",
    "--sac-frames 123",
    "--sac-frames abc",
    "--train-preset paper",
    "--sac-reward-model /nonexistent",
    "--out /proc/x",
]
SAC = [
    "eval.episodes=0",
    "optim.batch_size=0",
    "checkpoint.keep=0",
    "env.image_size=0",
    "seed=-1",
    "collector.total_frames=0",
    "collector.total_frames=-5",
    "eval.every=0",
    "replay_buffer.size=0",
    "optim.lr=-1",
    "reward.model=/nonexistent",
    "task=nope",
    "preset=nope",
    "reward=dense reward.model=null",
    "env.image_size=abc",
    "collector.frames_per_batch=0",
    "optim.utd_ratio=0",
    "eval.seed_offset=-1",
    "logger.backend=nope",
    "checkpoint.every=0",
    "reward=dense reward.novelty_weight=-1",
    "reward=dense reward.demo_weight=nan",
    "reward=dense reward.views=[nope]",
    "env.horizon=0",
    "optim.gamma=1.5",
    "reward.precision=float8",
    "reward=dense reward.batch_size=0",
    "+nope=1",
    "nope=1",
]
OUTPUTS = ("O", "O.hdf5", "O.txt", "runs")


def run(argv: list[str], label: str) -> bool:
    for name in OUTPUTS:
        shutil.rmtree(name, ignore_errors=True) if Path(name).is_dir() else Path(name).unlink(missing_ok=True)
    Path("runs").mkdir()
    try:
        result = subprocess.run(argv, capture_output=True, text=True, timeout=600)
    except subprocess.TimeoutExpired:
        print(f"BAD timeout :: {label}", flush=True)
        return False
    noise = ("robosuite WARNING", "it/s]", "%|")
    lines = [line for line in result.stderr.splitlines() if line.strip() and not any(n in line for n in noise)]
    left = [n for n in OUTPUTS if Path(n).exists() and (n != "runs" or any(Path(n).rglob("*")))]
    ok = result.returncode == 2 and len(lines) == 1 and not left
    said = (lines[-1] if lines else result.stdout[-200:])[:300]
    print(
        f"{'OK ' if ok else 'BAD'} rc={result.returncode} lines={len(lines)} left={left} :: {label}\n     {said}",
        flush=True,
    )
    return ok


def main() -> int:
    work = Path(sys.argv[1]).resolve()
    work.mkdir(parents=True, exist_ok=True)
    os.chdir(work)
    if not Path("demos").exists():
        subprocess.run(["tvr-rl", "demo", "--task", "lap_joint", "--episodes", "1", "--image-size", "64", "--out", "demos",
                        "--quiet"], check=True, capture_output=True)  # fmt: skip
    if not Path("pairs").exists():
        subprocess.run(["tvr-rl", "sample", "--demos", "demos", "--out", "pairs", "--interval", "20", "--branches", "2",
                        "--steps", "5", "--quiet"], check=True, capture_output=True)  # fmt: skip
    results = [run(["tvr-rl", *shlex.split(case)], case) for case in CLI]
    quickstart = [sys.executable, str(ROOT / "recipes" / "quickstart.py"), "--out", "O"]
    results += [run([*quickstart, *shlex.split(case)], f"quickstart {case}") for case in QUICKSTART]
    sac = [sys.executable, str(ROOT / "recipes" / "sac" / "sac.py"), "preset=smoke", f"logger.runs_dir={work / 'runs'}"]
    for case in SAC:
        frames = [] if "total_frames" in case else ["collector.total_frames=200"]
        results.append(run([*sac, *shlex.split(case), *frames], f"sac.py {case}"))
    print(f"{sum(results)} of {len(results)} cases OK")
    return 0 if all(results) else 1


if __name__ == "__main__":
    sys.exit(main())
