"""Where a run's case comes from: MovingAI files or a preset and seed.

``grid_sim`` loads the whole case; an agent loads the same source only to read its
own goal, as a robot is handed its task, and keeps nothing about other robots.
A preset and seed name case ``case_index`` of ``generate_cases(preset, ., seed)``,
the same case ``gatgs cases --preset P --seed S`` writes as file ``case_index``.
"""

from __future__ import annotations

from typing import Optional

from gatgs_ros.core.cases import Case, InvalidCaseError
from gatgs_ros.presets import generate_cases, get_preset


class CaseInputError(ValueError):
    """The parameters name no usable case (one clear line for the log)."""


def describe(map_file: str = "", scen_file: str = "", agents: int = 0, preset: str = "",
             seed: int = 0, case_index: int = 0) -> str:
    """Return a short human name of the case source."""
    if preset:
        return f"preset {preset} seed {seed} case {case_index}"
    return f"{map_file} + {scen_file} ({agents or 'all'} agents)"


def load_case(map_file: str = "", scen_file: str = "", agents: int = 0, preset: str = "",
              seed: int = 0, case_index: int = 0) -> Case:
    """Load the case; raise :class:`CaseInputError` naming the problem."""
    if preset and (map_file or scen_file):
        raise CaseInputError("give either a preset or map + scen files, not both")
    try:
        if preset:
            get_preset(preset)
            if case_index < 0:
                raise CaseInputError(f"case_index must be >= 0, got {case_index}")
            return generate_cases(preset, case_index + 1, int(seed))[case_index]
        if not (map_file and scen_file):
            raise CaseInputError("no case: give map and scen files, or a preset")
        return _load_movingai(map_file, scen_file, int(agents))
    except CaseInputError:
        raise
    except KeyError as err:
        raise CaseInputError(str(err.args[0]) if err.args else str(err)) from None
    except (OSError, ValueError, InvalidCaseError) as err:
        raise CaseInputError(str(err)) from None


def _load_movingai(map_file: str, scen_file: str, agents: int) -> Case:
    from gatgs_ros.core import movingai

    # MovingAI scenarios may put a start on another agent's goal: allowed here.
    return movingai.load_case(map_file, scen_file, agents if agents > 0 else None,
                              allow_overlap=True)


def goal_of(case: Case, robot_id: int) -> Optional[tuple]:
    """Return robot ``robot_id``'s goal, ``None`` when the case has no such robot."""
    if not 0 <= int(robot_id) < case.num_agents:
        return None
    return case.goals[int(robot_id)]
