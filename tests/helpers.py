"""Small real artifacts for tests: IL members of a tiny network and a risk calibration (``uarl.golden.tiny_il``)."""

from uarl.golden import tiny_il  # noqa: F401
