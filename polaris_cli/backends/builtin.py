"""The built-in backends, registered lazily so pybullet and mujoco are imported only
where used."""

from polaris_cli.plugins import Registry, hookimpl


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
