"""CMP: the hand-tuned hip/ankle look-up table of thesis section 3.4.2, as a plugin.

The table maps each of the 12 push states to changes of the nine walking parameters
for two steps.  It is data: ``hand.toml`` beside this file is the hand-written start,
``table.toml`` what ``polaris tune-cmp`` made from it in simulation (its ``[meta]``
holds the command), and a team can ship its own (``--policy FILE``, or the table
``polaris tune-cmp`` last wrote to the robot's policy folder).  A table is for the robot
its ``[meta] robot`` names (the shipped ones: Polaris): on another robot the strategy
refuses it at reset, exit 2, and says to run ``polaris tune-cmp --robot NAME``.  See
README.md here.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from polaris_cli import cmp_table
from polaris_cli.cmp_table import PUSH_STATES, apply_deltas, cmp_plan
from polaris_cli.plugins import Registry, hookimpl
from polaris_cli.robot import RobotSpec
from polaris_cli.strategy import Strategy
from polaris_cli.types import Observation, PushEvent, StepPlan
from polaris_plugins.cmp.tune import HAND_TABLE

if TYPE_CHECKING:
    import typer

__all__ = ["HAND_TABLE", "PUSH_STATES", "TABLE", "THESIS_TABLE", "CmpStrategy", "apply_deltas",
           "cmp_plan", "load_table"]

TABLE = Path(__file__).with_name("table.toml")
#: the table the thesis-faithful figures play: tuned with §3.4.3's first-foot rule
THESIS_TABLE = Path(__file__).with_name("thesis.toml")


def load_table(path: Path = TABLE) -> dict[str, tuple[dict[str, float], ...]]:
    """A CMP table (default: the shipped ``table.toml``); the format is the core's
    (polaris_cli/cmp_table.py), which ``polaris train`` reads too."""
    return cmp_table.load_table(path)


class CmpStrategy(Strategy):
    """Look the detected state up; step with the first foot its table's rule names."""

    name: ClassVar[str] = "cmp"
    description: ClassVar[str] = "hand-tuned look-up table: state -> nine parameter changes"

    def __init__(self, table: Path | str | None = None) -> None:
        self.table_path = Path(table) if table else TABLE
        self.table = load_table(self.table_path)
        self.made_for = cmp_table.table_robot(self.table_path)  # its [meta] robot
        self.rule = cmp_table.table_first_foot(self.table_path)  # its [meta] first_foot
        self.robot: RobotSpec | None = None

    def reset(self, robot: RobotSpec, seed: int = 0) -> None:
        """Refuse another robot's table (as stepout_rl refuses another robot's policy)."""
        cmp_table.check_table_robot(self.table_path, robot, self.made_for or "")
        self.robot = robot

    def react(self, event: PushEvent, obs: Observation) -> StepPlan | None:
        entry = self.table.get(event.state.name)
        if self.robot is None or entry is None:
            return None
        return cmp_plan(self.robot, entry, event.state, rule=self.rule)

    def info(self) -> dict[str, Any]:
        return {"table": str(self.table_path), "robot": self.made_for, "first_foot": self.rule}


@hookimpl
def polaris_register(registry: Registry) -> None:
    registry.add_strategy(CmpStrategy)


@hookimpl
def polaris_register_commands(app: typer.Typer) -> None:
    """``polaris tune-cmp`` (command.py, imported here so that loading the strategy in
    a worker process does not import the command line)."""
    from polaris_plugins.cmp.command import register

    register(app)
