"""The rows of the bench's tables: a learned method under a shield, or the PIBT baseline.

``gat_gs`` is GAT-GS under the paper's ``idle`` shield (the reproduction rows),
``gat_gs+pibt`` the same weights under CS-PIBT, ``pibt`` the non-learned
baseline; ``gat_gs+noswap`` and ``pibt+noswap`` run CS-PIBT without PIBT's swap,
``+nohindrance`` without its hindrance re-ranking.
Labels come from ``config/bench.yaml`` (``labels``, ``shield_labels``).
"""

from __future__ import annotations

from typing import Optional

from gatgs_ros.core.arbiter import BASELINE, IDLE, PIBT

ROW_SEP = "+"
# The shields a row runs under, as overrides of config/sim.yaml's shielding: idle (the
# paper's), pibt (CS-PIBT with sim.yaml's swap and hindrance settings), noswap (CS-PIBT,
# plain PIBT) and nohindrance (CS-PIBT, the orders as the robots send them).
ROW_SHIELDS = {IDLE: {"shield": IDLE}, PIBT: {"shield": PIBT},
               "noswap": {"shield": PIBT, "swap": False, "hindrance": False},
               "nohindrance": {"shield": PIBT, "hindrance": False}}
PIBT_SHIELDS = tuple(s for s, o in ROW_SHIELDS.items() if o["shield"] == PIBT)


def row_name(variant: Optional[str], shield: str) -> str:
    """Return the method name of a row: the variant (idle), ``variant+pibt``, or the baseline."""
    if variant is None:
        return BASELINE if shield == PIBT else f"{BASELINE}{ROW_SEP}{shield}"
    return variant if shield == IDLE else f"{variant}{ROW_SEP}{shield}"


def row_label(method: str, config: dict) -> str:
    """Return the label of a row: ``GAT-GS``, ``GAT-GS + CS-PIBT``, ``PIBT`` (bench.yaml)."""
    labels = config["labels"]
    if method in labels:
        return labels[method]
    variant, _, shield = method.partition(ROW_SEP)
    if shield:
        return f"{labels.get(variant, variant)} + {config['shield_labels'].get(shield, shield)}"
    return method
