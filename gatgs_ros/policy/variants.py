"""The variants of paper section 5.3 as configurations of one code path.

``config/policy.yaml`` defines each variant by flags (see its ``variants:``
section): GAT-GS, GAT-S (no path channel, quadrants from the goal only), GAT-G
(every FOV neighbour, no selection), GAT-GS-noS (no strategy switch, GAT-GS
weights), the GNN baseline (K-tap graph filter over every agent in
communication range) and MAGAT-B (key-query attention, 32-feature bottleneck,
skip concatenation).  :func:`variant_from_config` merges a variant's ``model:`` over
the shared one and validates the result.

``architecture`` is what the weights depend on (model sizes, aggregator, path
channel); two variants with the same architecture can share a checkpoint.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any, Dict, Mapping

from gatgs_ros.config import deep_update

from .observation import fov_shape, half_widths
from .selection import SELECTIONS
from .switching import ROUTES

GAT, GRAPH_FILTER, MAGAT = "gat", "graph_filter", "magat"  # the aggregators
AGGREGATORS = (GAT, GRAPH_FILTER, MAGAT)
QUADRANT_SOURCES = ("goal_and_path", "goal")


@dataclass(frozen=True)
class VariantConfig:
    """One resolved variant: behaviour flags plus the full model configuration."""

    name: str
    use_path_channel: bool
    selection: str
    quadrants_from: str
    strategy_switch: bool
    aggregator: str
    comm_range: float
    weights: str
    model: Dict[str, Any] = field(repr=False)
    switching: Dict[str, Any] = field(repr=False)
    exact: Dict[str, Any] = field(repr=False)
    inference: Dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def fov(self) -> tuple:
        """The FOV ``(r_h, r_w)``."""
        return fov_shape(self.model["observation"]["fov"])

    @property
    def rounds(self) -> int:
        """Exchange rounds per step: the taps of the graph filter, else one."""
        if self.aggregator == GRAPH_FILTER:
            return int(self.model["graph_filter"]["taps"])
        return 1

    def architecture(self) -> Dict[str, Any]:
        """Return what the weights depend on (compared when a checkpoint is loaded)."""
        model = copy.deepcopy(self.model)
        keep = {"observation", "cnn", "mlp",
                self.aggregator}
        return {"aggregator": self.aggregator, "use_path_channel": self.use_path_channel,
                "model": {k: v for k, v in model.items() if k in keep}}

    def to_dict(self) -> Dict[str, Any]:
        """Return a JSON-able copy (for results and checkpoints)."""
        return {"name": self.name, "use_path_channel": self.use_path_channel,
                "selection": self.selection, "quadrants_from": self.quadrants_from,
                "strategy_switch": self.strategy_switch, "aggregator": self.aggregator,
                "comm_range": self.comm_range, "weights": self.weights,
                "model": copy.deepcopy(self.model), "switching": dict(self.switching),
                "exact": dict(self.exact), "inference": dict(self.inference)}


def _check(cfg: VariantConfig) -> None:
    m = cfg.model
    if cfg.selection not in SELECTIONS:
        raise ValueError(f"variant {cfg.name}: selection must be one of {SELECTIONS}")
    if cfg.aggregator not in AGGREGATORS:
        raise ValueError(f"variant {cfg.name}: aggregator must be one of {AGGREGATORS}")
    if cfg.quadrants_from not in QUADRANT_SOURCES:
        raise ValueError(f"variant {cfg.name}: quadrants_from must be one of "
                         f"{QUADRANT_SOURCES}")
    if cfg.quadrants_from == "goal_and_path" and not cfg.use_path_channel:
        raise ValueError(f"variant {cfg.name}: quadrants from the path need the path channel")
    fov_shape(m["observation"]["fov"])
    if len(m["cnn"]["channels"]) != 3:
        raise ValueError("the CNN has three Conv-BN-ReLU-MaxPool modules (section 4.3)")
    h = int(m["cnn"]["features"])
    if cfg.aggregator == GAT and int(m["gat"]["heads"]) * int(m["gat"]["head_features"]) != h:
        raise ValueError(f"variant {cfg.name}: gat.heads * gat.head_features must equal "
                         f"cnn.features ({h}) so that skipping the aggregation is defined")
    if cfg.selection == "quadrant_counterfactual" and cfg.aggregator != GAT:
        raise ValueError(f"variant {cfg.name}: counterfactual selection needs the gat "
                         "aggregator (the MLP must accept the CNN feature directly)")
    if cfg.selection == "comm_range":
        hr, hc = half_widths(m["observation"]["fov"])
        if not 0 < cfg.comm_range <= min(hr, hc):
            raise ValueError(f"variant {cfg.name}: comm_range must be in (0, {min(hr, hc)}] "
                             "(agents only know the agents in their FOV)")
    sw = cfg.switching
    if int(sw["delta"]) < 0 or int(sw["eta"]) < 1:
        raise ValueError("switching needs delta >= 0 and eta >= 1")
    if sw["route"] not in ROUTES:
        raise ValueError(f"variant {cfg.name}: switching.route must be one of {ROUTES}")


def variant_from_config(doc: Mapping[str, Any], name: str) -> VariantConfig:
    """Build and check variant ``name`` of ``doc`` (``config/policy.yaml``'s mapping)."""
    variants = doc.get("variants", {})
    if name not in variants:
        raise KeyError(f"unknown variant {name!r}; known: {', '.join(variants)}")
    v = variants[name]
    model = deep_update(doc["model"], v.get("model", {}))
    cfg = VariantConfig(
        name=name,
        use_path_channel=bool(v["use_path_channel"]),
        selection=str(v["selection"]),
        quadrants_from=str(v.get("quadrants_from", "goal_and_path")),
        strategy_switch=bool(v["strategy_switch"]),
        aggregator=str(v["aggregator"]),
        comm_range=float(v.get("comm_range", 0)),
        weights=str(v.get("weights", name)),
        model=model,
        switching=dict(deep_update(doc["switching"], v.get("switching", {}))),
        exact=dict(doc["exact"]),
        inference=dict(doc.get("inference", {})),
    )
    _check(cfg)
    return cfg
