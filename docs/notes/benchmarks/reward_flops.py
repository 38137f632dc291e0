"""FLOPs per image of the reward model's parts (torch.utils.flop_counter), at 64 and 128 px, rgbd.

python docs/notes/benchmarks/reward_flops.py
"""

import torch
from torch.utils.flop_counter import FlopCounterMode

from tvr_rl.models import TemporalVariantModel


def mflop(fn) -> float:
    with FlopCounterMode(display=False) as counter:
        fn()
    return counter.get_total_flops() / 1e6


for size in (64, 128):
    model = TemporalVariantModel("rgbd", image_size=size).eval()
    pixels, depth = torch.rand(1, size, size, 3), torch.rand(1, size, size, 1)
    with torch.no_grad():
        encoder = mflop(lambda: model.static_encoder(pixels=pixels, depth=depth))
        decoder = mflop(lambda: model.static_decoder(torch.rand(1, 64)))
    print(f"{size} px: static encoder {encoder:.1f} MFLOP/image, decoder {decoder:.1f} MFLOP/image")
