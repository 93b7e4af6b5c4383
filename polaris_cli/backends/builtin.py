"""The built-in backends, registered lazily so pybullet is imported only where used."""

from polaris_cli.plugins import Registry, hookimpl


@hookimpl
def polaris_register(registry: Registry) -> None:
    registry.add_backend("fake", "polaris_cli.backends.fake:FakeBackend",
                         "deterministic, no physics engine; for tests and demos")
    registry.add_backend("pybullet", "polaris_cli.backends.pybullet:PybulletBackend",
                         "pybullet physics: torque/speed-limited servo model, simulated IMU")
    registry.add_backend("serial", "polaris_cli.backends.serial.backend:SerialBackend",
                         "real robot: Dynamixel bus (dynamixel-sdk) and IMU")
