"""Emulated devices that speak the real protocols on pseudo-terminals.

:mod:`.dynamixel` (a Dynamixel bus, protocol 1.0 and 2.0, with fault injection),
:mod:`.imu` (an MPU-6050 on an Arduino), :mod:`.soak` (the acceptance runs).  Run
``python -m polaris_cli.emulated`` to get a robot to point ``polaris servo`` at.
"""
