"""The learned reward at the env's speed: the SAC recipe's collection with the dense reward, per step and batched,
against the same collection with the camera on and no reward, in one run.

Each row collects ``--frames`` env steps with TorchRL's ``Collector`` (random actions) from the recipe's own env
(``tvr_rl.rl.make_environment``) four ways (five with ``--compile``):

- ``camera``: the env of ``reward=dense`` with its images and no reward at all (the baseline: rendering included);
- ``step``: ``reward_mode="step"``, :func:`~tvr_rl.rewards.make_reward_transform`'s transform inside the env (one image per
  encoder pass);
- ``batched``: ``reward_mode="batched"``, :class:`~tvr_rl.rl.BatchedReward` labels each collected batch of
  ``--batch`` steps (the recipe's default);
- ``bf16``: the same with ``precision="bfloat16"`` (ours, the recipe's ``reward.precision=bfloat16``: the model
  under ``torch.autocast``; fast on CPUs with AMX / AVX-512 BF16);
- ``compiled`` (with ``--compile``): ``batched`` with ``compile=True`` (the recipe's ``reward.compile=true``), float32;
  compiled once per task and size on an untimed batch first, its compile time printed beside the row.

The reward model is an untrained ``TemporalVariantModel`` at the env's image size (speed does not depend on the
weights), saved as a checkpoint so the env loads it the way the recipe does; ``--novelty-weight`` (default 2, the
recipe's default reward) runs the decoder too. The checkpoint carries 133 random demo frames at the env's size (as
many as ``lap_joint_seated``'s); ``--demo-weight v`` (default 0: unused) adds the near-goal demo discount (ours),
which compares every image with them: ``--novelty-weight 0 --demo-weight 2`` is the reward without a decoder. The
targets (issue "The learned reward at the env's speed"): lap joint batched >= 0.85x of camera at 128 px, >= 0.80x
at 64 px.

    python benchmarks/reward.py [--tasks lap_joint door --sizes 64 128 --frames 2000 --repeats 3] [--compile]
        [--device cuda]

The last lines are ``lap_joint 128px batched bfloat16 ratio=<x>`` and ``lap_joint 128px batched ratio=<x>`` (the
default float32) when that row runs, and ``lap_joint <size>px batched compiled ratio=<x>`` per size with
``--compile``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch
from torchrl.collectors import Collector

from tvr_rl.cli import OneLineParser
from tvr_rl.envs import make_env
from tvr_rl.models import TemporalVariantModel, make_embedding_module, make_novelty_module
from tvr_rl.rewards import RewardSpec
from tvr_rl.rl import make_batched_reward, make_environment
from tvr_rl.training.checkpoint import FORMAT_VERSION, save_checkpoint
from tvr_rl.training.trainer import resolve_device

DEMO_FRAMES = 133  # lap_joint_seated's: two demos of the seated goal


def write_model(task: str, size: int, folder: Path) -> Path:
    """An untrained reward model at ``size`` px, written as a ``tvr-rl train`` checkpoint of ``task``, with
    ``DEMO_FRAMES`` random demo frames for the near-goal demo discount."""
    torch.manual_seed(0)
    model = TemporalVariantModel("rgbd", image_size=size)
    g = torch.Generator().manual_seed(0)
    anchors = {
        "h_0": torch.randn(model.config["latent_dim"], generator=g),
        "h_g": torch.randn(model.config["latent_dim"], generator=g),
        "recon_ref": torch.tensor(1.0),
        "demo_pixels": torch.randint(0, 256, (DEMO_FRAMES, size, size, 3), generator=g, dtype=torch.uint8),
        "demo_depth": torch.rand(DEMO_FRAMES, size, size, 1, generator=g),
        "demo_ref": torch.tensor(1.0),
    }
    path = folder / f"{task}_{size}" / "checkpoint.pt"
    path.parent.mkdir(parents=True)
    save_checkpoint(
        path,
        {
            "format_version": FORMAT_VERSION,
            "step": 0,
            "config": {"data_meta": {"config": {"task": task}}},
            "model_config": model.config,
            "model": model.state_dict(),
            "anchors": anchors,
        },
    )
    return path


def collect_steps_per_s(env_fn, frames: int, batch: int, label=None) -> float:
    """Env steps/s of a Collector over ``env_fn`` (random actions), ``label`` applied to each batch."""
    collector = Collector(
        env_fn, None, frames_per_batch=batch, total_frames=frames + batch, auto_register_policy_transforms=False
    )
    it = iter(collector)
    first = next(it)  # warm-up batch: env start, first renders
    if label is not None:
        label(first)
    start = time.perf_counter()
    for data in it:
        if label is not None:
            data = label(data)
    elapsed = time.perf_counter() - start
    collector.shutdown()
    return frames / elapsed


def encoder_images_per_s(size: int, novelty: bool, batch: int, device: str) -> float:
    model = TemporalVariantModel("rgbd", image_size=size).to(device).eval()
    module = make_novelty_module(model) if novelty else make_embedding_module(model)
    td = make_env("lap_joint", image_size=size, sim_state=False).reset()
    td = td.select("pixels", "depth").expand(batch).clone().to(device)
    with torch.no_grad():
        module(td)
        if torch.device(device).type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        for _ in range(5):
            module(td)
        if torch.device(device).type == "cuda":
            torch.cuda.synchronize()
    return 5 * batch / (time.perf_counter() - start)


def main() -> None:
    parser = OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=["lap_joint", "door"])
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128])
    parser.add_argument("--frames", type=int, default=2000, help="timed env steps per row (lap joint)")
    parser.add_argument("--door-frames", type=int, default=200, help="timed env steps per row (door: ~50 ms a step)")
    parser.add_argument("--batch", type=int, default=1000, help="collector frames_per_batch (the recipe's: 1000)")
    parser.add_argument("--novelty-weight", type=float, default=2.0, help="0: Eq. (1) alone, no decoder")
    parser.add_argument("--demo-weight", type=float, default=0.0, help="v of the near-goal demo discount (ours)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=3, help="rounds of the ways, alternated; best of each")
    parser.add_argument("--device", default="cpu", help="where the reward model runs (cpu, cuda)")
    parser.add_argument("--compile", action="store_true", help="also the batched reward through torch.compile")
    args = parser.parse_args()
    try:
        resolve_device(args.device)
    except ValueError as err:
        parser.error(str(err))
    torch.set_num_threads(args.threads)
    print(
        f"reward model on {args.device}, {torch.get_num_threads()} torch thread(s), novelty_weight={args.novelty_weight:g}, "
        f"demo_weight={args.demo_weight:g}"
    )
    print(
        f"{'task':<10}{'px':>5}{'camera steps/s':>16}{'step steps/s':>14}{'batched steps/s':>17}{'bf16 steps/s':>14}"
        f"{'step ratio':>12}{'batched ratio':>15}{'bf16 ratio':>12}"
        + (f"{'compiled ratio':>16}{'compile s':>11}" if args.compile else "")
    )
    last = last_bf16 = None
    compiled_ratios = []
    with tempfile.TemporaryDirectory() as tmp:
        for task in args.tasks:
            frames = args.frames if task == "lap_joint" else args.door_frames
            batch = min(args.batch, frames)
            for size in args.sizes:
                model = write_model(task, size, Path(tmp))
                spec = dict(
                    kind="dense", model=str(model), novelty_weight=args.novelty_weight, demo_weight=args.demo_weight
                )
                common = dict(image_size=size, horizon=200, seed=0, device=args.device)

                def env(mode, common=common, task=task, spec=spec):
                    return make_environment(task, RewardSpec(**spec), reward_mode=mode, **common)

                def labeller(precision, spec=spec, task=task, compile=False):
                    spec = RewardSpec(**spec, precision=precision, compile=compile)
                    return make_batched_reward(task, spec, device=args.device)

                compiled = None
                if args.compile:  # compiled once, on an untimed collection, then reused by every round
                    compiled = labeller("float32", compile=True)
                    collect_steps_per_s(lambda: env("batched"), batch, batch, compiled)
                # Each way --repeats times, alternated (the machine's speed drifts between rounds); the best of each.
                ways = ("camera", "step", "batched", "bf16") + (("compiled",) if compiled else ())
                best = dict.fromkeys(ways, 0.0)
                for _ in range(args.repeats):
                    rates = {
                        "camera": collect_steps_per_s(lambda: env("batched"), frames, batch),  # images, no reward
                        "step": collect_steps_per_s(lambda: env("step"), frames, batch),
                        "batched": collect_steps_per_s(lambda: env("batched"), frames, batch, labeller("float32")),
                        "bf16": collect_steps_per_s(lambda: env("batched"), frames, batch, labeller("bfloat16")),
                    }
                    if compiled:
                        compiled.reset()
                        rates["compiled"] = collect_steps_per_s(lambda: env("batched"), frames, batch, compiled)
                    best = {key: max(best[key], rates[key]) for key in best}
                camera, step, batched, bf16 = best["camera"], best["step"], best["batched"], best["bf16"]
                extra = ""
                if compiled:
                    ratio = best["compiled"] / camera
                    extra = f"{ratio:>16.2f}{compiled.transform.compile_seconds:>11.1f}"
                    if task == "lap_joint":
                        compiled_ratios.append((size, ratio))
                print(
                    f"{task:<10}{size:>5}{camera:>16.1f}{step:>14.1f}{batched:>17.1f}{bf16:>14.1f}{step / camera:>12.2f}"
                    f"{batched / camera:>15.2f}{bf16 / camera:>12.2f}{extra}",
                    flush=True,
                )
                if task == "lap_joint" and size == 128:
                    last, last_bf16 = batched / camera, bf16 / camera
    print("\nencoder alone (no_grad), images/s:")
    for size in args.sizes:
        for novelty in (False, True):
            row = "  ".join(
                f"batch {b:>3}: {encoder_images_per_s(size, novelty, b, args.device):7.1f}" for b in (1, 64, 256)
            )
            print(f"  {size:>4} px {'+decoder' if novelty else 'encoder ':<8}  {row}")
    for size, ratio in compiled_ratios:
        print(f"lap_joint {size}px batched compiled ratio={ratio:.2f}")
    if last is not None:
        print(f"lap_joint 128px batched bfloat16 ratio={last_bf16:.2f}")
        print(f"lap_joint 128px batched ratio={last:.2f}")


if __name__ == "__main__":
    main()
