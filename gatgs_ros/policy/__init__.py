"""The GAT-GS policy (paper section 4): observation, network, selection, switching, simulator.

Public entry points: :class:`~gatgs_ros.policy.api.Policy`,
:class:`~gatgs_ros.policy.api.AgentBrain` (one robot),
:class:`~gatgs_ros.policy.api.Planner` (all robots of a case) and
:func:`~gatgs_ros.policy.simulator.simulate`.  Imports torch.
"""

from .api import AgentBrain, Planner, Policy, StepResult  # noqa: F401
from .simulator import EpisodeResult, simulate  # noqa: F401
