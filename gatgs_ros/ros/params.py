"""Declare a YAML config's keys as ROS parameters so ``--ros-args -p`` overrides them.

Defaults live in ``config/<node>.yaml``; this module only carries them over.  A
nested mapping becomes dotted names (``a: {b: 1}`` -> ``a.b``).  ROS cannot infer
the type of an empty list, so the caller names the element type of those keys;
an empty list that nobody overrides reads back as ``[]``.
"""

from __future__ import annotations

from typing import Any, Dict, List, Mapping

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.parameter import Parameter

_ARRAY_TYPES = {
    int: Parameter.Type.INTEGER_ARRAY,
    float: Parameter.Type.DOUBLE_ARRAY,
    str: Parameter.Type.STRING_ARRAY,
    bool: Parameter.Type.BOOL_ARRAY,
}


def _flatten(cfg: Mapping[str, Any], prefix: str = "") -> Dict[str, Any]:
    out = {}
    for key, value in cfg.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def declare_config(node, cfg: Mapping[str, Any],
                   list_types: Mapping[str, type] = None) -> Dict[str, Any]:
    """Declare every key of ``cfg`` on ``node``; return the values in effect (flat names).

    ``list_types`` maps the names whose default is an empty list to the Python
    element type (``int``, ``float``, ``str``, ``bool``).  Values of float keys
    given as integers on the command line are converted back to float.
    """
    list_types = dict(list_types or {})
    values = {}
    for name, default in _flatten(cfg).items():
        if isinstance(default, (list, tuple)) and not default:
            if name not in list_types:
                raise ValueError(f"config key {name!r} is an empty list: name its element type")
            node.declare_parameter(name, _ARRAY_TYPES[list_types[name]])
            try:
                value = node.get_parameter(name).value
            except ParameterUninitializedException:
                value = []
            values[name] = list(value) if value is not None else []
            continue
        if default is None:
            raise ValueError(f"config key {name!r} is null: give it a typed default")
        if isinstance(default, float):
            node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True))
            values[name] = float(node.get_parameter(name).value)
            continue
        node.declare_parameter(name, list(default) if isinstance(default, tuple) else default)
        value = node.get_parameter(name).value
        if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
            value = list(value)
        values[name] = value
    return values


def ros_args(params: Mapping[str, Any]) -> List[str]:
    """Return the ``--ros-args -p key:=value ...`` command line that sets ``params``."""
    out = ["--ros-args"]
    for key, value in params.items():
        if isinstance(value, (list, tuple)):
            value = "[" + ",".join(str(v) for v in value) + "]"
        out += ["-p", f"{key}:={value}"]
    return out
