"""Where IMU calibrations live, and which one a command uses.

Every command that runs the push detector (push, eval, train, the Gym env, the live
trial) asks :func:`resolve_calibration`; ``polaris calibrate-imu`` writes where
:func:`default_calibration_path` says.  Apart from the procedures that make a
calibration (calibration.py), so that the trial pipeline can read one without
importing them.

The files: ``$POLARIS_HOME`` (else ``~/.polaris``) ``/<robot>/imu_calibration.json``,
and robots may ship one in their folder (``robots/polaris/imu_calibration.json``);
per surface and per simulator other than pybullet,
``imu_calibration[.<backend>][.<surface>].json``.
"""

from __future__ import annotations

import warnings
from pathlib import Path

from polaris_cli.imu import DetectorThresholds, ImuCalibration
from polaris_cli.paths import robot_dir
from polaris_cli.robot import RobotSpec

CALIBRATION_FILE = "imu_calibration.json"


def default_calibration_path(robot: str) -> Path:
    """Where ``polaris calibrate-imu`` writes by default: ``<home>/<robot>/<file>``."""
    return robot_dir(robot) / CALIBRATION_FILE


def shipped_calibration_path(robot_spec: RobotSpec) -> Path:
    """The calibration a robot folder ships (may not exist)."""
    return Path(robot_spec.root) / CALIBRATION_FILE


def calibration_backend(cal: ImuCalibration) -> str:
    """The backend a calibration was made on (its ``device`` is ``backend:imu model``)."""
    return cal.device.split(":", 1)[0] if cal.device else ""


#: backends whose calibration files keep the plain names: the real robot, and the
#: default simulator (what robot folders ship); any other simulator puts its name in
#: the file, so its calibration can sit beside pybullet's (imu_calibration.mujoco.json)
PLAIN_NAME_BACKENDS = ("pybullet", "serial")


def surface_calibration_name(surface: str | None, backend: str | None = None) -> str:
    """The file name of a calibration made for one surface (None: any) on one backend:
    ``imu_calibration[.<backend>][.<surface>].json`` (the walk template and thresholds
    depend on the ground the robot walks on and on the physics that walks it)."""
    parts = [Path(CALIBRATION_FILE).stem]
    if backend and backend not in PLAIN_NAME_BACKENDS:
        parts.append(backend)
    if surface:
        parts.append(surface)
    return ".".join(parts) + ".json"


def calibration_candidates(robot_spec: RobotSpec, surface: str | None = None,
                           backend: str | None = None) -> list[Path]:
    """The files :func:`load_default_calibration` looks at, in order (they may not exist):
    in the home folder, then the robot folder, the backend's own surface file, its
    own generic file, then the plain surface file and the plain generic file."""
    names = [surface_calibration_name(sf, be) for be in dict.fromkeys((backend, None))
             for sf in dict.fromkeys((surface, None))]
    return [folder / n for folder in (default_calibration_path(robot_spec.name).parent,
                                      shipped_calibration_path(robot_spec).parent)
            for n in dict.fromkeys(names)]


def find_calibration(robot_spec: RobotSpec, explicit: Path | str | None = None,
                     surface: str | None = None, backend: str | None = None) -> Path | None:
    """The first existing file :func:`load_default_calibration` would consider, or None."""
    if explicit is not None:
        return Path(explicit)
    return next((p for p in calibration_candidates(robot_spec, surface, backend)
                 if p.is_file()), None)


def load_default_calibration(
    robot_spec: RobotSpec,
    explicit: Path | str | None = None,
    warn: bool = True,
    backend: str | None = None,
    surface: str | None = None,
) -> ImuCalibration:
    """The calibration other commands use (:func:`resolve_calibration` without the path)."""
    return resolve_calibration(robot_spec, explicit, warn, backend, surface)[0]


def resolve_calibration(
    robot_spec: RobotSpec,
    explicit: Path | str | None = None,
    warn: bool = True,
    backend: str | None = None,
    surface: str | None = None,
) -> tuple[ImuCalibration, Path | None]:
    """The calibration other commands use and the file it came from, in this order:

    1. ``explicit`` (a missing or broken file is a ConfigError, exit 2);
    2. ``$POLARIS_HOME/<robot>/`` (else ``~/.polaris/<robot>/``): with ``backend``
       (other than pybullet and serial) ``imu_calibration.<backend>.<surface>.json`` and
       ``imu_calibration.<backend>.json`` first, then ``imu_calibration.<surface>.json``,
       then ``imu_calibration.json`` (:func:`calibration_candidates`; what
       ``polaris calibrate-imu`` writes by default);
    3. the robot folder's shipped files, in the same order;
    4. no correction and the robot's default :class:`DetectorThresholds`
       (:meth:`~DetectorThresholds.for_robot`: strength cuts from its URDF mass and its
       pendulum, its fall tilt), with a warning (the defaults false-fire on a walking
       robot: calibrate).

    With ``backend``, files of 2 and 3 made on another backend are skipped with a
    warning: the walk template and the thresholds describe one backend's walk (the
    shipped file is pybullet's; on the fake backend it would see pybullet's walk as
    pushes).  An explicit file is always used.
    """
    if explicit is not None:
        return ImuCalibration.load(explicit), Path(explicit)
    home, shipped = default_calibration_path(robot_spec.name), shipped_calibration_path(robot_spec)
    for p in calibration_candidates(robot_spec, surface, backend):
        if not p.is_file():
            continue
        cal = ImuCalibration.load(p)
        made_on = calibration_backend(cal)
        if backend is not None and made_on and made_on != backend:
            if warn:
                warnings.warn(f"IMU calibration {p} was made on the {made_on} backend, not "
                              f"{backend}; not using it (run `polaris calibrate-imu "
                              f"--backend {backend}`)", stacklevel=2)
            continue
        return cal, p
    if warn:
        warnings.warn(
            f"no IMU calibration for robot '{robot_spec.name}'"
            + (f" on the {backend} backend" if backend else "")
            + f" (looked in {home} and {shipped}); using default detector thresholds, "
            "which fire while the robot walks; run `polaris calibrate-imu`",
            stacklevel=2,
        )
    return ImuCalibration.identity(default_thresholds(robot_spec)), None


def default_thresholds(robot_spec: RobotSpec) -> DetectorThresholds:
    """The detector's defaults for a robot with no calibration: strength cuts from its
    URDF mass and its pendulum, its fall tilt (:meth:`DetectorThresholds.for_robot`);
    the bare defaults (the thesis's 6.9 kg) for a stand-in that is no RobotSpec."""
    if isinstance(robot_spec, RobotSpec):
        return DetectorThresholds.for_robot(robot_spec)
    return DetectorThresholds()
