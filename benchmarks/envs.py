"""Control steps/s of LapJointEnv against a bare PyBullet loop doing the same physics and render.

The baseline builds the same world (through ``LapJointSim``, untimed) and then, per control step,
calls PyBullet directly: move the constraint, 12 substeps each reading the constraint wrench, read
pose and velocity, render RGB + depth. The ratio is our wrapper's overhead (target >= 0.9x): TorchRL
tensordicts, the observation dict, progress/success and ``sim_state`` serialization (rows "no state" build the env with
``sim_state=False``, as RL does).

    python benchmarks/envs.py [--steps 300] [--sizes 64 128 256]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pybullet as p
import torch
from tensordict import TensorDict

from tvr_rl.envs import make_env
from tvr_rl.envs.lap_joint import CAMERA_FAR, CAMERA_NEAR, MAX_FORCE, SUBSTEPS


def bare_loop(sim, steps: int, camera: bool) -> float:
    c, s = sim.client, sim.image_size
    sim.reset(np.random.default_rng(0))
    pos, quat = p.getBasePositionAndOrientation(sim.beam_b, physicsClientId=c)
    target = np.array(pos)
    start = time.perf_counter()
    for i in range(steps):
        target[0] += 0.001 * (1 if (i // 20) % 2 else -1)
        p.changeConstraint(
            sim.constraint, target.tolist(), jointChildFrameOrientation=quat, maxForce=MAX_FORCE, physicsClientId=c
        )
        for _ in range(SUBSTEPS):
            p.stepSimulation(physicsClientId=c)
            p.getConstraintState(sim.constraint, physicsClientId=c)
        p.getBasePositionAndOrientation(sim.beam_b, physicsClientId=c)
        p.getBaseVelocity(sim.beam_b, physicsClientId=c)
        if camera:
            _, _, rgba, depth, _ = p.getCameraImage(
                s,
                s,
                sim._view,
                sim._proj,
                renderer=p.ER_TINY_RENDERER,
                flags=p.ER_NO_SEGMENTATION_MASK,
                shadow=0,
                physicsClientId=c,
            )
            d = np.asarray(depth).reshape(s, s, 1)
            _ = np.asarray(rgba, dtype=np.uint8).reshape(s, s, 4)[..., :3]
            _ = CAMERA_FAR * CAMERA_NEAR / (CAMERA_FAR - (CAMERA_FAR - CAMERA_NEAR) * d)
    return steps / (time.perf_counter() - start)


def env_loop(env, steps: int) -> float:
    env.set_seed(0)
    env.reset()
    action = torch.zeros(6)
    start = time.perf_counter()
    for i in range(steps):
        action[0] = 0.1 * (1 if (i // 20) % 2 else -1)
        env.step(TensorDict({"action": action}, []))
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 128, 256])
    parser.add_argument("--repeats", type=int, default=3, help="best of N for each measurement")
    args = parser.parse_args()
    torch.set_num_threads(1)
    configs = [("no camera", False, 64, True), ("no cam, no state", False, 64, False)]
    for size in args.sizes:
        configs += [(f"camera {size} px", True, size, True), (f"{size} px, no state", True, size, False)]
    print(f"{'setting':<18}{'env steps/s':>13}{'bare steps/s':>14}{'ratio':>8}")
    for label, camera, size, state in configs:
        env = make_env("lap_joint", camera=camera, image_size=size, horizon=10**6, sim_state=state)
        ours = max(env_loop(env, args.steps) for _ in range(args.repeats))
        bare = max(bare_loop(env.sim, args.steps, camera) for _ in range(args.repeats))
        print(f"{label:<18}{ours:>13.1f}{bare:>14.1f}{ours / bare:>8.2f}")
        env.close()


if __name__ == "__main__":
    main()
