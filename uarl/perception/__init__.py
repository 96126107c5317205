"""Perception: the camera frame (and the speedometer) -> the road and object affordances.

Direct perception (DeepDriving, Conditional Affordance Learning): a small CNN reads the
quantities of ``uarl.scenario.affordances`` from the 64 x 64 frame; it is trained supervised on
the simulator's labels, on expert driving with correlated noise injected into its commands
(DART, Laskey et al. 2017: the states the expert alone never visits, off-centre and at odd
headings and speeds). The RL agent with ``algo.encoder: perception`` observes the network's
predictions and its speed, never a label (``uarl.rl.encoder.PerceptionObservation``).

* ``data``:  the noise-injected rollouts (frames, speed, labels, the expert's command);
* ``model``: the CNN, its training, held-out R^2 / AUROC per affordance, and the frozen encoder.
"""
