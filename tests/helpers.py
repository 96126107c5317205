"""Small real artifacts for tests: IL members of a tiny network and a risk calibration."""

from pathlib import Path

import numpy as np


def tiny_il(d: Path, members: int = 2, image_size: int = 64, seed: int = 0) -> Path:
    import torch

    from uarl import artifacts, imitation, risk
    from uarl.config import ILConfig
    from uarl.model import ResNet18Dropout

    d.mkdir(parents=True, exist_ok=True)
    cfg = ILConfig(width=8)
    for k in range(members):
        torch.manual_seed(seed + k)
        imitation.save_checkpoint(ResNet18Dropout(0.3, width=8, image_size=image_size), cfg, d / imitation.member_file(k), seed=k)
    model = imitation.load_member(d, 0)[0]
    images = (np.random.default_rng(0).random((12, 3, image_size, image_size)) * 255).astype(np.uint8)
    cal = d / "calibration"
    cal.mkdir(exist_ok=True)
    info, bank = risk.calibrate(model, images, 0.3, 6, untrained_seed=123)
    artifacts.write_json(cal / risk.CALIBRATION, info)
    artifacts.save_npz(cal / risk.BANK, g=bank)
    return d
