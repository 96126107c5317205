"""Moved to ``uarl.procedures.pilot`` (the study's procedures live above ``uarl.rl``)."""

import sys

if __name__ == "__main__":
    sys.exit("error: uarl.rl.pilot moved: run python -m uarl.procedures.pilot instead")
raise ImportError("uarl.rl.pilot moved to uarl.procedures.pilot: import it from there")
