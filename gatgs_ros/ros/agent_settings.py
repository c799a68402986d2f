"""What an ``agent`` process resolves once at its start: parameters, robots, goals, model.

:mod:`.agent_node` builds its nodes from these; each bad input is one
:class:`~.node_runtime.NodeExit` line (exit 2), before any node exists.
"""

from __future__ import annotations

import os
from typing import Dict, List, Optional, Tuple

from rclpy.node import Node

from gatgs_ros.config import load_node_config
from gatgs_ros.core.preferences import PreferenceRule

from . import protocol
from .case_source import CaseInputError, describe, goal_of, load_case
from .node_runtime import EXIT_BAD_INPUT, NodeExit
from .params import UnknownParameterError, check_overrides, declare_config

LIST_TYPES = {"robot_ids": int, "fov": int, "goal": int}
PRECONNECT = ("all", "visible", "none")  # whose feature clients a robot makes up front
INFERENCE = ("auto", "torch", "numpy")  # how the policy runs (resolve_model)
SERVICE, TOPIC = "service", "topic"
TRANSPORTS = (SERVICE, TOPIC)  # how an asked-for embedding travels to its asker


def read_settings() -> dict:
    """Return the process's parameters: ``config/agent.yaml`` with the ``--ros-args`` overrides.

    An unknown parameter, a value of the wrong type, a bad ``preconnect``,
    ``embedding_transport`` or ``episode_id`` is one :class:`NodeExit` line.
    """
    probe = Node(f"agent_launcher_{os.getpid()}", start_parameter_services=False,
                 enable_rosout=False)
    try:
        defaults = load_node_config("agent")
        check_overrides(probe, defaults, "agent")
        settings = declare_config(probe, defaults, LIST_TYPES)
    except UnknownParameterError as err:
        raise NodeExit(EXIT_BAD_INPUT, str(err))
    except Exception as err:  # noqa: BLE001 - any bad override is one clear line
        raise NodeExit(EXIT_BAD_INPUT, f"bad parameter: {err}")
    finally:
        probe.destroy_node()
    if settings["preconnect"] not in PRECONNECT:
        raise NodeExit(EXIT_BAD_INPUT, f"preconnect must be one of {', '.join(PRECONNECT)}, "
                       f"got {settings['preconnect']!r}")
    if settings["embedding_transport"] not in TRANSPORTS:
        raise NodeExit(EXIT_BAD_INPUT, "embedding_transport must be one of "
                       f"{', '.join(TRANSPORTS)}, got {settings['embedding_transport']!r}")
    if settings["episode_id"]:
        bad = protocol.check_token(settings["episode_id"], "episode_id")
        if bad is not None:
            raise NodeExit(EXIT_BAD_INPUT, bad)
    return settings


def preference_rule(settings: dict) -> PreferenceRule:
    """Return the rule turning logits into orders (``preferences``, ``temperature``, ...).

    A bad value is one :class:`NodeExit` line.
    """
    try:
        return PreferenceRule(settings["preferences"], settings["temperature"],
                              settings["preference_seed"], settings["distance_weight"])
    except ValueError as err:
        raise NodeExit(EXIT_BAD_INPUT, f"bad preference rule: {err}")


def resolve_model(settings: dict):
    """Load the policy the settings name: ``(policy, its file or "untrained")``.

    ``inference`` picks how it runs (:data:`INFERENCE`): ``numpy`` loads the
    checkpoint's torch-free export (``model:=FILE.npz``, or the ``.npz`` beside the
    ``.pt``, made from its very bytes) and never imports torch; ``torch`` loads the
    ``.pt``; ``auto`` is ``numpy`` where the export is there.  Both give the same
    bits.  A bad model is one :class:`NodeExit` line.
    """
    from gatgs_ros.policy.api import Policy
    from gatgs_ros.policy.checkpoint import CheckpointError, ModelNotFound, resolve_model_file
    from gatgs_ros.policy.export import SUFFIX, export_path
    from gatgs_ros.settings import load_variant

    mode, model = settings["inference"], settings["model"]
    if mode not in INFERENCE:
        raise NodeExit(EXIT_BAD_INPUT, f"inference must be one of {', '.join(INFERENCE)}, "
                       f"got {mode!r}")
    overrides = {}
    if settings["fov"]:
        if len(settings["fov"]) != 2:
            raise NodeExit(EXIT_BAD_INPUT, f"fov must be [rows, cols], got {settings['fov']}")
        overrides = {"model": {"observation": {"fov": [int(x) for x in settings["fov"]]}}}
    try:
        variant = load_variant(settings["variant"], overrides)
    except (KeyError, ValueError) as err:
        raise NodeExit(EXIT_BAD_INPUT, f"bad variant/fov: {err.args[0] if err.args else err}")
    if model == "untrained":
        if mode == "numpy":
            raise NodeExit(EXIT_BAD_INPUT, "model:=untrained draws torch weights: not with "
                           "inference:=numpy")
        _limit_threads(settings, torch=True)
        return Policy.untrained(variant, int(settings["untrained_seed"]),
                                float(settings["untrained_gain"])), "untrained"
    try:
        path = resolve_model_file(variant, model)
    except ModelNotFound as err:
        raise NodeExit(EXIT_BAD_INPUT, f"{err} (model:=untrained runs random weights for a "
                       "smoke test)")
    export = path if path.suffix == SUFFIX else export_path(path)
    if mode == "torch" and path.suffix == SUFFIX:
        raise NodeExit(EXIT_BAD_INPUT, f"inference:=torch loads a .pt checkpoint, not the "
                       f"export {path}")
    source = None  # the .pt an export beside it must have been made from
    if mode == "numpy" or (mode == "auto" and export.is_file()):
        if not export.is_file():
            raise NodeExit(EXIT_BAD_INPUT, f"no torch-free export {export} for "
                           f"inference:=numpy: run gatgs export {path}")
        source, path = (path if path != export else None), export
    try:
        _limit_threads(settings, torch=path.suffix != SUFFIX)
        return Policy.load(path, variant, source), str(path)
    except (CheckpointError, ValueError) as err:
        raise NodeExit(EXIT_BAD_INPUT, f"model {path} does not fit: {err}")


def _limit_threads(settings: dict, torch: bool) -> None:
    """Give numpy's BLAS (and torch, when it runs the policy) ``math_threads`` threads."""
    from threadpoolctl import threadpool_limits

    threads = max(1, int(settings["math_threads"]))
    threadpool_limits(threads, user_api="blas")
    if torch:
        import torch as torch_module

        torch_module.set_num_threads(threads)


def robot_ids(settings: dict) -> List[int]:
    """Return the ids of the robots this process hosts (``robot_ids`` or ``robot_id``)."""
    ids = [int(i) for i in settings["robot_ids"]] or [int(settings["robot_id"])]
    bad = [i for i in ids if i < 0]
    if bad:
        raise NodeExit(EXIT_BAD_INPUT, "no robot id: set robot_id:=N or robot_ids:=[...] "
                       f"(got {ids})")
    if len(set(ids)) != len(ids):
        raise NodeExit(EXIT_BAD_INPUT, f"robot_ids has duplicates: {ids}")
    return ids


def robot_goals(settings: dict, ids: List[int]
                ) -> Tuple[Dict[int, Optional[tuple]], Optional[str]]:
    """Return each robot's goal and the case's digest (``None`` for a goal given alone)."""
    if settings["goal"]:
        if len(ids) != 1 or len(settings["goal"]) != 2:
            raise NodeExit(EXIT_BAD_INPUT, "goal:=[row, col] is for one robot; several "
                           "robots read their goals from the case")
        return {ids[0]: tuple(int(x) for x in settings["goal"])}, None
    source = {k: settings[k] for k in ("preset", "seed", "case_index", "agents")}
    source.update(map_file=settings["map"], scen_file=settings["scen"])
    try:
        case = load_case(**source)
    except CaseInputError as err:
        raise NodeExit(EXIT_BAD_INPUT, f"no goal: {err}")
    goals = {}
    for i in ids:
        goals[i] = goal_of(case, i)
        if goals[i] is None:
            raise NodeExit(EXIT_BAD_INPUT, f"robot id {i} is not in the case "
                           f"{describe(**source)} ({case.num_agents} robots)")
    return goals, protocol.case_digest(case.gmap.grid, case.starts, case.goals)
