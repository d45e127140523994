"""lerobot-precise-labels: precise action labels for robot-free demonstrations.

Importing the package loads no simulator: the dataset contract (``contract``), the labeller
(``labelling``), the mixer and the Hub code run on datasets recorded anywhere. The simulated
scenes (``PreciseLift``, ...) are registered with robosuite when ``lerobot_precise_labels.sim.tasks``
is imported, so ``robosuite.make(env_name, **env_kwargs)`` works with our files' ``env_args``
after ``import lerobot_precise_labels.sim.tasks``.
"""

__version__ = "0.1.0"
