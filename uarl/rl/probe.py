"""Moved to ``uarl.procedures.probe`` (the study's procedures live above ``uarl.rl``)."""

import sys

if __name__ == "__main__":
    sys.exit("error: uarl.rl.probe moved: run python -m uarl.procedures.probe instead")
raise ImportError("uarl.rl.probe moved to uarl.procedures.probe: import it from there")
