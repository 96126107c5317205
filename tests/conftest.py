import os

import pytest

# Frames must be real whatever the user's video driver; tests never set "dummy" globally
# (one test sets it in a subprocess on purpose).
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")


def assert_not_blank(image):
    """A camera frame shows something: several colours and real contrast."""
    import numpy as np

    assert image.dtype == np.uint8
    assert image.std() > 10, "frame is (nearly) uniform"
    colours = np.unique(image.reshape(image.shape[0], -1).T, axis=0)
    assert len(colours) >= 3, f"frame has only {len(colours)} colours"


@pytest.fixture
def tiny_collect():
    from uarl.scenario.data import CollectConfig

    return CollectConfig(maps=("track", "oval"), episodes_per_map=1, image_size=64, seed=0, env_kwargs={"duration": 4.0}, workers=1)
