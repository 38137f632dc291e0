"""The ``tvr-rl`` command: one subcommand per stage of the pipeline (see ``docs/index.md``)."""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import shutil
import sys
import tempfile
import traceback
from collections.abc import Callable
from pathlib import Path

import tvr_rl
from tvr_rl.envs import IMAGE_SIZE_RANGE
from tvr_rl.extras import MissingExtraError
from tvr_rl.io import FolderInUseError, move_into, staging_dir


def _check_image_size(value: int | None, flag: str = "--image-size") -> None:
    lo, hi = IMAGE_SIZE_RANGE
    if value is not None and not lo <= value <= hi:
        raise ValueError(f"{flag} must be in [{lo}, {hi}] pixels, got {value}; pass e.g. {flag} 128")


def check_out(out: str | os.PathLike, *, folder: bool = True, flag: str = "--out") -> Path:
    """Check that ``out`` can be written (a folder, or a file with ``folder=False``) before any work starts."""
    out = Path(out)
    if folder and out.exists() and not out.is_dir():
        raise ValueError(f"{flag} {out} is a file; pass a folder (or a new path)")
    if not folder and out.is_dir():
        raise ValueError(f"{flag} {out} is a folder; pass the path of the file to write")
    target = out if folder and out.is_dir() else out.parent
    while not target.exists() and target != target.parent:
        target = target.parent
    if not target.is_dir():
        raise ValueError(f"{flag} {out}: {target} is a file, not a folder; pass a path under a folder")
    try:  # the only reliable test (permissions, read-only mounts, immutable folders): write something
        fd, probe = tempfile.mkstemp(prefix=".tvr-rl-write-test-", dir=target)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise ValueError(
            f"{flag} {out}: cannot write in {target} ({err.strerror or err}); choose a writable folder or fix its permissions"
        ) from None
    return out


def _refuse_existing(out: Path, overwrite: bool) -> None:
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"{out} already exists and is not empty; pass --overwrite to replace it")


def _write_staged(out: Path, write: Callable[[Path], object]):
    """``write(staging)`` into a fresh folder beside ``out``, then move what it wrote into ``out``: a failed run
    leaves ``out`` as it was, an old file or folder of the same name is replaced only once the new report is
    complete, and everything else in ``out`` (e.g. the run folders a report sits beside) stays."""
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = staging_dir(out.parent, out.name)
    try:
        result = write(staging)
        if not out.exists():
            os.rename(staging, out)
            return result, staging
        move_into(sorted(staging.iterdir()), out)
        staging.rmdir()
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return result, staging


def _demo(args: argparse.Namespace) -> int:
    from tvr_rl.demos.collect import record_demos

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1 demos, got {args.episodes}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0 (numpy seeds are non-negative), got {args.seed}")
    if args.settle_steps < 0:
        raise ValueError(f"--settle-steps must be >= 0 steps after the first success, got {args.settle_steps}")
    if args.horizon is not None and args.horizon < 1:
        raise ValueError(f"--horizon must be >= 1 control steps, got {args.horizon}; leave it out for the task's own")
    if not args.no_camera:
        _check_image_size(args.image_size)
    check_out(args.out)
    options = {"horizon": args.horizon} if args.horizon is not None else {}
    options["camera"] = not args.no_camera
    if not args.no_camera:
        options["image_size"] = args.image_size
    options.update(_env_options(args.task, args.env_option or []))
    summary = record_demos(
        args.task,
        args.policy,
        args.out,
        episodes=args.episodes,
        seed=args.seed,
        env_options=options,
        overwrite=args.overwrite,
        progress=not args.quiet,
        settle_steps=args.settle_steps,
    )
    print(json.dumps(summary, indent=2))
    return 0


def _env_options(task: str, pairs: list[str]) -> dict:
    """``["camera_name=birdview", "reflections=false"]`` -> ``{"camera_name": "birdview", "reflections": False}``,
    each key checked against the task's env options and each value read as the type of that option's default
    (``--env-option``)."""
    from tvr_rl.envs import task_option_defaults

    defaults = {k: v for k, v in task_option_defaults(task).items() if k not in ("seed", "device")}
    out = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--env-option {pair!r} must be KEY=VALUE, e.g. --env-option camera_name=birdview")
        if key not in defaults:
            raise ValueError(
                f"--env-option {key!r} is not an option of the {task} env; its options: {sorted(defaults)}"
            )
        kind = type(defaults[key]) if defaults[key] is not None else str
        try:
            if kind is bool:
                if text.lower() not in ("true", "false"):
                    raise ValueError
                value = text.lower() == "true"
            else:
                value = kind(text)
        except ValueError:
            raise ValueError(
                f"--env-option {key}={text!r}: {key} takes {'an' if kind is int else 'a'} {kind.__name__} (default {defaults[key]!r})"
            ) from None
        out[key] = value
    return out


def _task_names() -> list[str]:
    """The registered tasks (``tvr_rl.envs.TASKS``; cheap to import, no simulator), for ``--task`` choices."""
    from tvr_rl.envs import TASKS

    return sorted(TASKS)


class _Registry:
    """The names in a registry of the package, as an option's ``choices``, read when argparse first needs them.

    argparse only looks at ``choices`` to check a value given on the command line and to print help (the option's
    ``metavar`` stands in for them in the usage line, and ``%(choices)s`` in its help lists them), so the registry's
    module (which imports torch) is imported only then: ``tvr-rl --help`` and the commands that do not use the option
    stay fast, and the choices are never retyped.
    """

    def __init__(self, module: str, name: str, cast: Callable = str):
        self.module, self.name, self.cast = module, name, cast
        self._names: list | None = None

    def names(self) -> list:
        if self._names is None:
            names = self.literal()
            if names is None:
                names = getattr(importlib.import_module(self.module), self.name)
            self._names = [self.cast(name) for name in names]
        return self._names

    def literal(self):
        """The registry as its module's source writes it (a literal tuple, or a dict's keys), read without importing
        the module (and torch with it: ``tvr-rl train --help`` then takes a second, not five), or ``None`` when
        the module does not assign it a literal; tests check that it equals the imported value."""
        import ast

        path = Path(tvr_rl.__file__).parent.joinpath(*self.module.split(".")[1:]).with_suffix(".py")
        for node in ast.parse(path.read_text()).body:
            target = node.target if isinstance(node, ast.AnnAssign) else None
            if isinstance(node, ast.Assign) and len(node.targets) == 1:
                target = node.targets[0]
            if isinstance(target, ast.Name) and target.id == self.name and node.value is not None:
                if isinstance(node.value, ast.Dict):  # the keys (the values may be anything)
                    try:
                        return [ast.literal_eval(key) for key in node.value.keys]
                    except ValueError:
                        return None
                try:
                    return list(ast.literal_eval(node.value))
                except ValueError:
                    return None
        return None

    def __contains__(self, value) -> bool:
        return value in self.names()

    def __iter__(self):
        return iter(self.names())

    def __len__(self) -> int:
        return len(self.names())


PRESETS = _Registry("tvr_rl.training.trainer", "PRESETS")
OBJECTIVES = _Registry("tvr_rl.training.trainer", "OBJECTIVES")
MODALITIES = _Registry("tvr_rl.models.encoders", "MODALITIES")
MODEL_IMAGE_SIZES = _Registry("tvr_rl.models.encoders", "IMAGE_SIZES", cast=int)
DISTANCES = _Registry("tvr_rl.models.latent", "DISTANCES")
NOVELTIES = _Registry("tvr_rl.rewards.spec", "NOVELTIES")
AGGREGATES = _Registry("tvr_rl.analysis.stats", "AGGREGATES")
LOGGERS = _Registry("tvr_rl.logging", "LOGGERS")
WANDB_MODES = _Registry("tvr_rl.logging", "WANDB_MODES")
KERNELS = _Registry("tvr_rl.sampling.variance", "KERNELS")


def _add_logger_options(p) -> None:
    """``--logger`` and the wandb settings: the metric mirror of :class:`tvr_rl.logging.MetricLogger`."""
    p.add_argument(
        "--logger",
        default="csv",
        choices=LOGGERS,
        metavar="LOGGER",
        help="where the metrics go besides the CSV, which is always written (%(choices)s): csv (only the CSV), wandb (a wandb run "
        "mirrors it; pip install -e '.[wandb]'), tensorboard (event files in OUT/tensorboard; pip install -e "
        "'.[tensorboard]')",
    )
    p.add_argument("--wandb-project", default="tvr_rl", help="wandb project of --logger wandb (default: %(default)s)")
    p.add_argument(
        "--wandb-mode",
        default="auto",
        choices=WANDB_MODES,
        metavar="MODE",
        help="wandb mode of --logger wandb (%(choices)s): auto is WANDB_MODE when set, else online when "
        "WANDB_API_KEY is set, else offline (default: auto)",
    )


def _add_demo(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="record scripted demonstrations",
        description="Record scripted demonstrations, one demo_XXXX/ per episode, plus summary.json.",
    )
    p.add_argument("--task", required=True, choices=_task_names(), help="the task to demonstrate (a registered task)")
    p.add_argument(
        "--policy",
        default="expert",
        help="a scripted demonstrator of --task (default: expert; a name the task lacks is an error listing its own)",
    )
    p.add_argument("--episodes", type=int, default=2, help="demos to record, one episode each (default: 2)")
    p.add_argument("--seed", type=int, default=0, help="episode i uses seed + i")
    p.add_argument("--image-size", type=int, default=128, help="side of the square camera images in pixels")
    p.add_argument("--no-camera", action="store_true", help="record without pixels/depth (faster)")
    p.add_argument("--horizon", type=int, default=None, help="episode length limit (default: the task's)")
    p.add_argument(
        "--env-option",
        action="append",
        metavar="KEY=VALUE",
        help="another option of the task's env, recorded with the demos (repeatable; e.g. the door's "
        "camera_name=birdview, camera_quality=full, reflections=false)",
    )
    p.add_argument(
        "--settle-steps",
        type=int,
        default=0,
        help="steps recorded after the first success (ours; 0: a demo ends at its first success), so the last "
        "observation, the reward's goal, is the finished task",
    )
    p.add_argument("--out", required=True, help="directory to write (must not exist, or pass --overwrite)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_demo)


def _points(text: str) -> list[tuple[float, float]]:
    """``"0:0,0.5:1,1:0"`` -> ``[(0.0, 0.0), (0.5, 1.0), (1.0, 0.0)]`` (``--points`` of ``sample``)."""
    try:
        return [(float(tau), float(weight)) for tau, weight in (pair.split(":") for pair in text.split(","))]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--points {text!r} is not a list of tau:weight pairs; write e.g. --points 0:0,0.5:1,1:0"
        ) from None


def _sample(args: argparse.Namespace) -> int:
    from tvr_rl.sampling import sample

    check_out(args.out)
    if args.points is not None and args.kernel not in ("piecewise", "quadratic"):  # quadratic: the default
        raise ValueError(f"--points is for --kernel piecewise, not --kernel {args.kernel}; drop one of them")
    summary = sample(
        args.demos,
        args.out,
        interval=args.interval,
        branches=args.branches,
        steps_per_branch=args.steps,
        theta_min=args.theta_min,
        theta_max=args.theta_max,
        kernel=args.kernel,
        points=args.points,
        workers=args.workers,
        seed=args.seed,
        image_size=args.image_size,
        overwrite=args.overwrite,
        progress=not args.quiet,
        task=args.task,
        start_method=args.start_method,
        backend=args.backend,
        address=args.address,
    )
    print(json.dumps(summary, indent=2, default=str))
    return 0


def _add_sample(sub) -> None:
    p = sub.add_parser(
        "sample",
        help="TVFS: branch rollouts around demos into a pair dataset",
        description="Temporal variant forward sampling (paper, Sec. III-A). Rerunning after a kill resumes from the last completed seed state.",
    )
    p.add_argument("--demos", required=True, help="a demo directory (tvr-rl demo --out)")
    p.add_argument("--out", required=True, help="dataset directory (pairs/, meta.json, summary.json)")
    p.add_argument("--interval", type=int, default=50, help="I: steps between seed states (paper: 50)")
    p.add_argument("--branches", type=int, default=5, help="N: branches per seed state (paper: 5)")
    p.add_argument("--steps", type=int, default=10, help="K: steps per branch (paper: 10)")
    p.add_argument(
        "--theta-min", type=float, default=math.pi / 12, help="narrowest cone half-angle, radians (paper: pi/12)"
    )
    p.add_argument("--theta-max", type=float, default=math.pi / 4, help="widest cone half-angle, radians (paper: pi/4)")
    p.add_argument(
        "--kernel",
        default="quadratic",
        choices=KERNELS,
        metavar="KERNEL",
        help="theta over task time: %(choices)s (piecewise: the weights of --points, interpolated)",
    )
    p.add_argument(
        "--points",
        type=_points,
        default=None,
        help="for --kernel piecewise: tau:weight pairs over task time, e.g. 0:0,0.5:1,1:0",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        help="envs side by side: this process and workers - 1 worker processes, or --backend ray: workers Ray "
        "actors (the data do not depend on it)",
    )
    p.add_argument(
        "--start-method",
        default="auto",
        choices=["auto", "fork", "forkserver", "spawn"],
        help="how worker processes start (auto: fork on Linux where the task allows it, else spawn)",
    )
    p.add_argument(
        "--backend",
        default="process",
        choices=["process", "ray"],
        help="where the envs run: this machine's processes, or Ray actors of one CPU each (docs/scale-out.md)",
    )
    p.add_argument(
        "--address",
        help="--backend ray: the Ray cluster host:port (default: RAY_ADDRESS, else `ray start` on this machine, "
        "else a new local instance)",
    )
    p.add_argument("--seed", type=int, default=0, help="RNG seed of the branches' perturbations (not a seed state)")
    p.add_argument("--image-size", type=int, help="re-render at another size than the demos'")
    p.add_argument("--task", choices=_task_names(), help="expected task (an error if the demos are of another)")
    p.add_argument("--overwrite", action="store_true", help="replace a complete dataset in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_sample)


def _train(args: argparse.Namespace) -> int:
    from tvr_rl.training import resolve_device, train

    if args.device is not None:
        resolve_device(args.device)
    check_out(args.out)
    options = {
        key: getattr(args, key)
        for key in (
            "iterations",
            "batch_size",
            "lr",
            "lambda_temporal",
            "objective",
            "vip_tvfs_share",
            "latent_dim",
            "modalities",
            "image_size",
            "device",
            "seed",
            "eval_every",
        )
    }
    wandb_options = {"project": args.wandb_project, "mode": args.wandb_mode}
    result = train(
        args.data,
        args.demos,
        args.out,
        preset=args.preset,
        resume=not args.restart,
        progress=not args.quiet,
        logger=args.logger,
        wandb_options=wandb_options,
        **options,
    )
    print(
        json.dumps(
            {"checkpoint": str(result.checkpoint), "step": result.step, "metrics": result.metrics},
            indent=2,
            default=str,
        )
    )
    return 0


def _add_train(sub) -> None:
    p = sub.add_parser(
        "train",
        help="train the representation (reward model) on a TVFS dataset",
        description="Train E_s, E_d, D_s with the hybrid loss recon + lambda * temporal. Rerunning the same command resumes from out/checkpoint.pt. Options left out take the preset's values (docs/representation.md).",
    )
    p.add_argument("--data", required=True, help="a TVFS pair dataset (tvr-rl sample --out)")
    p.add_argument("--demos", required=True, help="the demos whose first/last observations anchor Eq. (1)")
    p.add_argument(
        "--out", required=True, help="model directory (checkpoint.pt, train.csv, loss_curve.png, config.json)"
    )
    p.add_argument(
        "--preset",
        default="default",
        choices=PRESETS,
        metavar="PRESET",
        help="named defaults of iterations, batch size, image size and eval/checkpoint intervals: %(choices)s "
        "(default: %(default)s; docs/representation.md)",
    )
    p.add_argument("--iterations", type=int, help="optimizer steps in all (a resumed run continues up to them)")
    p.add_argument("--batch-size", type=int, help="TVFS pairs per optimizer step")
    p.add_argument("--lr", type=float, help="Adam learning rate")
    p.add_argument("--lambda-temporal", type=float, help="weight of the temporal loss (paper: 10)")
    p.add_argument(
        "--objective",
        choices=OBJECTIVES,
        metavar="OBJECTIVE",
        help="the representation objective: %(choices)s (temporal: the paper's on the TVFS pairs, the default; vip: "
        "VIP's on the demos, Ma et al. 2023, a baseline)",
    )
    p.add_argument(
        "--vip-tvfs-share",
        type=float,
        metavar="SHARE",
        help="--objective vip: the share of each batch drawn from the TVFS pairs, each pair a 2-observation "
        "trajectory (default 0: the demos alone)",
    )
    p.add_argument("--latent-dim", type=int, help="embedding size (paper: 64)")
    p.add_argument(
        "--modalities",
        choices=MODALITIES,
        metavar="MODALITIES",
        help="the static modalities the encoder reads: %(choices)s (rgbd+pose: the images and the object's pose)",
    )
    p.add_argument(
        "--image-size",
        type=int,
        choices=MODEL_IMAGE_SIZES,
        metavar="SIZE",
        help="model input size, %(choices)s (images of another size are resized)",
    )
    p.add_argument("--device", help="auto (CUDA when present), cpu, cuda, cuda:1, ...")
    p.add_argument("--seed", type=int, help="seed of the initial weights and of the batch order")
    p.add_argument("--eval-every", type=int, help="steps between evaluations on the demos (eval_spearman in train.csv)")
    p.add_argument("--restart", action="store_true", help="discard an existing run in --out instead of resuming it")
    _add_logger_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_train)


def _evaluate(args: argparse.Namespace) -> int:
    from tvr_rl.evaluation.evaluate import evaluate
    from tvr_rl.training import resolve_device

    resolve_device(args.device)
    spec = _reward_spec(args)
    out = check_out(args.out)
    _refuse_existing(out, args.overwrite)
    metrics, _ = _write_staged(
        out,
        lambda staging: evaluate(
            spec,
            args.demos,
            staging,
            failures=args.failures,
            device=args.device,
            allow_resize=args.allow_resize,
            rollouts=args.rollouts,
            rollout_horizon=args.rollout_horizon,
            progress=not args.quiet,
        ),
    )
    keys = (
        "voc",
        "corr_progress_gt",
        "auroc",
        "monotonicity",
        "final_p_success",
        "final_p_failure",
        "n_demos",
        "n_failures",
        "novelty",
        "novelty_weight",
        "offdemo_spearman",
        "offdemo_spearman_distance",
        "offdemo_far_high",
        "offdemo_spearman_raw",
        "offdemo_away_rewarded",
        "offdemo_n_states",
    )
    print(json.dumps({key: metrics.get(key) for key in keys}, indent=2))
    return 0


REWARD_FLAGS = ("distance", "novelty_weight", "novelty", "demo_weight", "demo_tolerance", "demo_mode", "demo_modality")


def _reward_spec(args: argparse.Namespace):
    """The learned reward to evaluate: ``--reward`` (a reward config, e.g. recipes/sac/reward/dense.yaml), then the
    model and the flags given; one line naming the bad value otherwise."""
    from tvr_rl.rewards import RewardSpec

    fields = {}
    if args.reward:
        import yaml

        try:
            fields = dict(yaml.safe_load(Path(args.reward).read_text()) or {})
        except (OSError, yaml.YAMLError, TypeError, ValueError) as err:
            raise ValueError(f"--reward {args.reward}: not a reward config ({str(err).splitlines()[0]})") from None
    fields.update({key: getattr(args, key) for key in REWARD_FLAGS if getattr(args, key) is not None})
    fields.update({"kind": fields.get("kind", "dense"), "model": args.model or fields.get("model")})
    if not fields["model"]:
        raise ValueError("pass --model <tvr-rl train output>, or --reward <a reward config with a model>")
    try:
        return RewardSpec(**fields)
    except TypeError as err:
        raise ValueError(f"--reward {args.reward}: {err}") from None


def _add_evaluate(sub) -> None:
    p = sub.add_parser("evaluate", help="measure reward quality (VOC, AUROC) and draw the paper's progress figures")
    p.add_argument("--model", help="a tvr-rl train output (directory or checkpoint.pt); default: --reward's model")
    p.add_argument(
        "--reward",
        help="a reward config to evaluate, e.g. recipes/sac/reward/dense.yaml (the documented method); the flags "
        "below override its fields",
    )
    p.add_argument("--demos", required=True, help="demos to score (held-out experts, inexpert)")
    p.add_argument("--failures", help="failed trajectories (e.g. tvr-rl demo --policy failing)")
    p.add_argument(
        "--out",
        required=True,
        help="report directory (metrics.json, progress.csv, PNGs); must not exist, or pass --overwrite",
    )
    p.add_argument("--device", default="cpu", help="where the model runs: cpu (default), cuda, cuda:1, auto")
    p.add_argument(
        "--distance",
        choices=DISTANCES,
        metavar="DISTANCE",
        help="the latent distance d of Eq. (1): %(choices)s (default: l2)",
    )
    p.add_argument("--allow-resize", action="store_true", help="score demos whose image size differs from the model's")
    p.add_argument(
        "--novelty-weight",
        type=float,
        help="w of the novelty-discounted progress p - w*max(0, ln(e/e_ref)) (ours; default 2 for --novelty recon, "
        "1 for demo; 0 = the paper's Eq. (1) alone)",
    )
    p.add_argument(
        "--novelty",
        choices=NOVELTIES,
        metavar="NOVELTY",
        help="how novelty e is measured (ours): recon = the autoencoder's reconstruction error, demo = the image "
        "distance to the nearest demo frame",
    )
    p.add_argument(
        "--demo-weight",
        type=float,
        default=None,
        help="v of the near-goal demo discount p - v*clip(p_eq1,0,1)*max(0, ln(e_demo/(kappa*demo_ref))) (ours; the SAC recipe's "
        "reward.demo_weight; default 0: off)",
    )
    p.add_argument("--demo-tolerance", type=float, default=None, help="kappa of that discount (ours; default 1)")
    p.add_argument("--demo-mode", default=None, choices=("subtract", "scale"), help="how that discount applies (ours)")
    p.add_argument(
        "--demo-modality",
        default=None,
        choices=("images", "pose"),
        help="what that discount compares with the demos' frames (ours; pose: the lap joint's B pose)",
    )
    p.add_argument(
        "--rollouts",
        type=int,
        help="also roll out each off-demo policy (random, noisy_expert, away_back, drift) N times from the task's "
        "reset distribution and score the states they visit (offdemo_* metrics, reward_landscape.png)",
    )
    p.add_argument("--rollout-horizon", type=int, help="steps per off-demo rollout (default: 100 lap joint, 150 door)")
    p.add_argument(
        "--overwrite", action="store_true", help="replace an existing --out (once the new report is complete)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_evaluate)


def _import_robosuite(args: argparse.Namespace) -> int:
    from tvr_rl.demos.robosuite_hdf5 import import_robosuite

    if not Path(args.file).is_file():
        raise FileNotFoundError(f"{args.file} is not a file; pass the demo.hdf5 robosuite wrote")
    _check_image_size(args.image_size)
    out = check_out(args.out)
    existing = sorted(p.name for p in out.glob("demo_*")) if out.is_dir() else []
    if existing and not args.overwrite:
        raise FileExistsError(
            f"{out} already holds {existing[0]}; pass --overwrite to replace its demos or choose another --out"
        )
    # import_robosuite writes into a hidden folder in --out and moves the demos in at the end: a failed import
    # leaves the old demos
    paths = import_robosuite(args.file, out, image_size=args.image_size, overwrite=True)
    print(json.dumps({"demos": len(paths), "out": str(args.out)}, indent=2))
    return 0


def _add_import_robosuite(sub) -> None:
    p = sub.add_parser(
        "import-robosuite", help="convert a robosuite demo.hdf5 (DataCollectionWrapper layout) into tvr_rl demos"
    )
    p.add_argument("file", help="demo.hdf5 written by robosuite's gather_demonstrations_as_hdf5")
    p.add_argument("--out", required=True, help="the demo directory to write (demo_XXXX/ per episode)")
    p.add_argument(
        "--image-size", type=int, default=128, help="side of the re-rendered camera images in pixels (default: 128)"
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace existing demo_XXXX/ in --out (once the import is complete)"
    )
    p.set_defaults(func=_import_robosuite)


def _export_robosuite(args: argparse.Namespace) -> int:
    from tvr_rl.demos.robosuite_hdf5 import export_robosuite

    check_out(args.out, folder=False)
    print(json.dumps({"hdf5": str(export_robosuite(args.demos, args.out))}, indent=2))
    return 0


def _add_export_robosuite(sub) -> None:
    p = sub.add_parser("export-robosuite", help="write tvr_rl door demos as a robosuite demo.hdf5")
    p.add_argument("--demos", required=True, help="a door demo directory (tvr-rl demo --task door --out)")
    p.add_argument("--out", required=True, help="the .hdf5 file to write")
    p.set_defaults(func=_export_robosuite)


def _plot(args: argparse.Namespace) -> int:
    from tvr_rl.analysis import plot_runs

    out = check_out(args.out)
    _refuse_existing(out, args.overwrite)
    result, staging = _write_staged(
        out,
        lambda staging: plot_runs(
            args.experiment, staging, metric=args.metric, aggregate=args.aggregate, seed=args.seed
        ),
    )
    names = ("curves_png", "summary_md", "summary_csv")
    print(
        json.dumps(
            {key: str(out / Path(value).relative_to(staging)) for key, value in result.items() if key in names},
            indent=2,
        )
    )
    return 0


def _add_plot(sub) -> None:
    p = sub.add_parser(
        "plot",
        help="learning curves and a summary table from SAC runs",
        description="Success rate vs env steps per reward (IQM or mean over seeds, 95% bootstrap CIs), final performance, steps to 50%/80%, probability of improvement.",
    )
    p.add_argument("experiment", help="RUNS_DIR/EXPERIMENT (holds <task>/<reward>/seed_<k>/metrics/eval.csv)")
    p.add_argument(
        "--out",
        required=True,
        help="where curves.png, summary.md and summary.csv go; must not exist, or pass --overwrite",
    )
    p.add_argument(
        "--metric",
        default="success_rate",
        help="a column of the runs' eval.csv, a ground-truth one to compare rewards fairly (default: %(default)s; "
        "e.g. progress_gt_final)",
    )
    p.add_argument(
        "--aggregate",
        default="iqm",
        choices=AGGREGATES,
        metavar="AGGREGATE",
        help="over seeds: %(choices)s (iqm: interquartile mean, robust to an outlier seed; default: %(default)s)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out (once the new one is complete)")
    p.set_defaults(func=_plot)


def _collect(args: argparse.Namespace) -> int:
    from tvr_rl.analysis import collect_runs

    out = check_out(args.out)
    _refuse_existing(out, args.overwrite)
    result, _ = _write_staged(
        out, lambda staging: collect_runs(args.runs, args.groups, staging, args.budget, task=args.task)
    )
    print(json.dumps({"out": str(out), "budget": args.budget, "groups": [vars(g) for g in result]}, indent=2))
    return 0


def _add_collect(sub) -> None:
    p = sub.add_parser(
        "collect",
        help="gather complete SAC runs, cut at an env-step budget, into one experiment for tvr-rl plot",
        description="Copy each chosen run's metrics/eval.csv, its rows up to --budget env steps, to "
        "OUT/<task>/<name>/seed_<k>/metrics/eval.csv. A run that has not reached the budget is left out (and "
        "counted): a figure never mixes finished and unfinished runs. A name given more than once pools its groups "
        "into one row of the figure, the n-th repeat's seed k written as seed_<100 n + k>.",
    )
    p.add_argument(
        "groups",
        nargs="+",
        metavar="NAME=EXPERIMENT/REWARD[:SEEDS]",
        help="runs of RUNS/EXPERIMENT/<task>/REWARD (all seeds, or the comma-separated SEEDS), shown as NAME",
    )
    p.add_argument("--runs", required=True, help="the recipe's runs_dir, e.g. docs/results/lap_joint_sac/runs")
    p.add_argument("--budget", required=True, type=int, help="env steps: rows up to it, of the runs that reached it")
    p.add_argument("--out", required=True, help="the experiment folder to write; must not exist, or pass --overwrite")
    p.add_argument("--task", default="lap_joint", help="the runs' task folder (default: %(default)s)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out (once the new one is complete)")
    p.set_defaults(func=_collect)


COMMANDS: list[Callable] = [
    _add_demo,
    _add_import_robosuite,
    _add_export_robosuite,
    _add_sample,
    _add_train,
    _add_evaluate,
    _add_collect,
    _add_plot,
]


class OneLineParser(argparse.ArgumentParser):
    """argparse's parser with a usage error on one line (``tvr-rl train: error: ...; see tvr-rl train --help``),
    exit 2, instead of the usage block before it. The command's subparsers are of this class too, and the recipes'
    parsers (``recipes/quickstart.py``)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}; see {self.prog} --help\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="tvr-rl", description="Dense rewards from demonstrations with TVFS, on TorchRL.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {tvr_rl.__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in COMMANDS:
        add(sub)
    for command_parser in sub.choices.values():
        command_parser.set_defaults(command_parser=command_parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args, extra = build_parser().parse_known_args(argv)
    if extra:  # argparse would name the top-level parser; the command's own usage is the one to read
        args.command_parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return args.func(args)
    except (
        ValueError,
        FileNotFoundError,
        FileExistsError,
        KeyError,
        OSError,
        MissingExtraError,
        FolderInUseError,
    ) as err:
        print(f"tvr-rl {args.command}: error: {one_line(err)}", file=sys.stderr)
        return 2


def one_line(err: BaseException) -> str:
    """The message of ``err`` on one line: a KeyError's text without its quotes (or, for a bare key, which key is
    missing where), an OS error with its path."""
    if isinstance(err, KeyError) and len(err.args) == 1 and isinstance(err.args[0], str) and " " in err.args[0]:
        text = err.args[0]  # a message of ours
    elif isinstance(err, KeyError):
        key = err.args[0] if len(err.args) == 1 else err.args
        frame = traceback.extract_tb(err.__traceback__)[-1] if err.__traceback__ else None
        where = f" (KeyError in {frame.name}, {Path(frame.filename).name}:{frame.lineno})" if frame else ""
        text = (
            f"missing key {key!r}{where}: an input lacks a field this command reads; check that each path is what "
            "its option asks for (--help), or write the file again with the command that makes it"
        )
    elif isinstance(err, OSError) and err.strerror and err.filename:
        text = f"{err.filename}: {err.strerror} (errno {err.errno}); check the path and its permissions"
    else:
        text = str(err)
    return " ".join(text.split())


if __name__ == "__main__":
    sys.exit(main())
