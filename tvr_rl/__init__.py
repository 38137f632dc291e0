"""tvr_rl: learn dense rewards for contact-rich manipulation from one or two demonstrations, on TorchRL."""

__version__ = "0.1.0"
