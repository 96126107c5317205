"""The study's procedures: what is run *around* the RL runs, above the agent and the analysis.

* ``tuning``: choosing the agent on the baseline only, on seeds disjoint from the studies' (``results/tuning``);
* ``pilot``: a study's dose pilot, the on-policy doses and paired spread its protocol fixes (``results/pilot``);
* ``probe``: linear read-outs of what an observation holds about the scene;
* ``deployment``: the deployment gates on final policies; ``anatomy``: how final policies end their episodes.

They read the configuration, the stages, the records and the analysis, and train through ``uarl.rl``; nothing in
``uarl.rl`` or ``uarl.analysis`` imports them.
"""

import sys

from uarl.artifacts import ArtifactError

USER_ERRORS = (ValueError, FileNotFoundError, ArtifactError)
"""What a procedure's command line reports in one line (bad options, a missing or corrupt file): every other
exception is a bug and keeps its traceback."""


def failed(e: Exception) -> int:
    """The one ending of every procedure's command line on a ``USER_ERRORS``: ``error: ...`` on stderr, status 2."""
    print(f"error: {e}", file=sys.stderr)
    return 2
