"""Declare a YAML config's keys as ROS parameters so ``--ros-args -p`` overrides them.

Defaults live in ``config/<node>.yaml``; this module only carries them over.  A
nested mapping becomes dotted names (``a: {b: 1}`` -> ``a.b``).  ROS cannot infer
the type of an empty list, so the caller names the element type of those keys;
an empty list that nobody overrides reads back as ``[]``.

ROS applies ``-p`` and ``--params-file`` values as parameter overrides, which only
take effect for declared names; :func:`check_overrides` refuses the others, so a
misspelled key is an error instead of being silently ignored.
"""

from __future__ import annotations

import difflib
from typing import Any, Dict, Iterable, List, Mapping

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


# Parameters rclpy declares on every node itself (time source, type description
# service); the node's own declared parameters count as known too.
ROS_OWN_PARAMETERS = ("use_sim_time", "start_type_description_service")


class UnknownParameterError(ValueError):
    """An override (``-p`` or a params file) names a parameter the node does not have."""


def unknown_overrides(node, cfg: Mapping[str, Any], also: Iterable[str] = ()) -> List[str]:
    """Return the override names that are no key of ``cfg`` (flat names) nor ROS's own.

    The overrides are what rcl resolved for this node from ``-p`` and the params
    files whose node entry matches it, plus the constructor's ``parameter_overrides``
    (pass their names, or any other accepted names, as ``also``).  rclpy keeps them
    in ``Node._parameter_overrides`` and offers no public accessor: the only public
    route, ``automatically_declare_parameters_from_overrides``, would declare them
    untyped on the node.
    """
    overrides = getattr(node, "_parameter_overrides", None)
    if overrides is None:
        raise RuntimeError("rclpy.node.Node has no _parameter_overrides: cannot check "
                           "the parameters given")
    known = set(_flatten(cfg)) | set(ROS_OWN_PARAMETERS) | set(also)
    known |= set(node.list_parameters([], 0).names)
    return sorted(name for name in overrides if name not in known)


def check_overrides(node, cfg: Mapping[str, Any], label: str = None,
                    also: Iterable[str] = ()) -> None:
    """Raise :class:`UnknownParameterError` naming every unknown override (see above).

    The message names the node (``label``: its config's name, default the node's
    name), each unknown key and the closest known key when one is close.
    """
    unknown = unknown_overrides(node, cfg, also)
    if not unknown:
        return
    names = sorted(_flatten(cfg))
    parts = []
    for name in unknown:
        close = difflib.get_close_matches(name, names, n=1)
        parts.append(f"'{name}'" + (f" (did you mean '{close[0]}'?)" if close else ""))
    plural = "s" if len(unknown) > 1 else ""
    label = label or node.get_name()
    raise UnknownParameterError(f"unknown parameter{plural} of {label}: {', '.join(parts)}; "
                                f"its parameters are the keys of config/{label}.yaml")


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
        elif value == "":
            value = "''"  # rcl refuses an empty override
        out += ["-p", f"{key}:={value}"]
    return out
