"""Door env speed: ``DoorEnv`` (TorchRL) against a bare robosuite loop with the same settings, in one run.

The baseline is ``robosuite.make("Door", ...)`` with the same robot, controller, control frequency,
``hard_reset=False`` and, with a camera, the same ``sideview`` RGB + depth at the same size, stepped in a
plain Python loop with random actions. ``DoorEnv`` additionally records the F/T window at physics rate,
packs ``sim_state`` and builds TensorDicts. Prints steps/s and the ratio (target >= 0.9); these rows use
``camera_quality="full"`` (robosuite's own rendering, what the bare loop renders).

A second table times ``DoorEnv``'s two camera settings against each other in alternating rounds:
``camera_quality="full"`` (before) and ``"fast"`` (after, the default), in steps/s of wall time and in steps
per CPU-second of the process (all its threads, Mesa's rasteriser threads included: what one core would
give, and much less sensitive to other jobs on the machine than wall time).

Usage::

    python benchmarks/envs_door.py                 # 128 px, 5 alternating rounds, medians
    python benchmarks/envs_door.py --image-size 64 --rounds 3
    python benchmarks/envs_door.py --image-size 64 --quality-only   # only the full-vs-fast table
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402


def make_bare_robosuite(camera: bool, image_size: int, reflections: bool = True):
    """robosuite's own Door env with the settings DoorEnv uses (camera obs through robosuite's observables)."""
    import robosuite
    from robosuite.controllers import load_composite_controller_config

    env = robosuite.make(
        "Door",
        robots="Panda",
        controller_configs=load_composite_controller_config(controller="BASIC", robot="Panda"),
        has_renderer=False,
        has_offscreen_renderer=camera,
        use_camera_obs=camera,
        use_object_obs=True,
        reward_shaping=True,
        control_freq=20,
        hard_reset=False,
        ignore_done=True,
        horizon=100_000,
        camera_names="sideview",
        camera_heights=image_size,
        camera_widths=image_size,
        camera_depths=camera,
        seed=0,
    )
    if not reflections:
        env.sim.model.mat_reflectance[:] = 0.0
    env.reset()
    rng = np.random.default_rng(0)

    def run(n: int) -> None:
        for _ in range(n):
            env.step(rng.uniform(-1, 1, 7))

    return env, run


def make_door_env(camera: bool, image_size: int, reflections: bool = True, camera_quality: str = "full"):
    """``DoorEnv`` stepped through TorchRL (``step`` + ``step_mdp``) with random actions."""
    from tvr_rl.envs.door import DoorEnv

    env = DoorEnv(
        image_size=image_size,
        camera=camera,
        horizon=100_000,
        reflections=reflections,
        seed=0,
        camera_quality=camera_quality,
    )
    state = {"td": env.reset()}
    gen = torch.Generator().manual_seed(0)

    def run(n: int) -> None:
        td = state["td"]
        for _ in range(n):
            td["action"] = torch.rand(7, generator=gen) * 2 - 1
            td = env.step_mdp(env.step(td))
        state["td"] = td

    return env, run


def compare(camera: bool, image_size: int, steps: int, rounds: int, reflections: bool = True) -> tuple[float, float]:
    """Median steps/s of (bare robosuite, DoorEnv), timed in alternating rounds so both see the same load."""
    base_env, base_run = make_bare_robosuite(camera, image_size, reflections)
    ours_env, ours_run = make_door_env(camera, image_size, reflections)
    base_run(3)
    ours_run(3)  # warm up (GL context, first render)
    base, ours = [], []
    for _ in range(rounds):
        for run, out in ((base_run, base), (ours_run, ours)):
            start = time.perf_counter()
            run(steps)
            out.append(steps / (time.perf_counter() - start))
    base_env.close()
    ours_env.close()
    return float(np.median(base)), float(np.median(ours))


def compare_quality(
    image_size: int, steps: int, rounds: int, reflections: bool = True
) -> dict[str, tuple[float, float]]:
    """Median (steps/s, steps per CPU-second) of ``DoorEnv`` with ``camera_quality`` "full" and "fast"."""
    runs = {quality: make_door_env(True, image_size, reflections, quality) for quality in ("full", "fast")}
    for _, run in runs.values():
        run(3)  # warm up (GL context, first render)
    wall: dict[str, list[float]] = {quality: [] for quality in runs}
    cpu: dict[str, list[float]] = {quality: [] for quality in runs}
    for _ in range(rounds):
        for quality, (_, run) in runs.items():
            start, start_cpu = time.perf_counter(), time.process_time()
            run(steps)
            wall[quality].append(steps / (time.perf_counter() - start))
            cpu[quality].append(steps / (time.process_time() - start_cpu))
    for env, _ in runs.values():
        env.close()
    return {quality: (float(np.median(wall[quality])), float(np.median(cpu[quality]))) for quality in runs}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--camera-steps", type=int, default=15, help="camera steps per round")
    parser.add_argument("--steps", type=int, default=100, help="steps per round without camera")
    parser.add_argument("--rounds", type=int, default=5, help="alternating timing rounds (median reported)")
    parser.add_argument("--quality-only", action="store_true", help="only the camera_quality full-vs-fast table")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if not args.quality_only:
        rows = []
        for label, camera, steps, reflections in (
            ("no camera", False, args.steps, True),
            (f"camera {args.image_size}px", True, args.camera_steps, True),
            (f"camera {args.image_size}px, reflections off", True, args.camera_steps, False),
        ):
            rows.append((label, *compare(camera, args.image_size, steps, args.rounds, reflections)))
        print('DoorEnv against robosuite, camera_quality="full"')
        print(f"{'setting':<34} {'robosuite steps/s':>18} {'DoorEnv steps/s':>16} {'ratio':>6}")
        for label, base, ours in rows:
            print(f"{label:<34} {base:>18.1f} {ours:>16.1f} {ours / base:>6.2f}")
        print("target: ratio >= 0.90")
        print()
    quality_rows = []
    for label, reflections in (
        (f"camera {args.image_size}px", True),
        (f"camera {args.image_size}px, reflections off", False),
    ):
        quality_rows.append((label, compare_quality(args.image_size, args.camera_steps, args.rounds, reflections)))
    print('DoorEnv camera_quality: "full" (before) against "fast" (after)')
    print(
        f"{'setting':<34} {'full steps/s':>13} {'fast steps/s':>13} {'ratio':>6} "
        f"{'full steps/CPU-s':>17} {'fast steps/CPU-s':>17} {'ratio':>6}"
    )
    for label, res in quality_rows:
        (full, full_cpu), (fast, fast_cpu) = res["full"], res["fast"]
        print(
            f"{label:<34} {full:>13.1f} {fast:>13.1f} {fast / full:>6.2f} "
            f"{full_cpu:>17.1f} {fast_cpu:>17.1f} {fast_cpu / full_cpu:>6.2f}"
        )
    print("target: fast >= 2x full at 64 px")


if __name__ == "__main__":
    main()
