"""The Polaris robot: registers this folder as ``--robot polaris``."""

from pathlib import Path

from polaris_cli.plugins import hookimpl


@hookimpl
def polaris_register(registry) -> None:  # noqa: ANN001 - pluggy passes the Registry
    registry.add_robot("polaris", Path(__file__).parent,
                       "95 cm, 6.9 kg teen-size humanoid of the thesis")
