"""FLOPs per image of the reward model's parts (torch.utils.flop_counter), at 64 and 128 px, rgbd.

python docs/notes/benchmarks/reward_flops.py
"""

import torch
from torch.utils.flop_counter import FlopCounterMode

from tvr_rl.models import TemporalVariantModel


def mflop(module, *args, **kwargs) -> float:
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        module(*args, **kwargs)
    return counter.get_total_flops() / 1e6


for size in (64, 128):
    model = TemporalVariantModel("rgbd", image_size=size).eval()
    pixels, depth = torch.rand(1, size, size, 3), torch.rand(1, size, size, 1)
    encoder = mflop(model.static_encoder, pixels=pixels, depth=depth)
    decoder = mflop(model.static_decoder, torch.rand(1, 64))
    print(f"{size} px: static encoder {encoder:.1f} MFLOP/image, decoder {decoder:.1f} MFLOP/image")
