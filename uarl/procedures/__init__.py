"""The study's procedures: what is run *around* the RL runs, above the agent and the analysis.

* ``tuning``: choosing the agent on the baseline only, on seeds disjoint from the studies' (``results/tuning``);
* ``pilot``: a study's dose pilot, the on-policy doses and paired spread its protocol fixes (``results/pilot``);
* ``probe``: linear read-outs of what an observation holds about the scene;
* ``deployment``: the deployment gates on final policies; ``anatomy``: how final policies end their episodes.

They read the configuration, the stages, the records and the analysis, and train through ``uarl.rl``; nothing in
``uarl.rl`` or ``uarl.analysis`` imports them.
"""
