"""Find and load the YAML files under ``config/``.

The same files serve a source checkout (``<repo>/config``) and an installed
package (``<prefix>/share/gatgs_ros/config``), so every default lives in YAML and
nowhere in code.  ``GATGS_CONFIG_DIR`` overrides the search.
"""

from __future__ import annotations

import copy
import os
import sys
from pathlib import Path

import yaml

PACKAGE = "gatgs_ros"


def _candidates():
    env = os.environ.get("GATGS_CONFIG_DIR")
    if env:
        yield Path(env)
    yield Path(__file__).resolve().parent.parent / "config"
    yield Path(sys.prefix) / "share" / PACKAGE / "config"
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            yield Path(prefix) / "share" / PACKAGE / "config"


def config_dir() -> Path:
    """Return the first existing config folder: env override, source tree, prefix."""
    for path in _candidates():
        if path.is_dir():
            return path
    raise FileNotFoundError("no gatgs_ros config folder found (set GATGS_CONFIG_DIR)")


def share_dir() -> Path:
    """Return the folder holding ``config/`` and ``models/`` (source or share)."""
    return config_dir().parent


def deep_update(base: dict, overrides: dict) -> dict:
    """Return a copy of ``base`` with ``overrides`` merged in, nested dicts recursively."""
    out = copy.deepcopy(base)
    for key, value in (overrides or {}).items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_update(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def load_yaml(path) -> dict:
    """Read one YAML mapping, with a clear error for a missing or malformed file."""
    path = Path(path)
    try:
        with path.open() as fh:
            data = yaml.safe_load(fh)
    except FileNotFoundError:
        raise FileNotFoundError(f"config file not found: {path}") from None
    except yaml.YAMLError as err:
        raise ValueError(f"malformed YAML in {path}: {err}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f"{path} must hold a mapping at the top level")
    return data


ROS_PARAMETERS = "ros__parameters"


def is_params_file(doc: dict) -> bool:
    """Tell whether ``doc`` has a ROS 2 params file's layout (``<node>: ros__parameters:``)."""
    return bool(doc) and all(isinstance(v, dict) and ROS_PARAMETERS in v
                             for v in doc.values())


def node_parameters(doc: dict, path="") -> dict:
    """Return the parameters of a ROS 2 params file with one node entry (e.g. ``/**``).

    ``{"/**": {"ros__parameters": {...}}}`` gives the inner mapping, as the
    node sees it.  Raises ``ValueError`` for any other layout.
    """
    if not is_params_file(doc) or len(doc) != 1:
        raise ValueError(f"{path or 'config'} must be a ROS 2 params file with one node "
                         f"entry ('/**:' then '{ROS_PARAMETERS}:')")
    (entry,) = doc.values()
    if set(entry) != {ROS_PARAMETERS} or not isinstance(entry[ROS_PARAMETERS], dict):
        raise ValueError(f"{path or 'config'}: the node entry must hold only a "
                         f"'{ROS_PARAMETERS}' mapping")
    return entry[ROS_PARAMETERS]


def load_node_config(name: str, overrides: dict = None) -> dict:
    """Load the parameters of node params file ``config/<name>.yaml`` (agent, grid_sim).

    The file is a ROS 2 params file (``/**: ros__parameters: ...``, so
    ``--ros-args --params-file`` takes it); this returns the mapping inside, the
    node's parameters and their defaults, with ``overrides`` merged in.
    """
    path = config_dir() / f"{name}.yaml"
    return deep_update(node_parameters(load_yaml(path), path), overrides or {})


def load_config(name: str, overrides: dict = None) -> dict:
    """Load ``config/<name>.yaml`` and merge ``overrides`` into it.

    A node's params file (see :func:`load_node_config`) gives its parameters.
    """
    path = config_dir() / f"{name}.yaml"
    doc = load_yaml(path)
    if is_params_file(doc):
        doc = node_parameters(doc, path)
    return deep_update(doc, overrides or {})


def load_preset(name: str, section: str, preset: str, overrides: dict = None) -> dict:
    """Resolve ``config/<name>.yaml``'s ``section`` for one of its ``presets``.

    The section's keys are the defaults, ``presets[preset]`` is merged over them,
    then the ``overrides`` that are not ``None`` (unset command-line flags).
    Raises ``KeyError`` naming the known presets for an unknown one.
    """
    cfg = load_config(name)[section]
    presets = cfg.pop("presets")
    if preset not in presets:
        raise KeyError(f"unknown {section} preset {preset!r}; known: {', '.join(presets)}")
    cfg = deep_update(cfg, presets[preset])
    cfg = deep_update(cfg, {k: v for k, v in (overrides or {}).items() if v is not None})
    cfg["preset"] = preset
    return cfg
