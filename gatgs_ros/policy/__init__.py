"""The GAT-GS policy (paper section 4): observation, network, selection, switching, simulator.

Public entry points: :class:`~gatgs_ros.policy.api.Policy`,
:class:`~gatgs_ros.policy.api.AgentBrain` (one robot),
:class:`~gatgs_ros.policy.api.Planner` (all robots of a case) and
:func:`~gatgs_ros.policy.simulator.simulate`.  They are imported on first use,
so code that needs only the torch-free modules (``observation``, ``selection``,
``switching``; grid_sim among them) does not pay for importing torch.
"""

from importlib import import_module

_EXPORTS = {"AgentBrain": "api", "Planner": "api", "Policy": "api", "StepResult": "api",
            "EpisodeResult": "simulator", "simulate": "simulator"}


def __getattr__(name):
    """Import a public entry point from its module on first use."""
    if name in _EXPORTS:
        return getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
