"""The real robot: Dynamixel servos through dynamixel-sdk, and an IMU.

* :mod:`.control_table` - MX-28/64/106 control tables (protocol 1.0 and 2.0) from
  ``polaris_cli/data/servos/*.toml``;
* :mod:`.bus` - :class:`~.bus.DynamixelBus`: one port, one lock, sync write, one block
  read per cycle, the SDK's traps handled;
* :mod:`.backend` - :class:`~.backend.SerialBackend`, the Backend the control loop uses,
  with clamping, watchdogs and unplug/replug;
* :mod:`.imu` - PhidgetSpatial (Phidget22, imported lazily) and MPU-6050-over-Arduino;
* :mod:`.setup` - what ``polaris servo setup|home`` plan and write.

Nothing here imports dynamixel-sdk, pyserial or Phidget22 at import time.
"""
