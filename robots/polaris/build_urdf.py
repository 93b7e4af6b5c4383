"""Writes polaris.urdf from the dimensions and masses below.

Why a script: every figure of the model sits in one place with its source (see
README.md beside this file), and the URDF, robot.toml's IK dimensions and the README
can be checked against each other.  Run ``python robots/polaris/build_urdf.py`` after
changing a number; ``tests/robots/test_polaris.py`` fails if the committed URDF differs.

Plain URDF only (boxes, revolute and fixed joints) so that both Pinocchio (urdfdom) and
pybullet load it.  Frames: x forward, y left, z up.  The root link ``torso`` has its
origin at the bottom centre of the torso, the thesis's "torso origin".
"""

from __future__ import annotations

import math
from pathlib import Path

# --- dimensions (m) --------------------------------------------------------- estimates
THDY = 0.055  # torso origin -> hip, along y
THDZ = 0.030  # torso origin -> hip yaw axis, along z
HTHFZ = 0.045  # hip yaw -> hip roll/pitch axes, along z
THIGH = 0.200  # hip pitch -> knee
SHANK = 0.200  # knee -> ankle pitch
ANKLE_H = 0.045  # ankle roll axis -> sole
FOOT = (0.190, 0.110, 0.020)  # sole box: length, width, thickness
FOOT_X = 0.015  # sole centre ahead of the ankle axis
TORSO = (0.120, 0.200, 0.260)  # depth, width, height
SHOULDER = (0.0, 0.125, 0.220)  # shoulder pitch axis from the torso origin (y mirrored)
UPPER_ARM, FOREARM = 0.140, 0.140
NECK_Z, NECK_H, HEAD = 0.260, 0.040, (0.110, 0.120, 0.130)
IMU_XYZ = (0.0, 0.0, 0.060)  # IMU board inside the torso, on the centre line
BATTERY_XYZ, BATTERY = (-0.080, 0.0, 0.120), (0.040, 0.140, 0.100)

# --- masses (kg): servos from the Robotis datasheets, the rest our estimate --------
MX106, MX64, MX28 = 0.153, 0.126, 0.072
MASS = {
    "torso": 1.750,  # frame, mini-PC, hub, wiring
    "battery": 0.700,  # two 4-cell packs on the back (thesis section 4.7.1.1)
    "imu": 0.010,
    "neck": MX28 + 0.028,
    "head": MX28 + 0.228,  # camera and bracket
    "hip_yaw": MX106 + 0.017,
    "hip_roll": MX106 + 0.027,
    "thigh": 2 * MX106 + 0.174,  # hip pitch and knee servos
    "shank": MX106 + 0.247,  # ankle pitch servo
    "ankle": MX106 + 0.017,  # ankle roll servo
    "foot": 0.200,
    "shoulder": MX64 - 0.026,
    "upper_arm": 2 * MX64 - 0.032,  # shoulder roll and elbow servos
    "forearm": 0.100,
}

# --- joint limits (deg) --------------------------------------------------------------
LIMITS_DEG = {
    "hip_yaw": (-45, 45),
    "hip_roll": (-25, 45),  # left leg; the right leg mirrors
    "hip_pitch": (-100, 30),  # negative swings the leg forward
    "knee": (0, 150),  # positive bends the knee
    "ankle_pitch": (-70, 70),
    "ankle_roll": (-40, 40),
    "shoulder_pitch": (-180, 180),
    "shoulder_roll": (-10, 150),  # left arm; the right arm mirrors
    "elbow": (-150, 0),
    "neck_yaw": (-120, 120),
    "neck_pitch": (-45, 60),
}
MIRRORED = {"hip_roll", "shoulder_roll"}

# --- servos at 14.8 V (Robotis e-manual; SPEC.md): stall N*m, no-load rad/s ----------
RPM = 2 * math.pi / 60
SERVO = {"MX-106": (10.0, 55 * RPM), "MX-64": (7.3, 78 * RPM), "MX-28": (3.1, 67 * RPM)}

COLOURS = {"torso": "0.2 0.2 0.25 1", "limb": "0.75 0.75 0.8 1", "foot": "0.1 0.1 0.1 1",
           "battery": "0.8 0.5 0.1 1", "head": "0.3 0.3 0.8 1"}


def _box_inertia(m: float, size: tuple[float, float, float]) -> str:
    x, y, z = size
    return (f'<inertia ixx="{m * (y * y + z * z) / 12:.6g}" ixy="0" ixz="0" '
            f'iyy="{m * (x * x + z * z) / 12:.6g}" iyz="0" izz="{m * (x * x + y * y) / 12:.6g}"/>')


def _xyz(v: tuple[float, float, float]) -> str:
    return " ".join(f"{c:.6g}" for c in v)


def _link(name: str, mass: float, size: tuple[float, float, float],
          centre: tuple[float, float, float], colour: str) -> str:
    geom = f'<geometry><box size="{_xyz(size)}"/></geometry>'
    origin = f'<origin xyz="{_xyz(centre)}" rpy="0 0 0"/>'
    inertia = _box_inertia(mass, size)
    return (f'  <link name="{name}">\n'
            f'    <inertial>{origin}<mass value="{mass:.6g}"/>{inertia}</inertial>\n'
            f'    <visual>{origin}{geom}<material name="{colour}"/></visual>\n'
            f'    <collision>{origin}{geom}</collision>\n'
            f'  </link>\n')


def _massless(name: str, mass: float = 0.001) -> str:
    """A frame link (sole, IMU) with no geometry and a small mass both engines accept."""
    return (f'  <link name="{name}"><inertial><origin xyz="0 0 0"/><mass value="{mass:.6g}"/>'
            f'<inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/>'
            f'</inertial></link>\n')


def _joint(name: str, parent: str, child: str, xyz: tuple[float, float, float],
           axis: str | None, role: str = "", servo: str = "", side: int = 1) -> str:
    if axis is None:
        return (f'  <joint name="{name}" type="fixed"><parent link="{parent}"/>'
                f'<child link="{child}"/><origin xyz="{_xyz(xyz)}" rpy="0 0 0"/></joint>\n')
    lo, hi = LIMITS_DEG[role]
    if role in MIRRORED and side < 0:
        lo, hi = -hi, -lo
    effort, velocity = SERVO[servo]
    return (f'  <joint name="{name}" type="revolute"><parent link="{parent}"/>'
            f'<child link="{child}"/><origin xyz="{_xyz(xyz)}" rpy="0 0 0"/>'
            f'<axis xyz="{axis}"/><limit lower="{math.radians(lo):.6f}" '
            f'upper="{math.radians(hi):.6f}" effort="{effort}" velocity="{velocity:.4f}"/>'
            f'<dynamics damping="0.1" friction="0.0"/></joint>\n')


X, Y, Z = "1 0 0", "0 1 0", "0 0 1"


def build() -> str:
    """The URDF text."""
    parts = ['<?xml version="1.0"?>\n<!-- Generated by build_urdf.py: edit that, not this. -->\n'
             '<robot name="polaris">\n']
    for c, rgba in COLOURS.items():
        parts.append(f'  <material name="{c}"><color rgba="{rgba}"/></material>\n')
    tx, ty, tz = TORSO
    parts.append(_link("torso", MASS["torso"], TORSO, (0, 0, tz / 2), "torso"))
    parts.append(_link("battery", MASS["battery"], BATTERY, (0, 0, 0), "battery"))
    parts.append(_joint("battery_mount", "torso", "battery", BATTERY_XYZ, None))
    parts.append(_massless("imu", MASS["imu"]))  # the IMU board
    parts.append(_joint("imu_mount", "torso", "imu", IMU_XYZ, None))
    # neck and head
    parts.append(_link("neck", MASS["neck"], (0.04, 0.04, NECK_H), (0, 0, NECK_H / 2), "limb"))
    parts.append(_joint("neck_yaw", "torso", "neck", (0, 0, NECK_Z), Z, "neck_yaw", "MX-28"))
    parts.append(_link("head", MASS["head"], HEAD, (0, 0, HEAD[2] / 2), "head"))
    parts.append(_joint("neck_pitch", "neck", "head", (0, 0, NECK_H), Y, "neck_pitch", "MX-28"))
    for p, side in (("l", 1), ("r", -1)):
        s = f"{p}_"
        parts.append(_link(s + "hip_yaw_link", MASS["hip_yaw"], (0.05, 0.05, HTHFZ),
                           (0, 0, -HTHFZ / 2), "limb"))
        parts.append(_joint(s + "hip_yaw", "torso", s + "hip_yaw_link", (0, side * THDY, -THDZ),
                            Z, "hip_yaw", "MX-106", side))
        parts.append(_link(s + "hip_roll_link", MASS["hip_roll"], (0.05, 0.05, 0.05),
                           (0, 0, 0), "limb"))
        parts.append(_joint(s + "hip_roll", s + "hip_yaw_link", s + "hip_roll_link",
                            (0, 0, -HTHFZ), X, "hip_roll", "MX-106", side))
        parts.append(_link(s + "thigh", MASS["thigh"], (0.06, 0.06, THIGH), (0, 0, -THIGH / 2),
                           "limb"))
        parts.append(_joint(s + "hip_pitch", s + "hip_roll_link", s + "thigh", (0, 0, 0), Y,
                            "hip_pitch", "MX-106", side))
        parts.append(_link(s + "shank", MASS["shank"], (0.06, 0.06, SHANK), (0, 0, -SHANK / 2),
                           "limb"))
        parts.append(_joint(s + "knee", s + "thigh", s + "shank", (0, 0, -THIGH), Y, "knee",
                            "MX-106", side))
        parts.append(_link(s + "ankle_link", MASS["ankle"], (0.05, 0.05, 0.05), (0, 0, 0), "limb"))
        parts.append(_joint(s + "ankle_pitch", s + "shank", s + "ankle_link", (0, 0, -SHANK), Y,
                            "ankle_pitch", "MX-106", side))
        fl, fw, ft = FOOT
        parts.append(_link(s + "foot", MASS["foot"], FOOT, (FOOT_X, 0, -ANKLE_H + ft / 2), "foot"))
        parts.append(_joint(s + "ankle_roll", s + "ankle_link", s + "foot", (0, 0, 0), X,
                            "ankle_roll", "MX-106", side))
        parts.append(_massless(s + "sole"))
        parts.append(_joint(s + "sole_frame", s + "foot", s + "sole", (0, 0, -ANKLE_H), None))
        # arm
        sx, sy, sz = SHOULDER
        parts.append(_link(s + "shoulder_link", MASS["shoulder"], (0.04, 0.04, 0.04), (0, 0, 0),
                           "limb"))
        parts.append(_joint(s + "shoulder_pitch", "torso", s + "shoulder_link",
                            (sx, side * sy, sz), Y, "shoulder_pitch", "MX-64", side))
        parts.append(_link(s + "upper_arm", MASS["upper_arm"], (0.04, 0.04, UPPER_ARM),
                           (0, 0, -UPPER_ARM / 2), "limb"))
        parts.append(_joint(s + "shoulder_roll", s + "shoulder_link", s + "upper_arm", (0, 0, 0),
                            X, "shoulder_roll", "MX-64", side))
        parts.append(_link(s + "forearm", MASS["forearm"], (0.035, 0.035, FOREARM),
                           (0, 0, -FOREARM / 2), "limb"))
        parts.append(_joint(s + "elbow", s + "upper_arm", s + "forearm", (0, 0, -UPPER_ARM), Y,
                            "elbow", "MX-64", side))
    parts.append("</robot>\n")
    return "".join(parts)


def total_mass() -> float:
    per_side = sum(MASS[k] for k in ("hip_yaw", "hip_roll", "thigh", "shank", "ankle", "foot",
                                      "shoulder", "upper_arm", "forearm")) + 0.001
    rest = MASS["torso"] + MASS["battery"] + MASS["imu"] + MASS["neck"] + MASS["head"]
    return rest + 2 * per_side


if __name__ == "__main__":
    out = Path(__file__).with_name("polaris.urdf")
    out.write_text(build())
    print(f"wrote {out} ({total_mass():.3f} kg)")
