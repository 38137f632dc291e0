"""Latent novelty against reconstruction novelty on the off-demo metrics, tune split: the probe of issue 41 item 2.

    python docs/notes/latent_novelty/measure.py MODEL DATA TASK [ROLLOUTS_PER_POLICY] OUT_JSON

The latent novelty is ``e(s) = min_j mean((h(s) - h(d_j))^2)`` over the latents of the checkpoint's demo frames
``d_j`` (the encoder's cost, no decoder), discounted like the reconstruction novelty, ``p - w * max(0, ln(e /
e_ref))``, with ``e_ref`` the 0.9 quantile of ``e`` over the TVFS pairs' ``s_{t+1}`` (``DATA``), as ``demo_ref`` is.
README.md beside this file has the commands that made ``DATA`` and the results.
"""

from __future__ import annotations

import json
import sys
import time

import torch
from tensordict.nn import TensorDictModule

from tvr_rl.evaluation import offdemo
from tvr_rl.models.demo_distance import DemoDistance, frames_from_anchors
from tvr_rl.models.latent import latent_distance
from tvr_rl.rewards import RewardSpec
from tvr_rl.rewards.builder import LearnedReward, _inputs, load_reward_model, make_learned_reward
from tvr_rl.rewards.transforms import (
    DemoDiscount,
    LatentEmbedding,
    NoveltyDiscount,
    ProgressRewardTransform,
    RewardShaping,
)
from tvr_rl.sampling import load_pairs


class EmbedLatentError(torch.nn.Module):
    """h(s), the latent novelty e(s), and (with ``demo``) the image demo distance of the near-goal discount."""

    def __init__(self, model, demo_latents, demo=None):
        super().__init__()
        self.model, self.demo = model, demo
        self.register_buffer("demo_latents", demo_latents)

    def forward(self, **static):
        h = self.model.embed(**{k: v for k, v in static.items() if k in self.model.static_keys})
        flat = h.reshape(-1, h.shape[-1])
        e = (flat[:, None, :] - self.demo_latents[None]).pow(2).mean(-1).min(1).values.reshape(h.shape[:-1])
        return (h, e, self.demo(**static)) if self.demo is not None else (h, e)


def main() -> None:
    torch.set_num_threads(1)
    model, data, task, n, out = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5]
    loaded = load_reward_model(model)
    net, anchors = loaded.model, loaded.anchors
    frames = frames_from_anchors(anchors)
    keys = list(net.static_keys)
    with torch.no_grad():
        count = len(frames[keys[0]])
        demo_latents = torch.cat([net.embed(**{k: frames[k][i : i + 64] for k in keys}) for i in range(0, count, 64)])
        nxt = load_pairs(data)["next"]
        index = torch.linspace(0, nxt.shape[0] - 1, min(nxt.shape[0], 1024)).round().long().unique()
        _, errors = EmbedLatentError(net, demo_latents)(**{k: nxt[index].get(k) for k in keys})
    ref = torch.quantile(errors.double(), 0.9).float()
    print(f"latent_ref {float(ref):.3g} (q0.9 over {len(index)} pairs), {len(demo_latents)} demo latents", flush=True)

    def latent_reward(weight: float, demo_weight: float = 0.0) -> LearnedReward:
        demo = DemoDistance(net.static_encoder, frames) if demo_weight else None
        out_keys = ["embedding", "latent_error"] + (["demo_error"] if demo_weight else [])
        module = TensorDictModule(
            EmbedLatentError(net, demo_latents, demo), in_keys={k: k for k in keys}, out_keys=out_keys
        )
        chain = [
            LatentEmbedding(module, task=loaded.task, latent_dim=net._config["latent_dim"]),
            ProgressRewardTransform(anchors["h_0"], anchors["h_g"], in_key="embedding", out_key="progress_eq1"),
            NoveltyDiscount(weight, ref, error_key="latent_error", in_key="progress_eq1", out_key="progress"),
        ]
        if demo_weight:
            chain.append(DemoDiscount(demo_weight, anchors["demo_ref"], error_key="demo_error", eq1_key="progress_eq1"))
        spec = RewardSpec(kind="dense", model=model, novelty_weight=0.0)
        return LearnedReward(chain, RewardShaping("progress"), task=loaded.task, inputs=_inputs([loaded], task, [spec]))

    def spec_reward(**fields) -> LearnedReward:
        return make_learned_reward(RewardSpec(kind="dense", model=model, **fields), task=task)

    start = time.time()
    runs = offdemo.offdemo_rollouts(task, n, image_size=int(net.config["image_size"]), split="tune")
    print(f"{len(runs)} rollouts in {time.time() - start:.0f} s", flush=True)
    variants = {
        "eq1": spec_reward(novelty_weight=0.0),
        "recon w2": spec_reward(novelty_weight=2.0),
        "latent w1": latent_reward(1.0),
        "latent w2": latent_reward(2.0),
    }
    if task == "lap_joint":  # the documented lap-joint reward has the near-goal demo discount too
        variants["latent w2 + demo v2"] = latent_reward(2.0, 2.0)
        variants["recon w2 + demo v2 (documented)"] = spec_reward(novelty_weight=2.0, demo_weight=2.0)
    scale = float(latent_distance(anchors["h_0"], anchors["h_g"], "l2"))
    metrics = {}
    for name, reward in variants.items():
        m = offdemo.offdemo_metrics(offdemo.score_rollouts(reward, runs, model=net), scale)
        metrics[name] = {k: m[f"offdemo_{k}"] for k in ("spearman", "far_high", "away_rewarded")}
        row = metrics[name]
        print(f"{name:<34} spearman {row['spearman']:+.3f}  far_high {row['far_high']:.3f}  "
              f"away_rewarded {row['away_rewarded']:.3f}", flush=True)  # fmt: skip
    result = {"model": model, "data": data, "task": task, "rollouts_per_policy": n, "split": "tune"}
    result.update(latent_ref=float(ref), metrics=metrics)
    with open(out, "w") as f:
        json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
