"""The ``tvr-rl`` command: one subcommand per stage of the pipeline (see ``docs/index.md``)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable


def _demo(args: argparse.Namespace) -> int:
    from tvr_rl.demos.collect import record_demos

    options = {"horizon": args.horizon} if args.horizon else {}
    options["camera"] = not args.no_camera
    if not args.no_camera:
        options["image_size"] = args.image_size
    summary = record_demos(
        args.task, args.policy, args.out, episodes=args.episodes, seed=args.seed, env_options=options,
        overwrite=args.overwrite, progress=not args.quiet,
    )
    print(json.dumps(summary, indent=2))
    return 0


def _add_demo(sub) -> None:
    p = sub.add_parser("demo", help="record scripted demonstrations", description="Record scripted demonstrations, one demo_XXXX/ per episode, plus summary.json.")
    p.add_argument("--task", required=True, choices=["lap_joint", "door"])
    p.add_argument("--policy", default="expert", help="expert, inexpert or failing")
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--seed", type=int, default=0, help="episode i uses seed + i")
    p.add_argument("--image-size", type=int, default=128, help="side of the square camera images in pixels")
    p.add_argument("--no-camera", action="store_true", help="record without pixels/depth (faster)")
    p.add_argument("--horizon", type=int, default=None, help="episode length limit (default: the task's)")
    p.add_argument("--out", required=True, help="directory to write (must not exist, or pass --overwrite)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_demo)


COMMANDS: list[Callable] = [_add_demo]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tvr-rl", description="Dense rewards from demonstrations with TVFS, on TorchRL.")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in COMMANDS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError, FileExistsError) as err:
        print(f"tvr-rl {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
