"""Smoke execution of every notebook, in order, at tiny scale (params/smoke.yaml)."""

import pytest

from uarl.notebook import notebook_names, run
from uarl.paths import paths

EXPECTED = {
    "01_data": ["fig2_steering_distribution.png", "fig2_steering_distribution.pdf", "camera_frames.png"],
}


@pytest.mark.parametrize("name", notebook_names())
def test_notebook_runs_at_smoke_scale(name):
    out = run(name, "smoke", log_output=False)
    assert out.exists()
    figures = paths("smoke").figures
    for f in EXPECTED.get(name, []):
        assert (figures / f).stat().st_size > 1000, f


def test_unknown_profile_fails_fast():
    with pytest.raises(FileNotFoundError, match="profile='nope'"):
        run("01_data", "nope")
