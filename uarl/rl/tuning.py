"""Moved to ``uarl.procedures.tuning`` (the study's procedures live above ``uarl.rl``)."""

import sys

if __name__ == "__main__":
    sys.exit("error: uarl.rl.tuning moved: run python -m uarl.procedures.tuning instead")
raise ImportError("uarl.rl.tuning moved to uarl.procedures.tuning: import it from there")
