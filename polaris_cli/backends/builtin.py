"""The core's built-in plugin: the backends, registered lazily so pybullet and mujoco
are imported only where used, and the servo and IMU model files that ship in
polaris_cli/data (servos/*.toml, imus/*.toml), each under the name the file gives
itself (``model = ...``, ``[imu] name = ...``)."""

from polaris_cli.imu_models import read_imu_file, shipped_imus
from polaris_cli.plugins import Registry, hookimpl
from polaris_cli.servos import read_datasheet, shipped_servos


@hookimpl
def polaris_register(registry: Registry) -> None:
    registry.add_backend("fake", "polaris_cli.backends.fake:FakeBackend",
                         "deterministic, no physics engine; for tests and demos")
    registry.add_backend("pybullet", "polaris_cli.backends.pybullet:PybulletBackend",
                         "pybullet physics: torque/speed-limited servo model, simulated IMU")
    registry.add_backend("mujoco", "polaris_cli.backends.mujoco:MujocoBackend",
                         "MuJoCo physics: the same servo model, IMU, surfaces and pushes "
                         "(pip install 'polaris-cli[mujoco]')")
    registry.add_backend("serial", "polaris_cli.backends.serial.backend:SerialBackend",
                         "real robot: Dynamixel bus (dynamixel-sdk) and IMU")
    for name, path in shipped_servos().items():
        registry.add_servo(name, path, read_datasheet(path).description)
    for name, path in shipped_imus().items():
        registry.add_imu(name, path, read_imu_file(path).description)
