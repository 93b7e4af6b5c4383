"""Run the emulated robot for people without one: ``python -m polaris_cli.emulated``.

Prints the bus and IMU ports, then serves until Ctrl-C; in another terminal::

    polaris servo scan --port /tmp/polaris-emu-XXXX/ttyEMU0
    polaris servo setup --port /tmp/polaris-emu-XXXX/ttyEMU0     # 57,600 -> 2,000,000
"""

from __future__ import annotations

import argparse
import time

from polaris_cli.emulated.dynamixel import robot_bus
from polaris_cli.emulated.imu import EmulatedImu
from polaris_cli.robot import load_robot


def main() -> None:
    ap = argparse.ArgumentParser(description="An emulated Dynamixel bus and MPU-6050 on ptys.")
    ap.add_argument("--robot", default="polaris")
    ap.add_argument("--protocol", type=float, choices=[1.0, 2.0], default=1.0)
    ap.add_argument("--baud", type=int, default=57_600, help="servos' rate (factory: 57600)")
    ap.add_argument(
        "--factory",
        action="store_true",
        help="factory EEPROM (return delay 500 us, full angle range)",
    )
    args = ap.parse_args()

    robot = load_robot(args.robot)
    with robot_bus(robot, args.protocol, baud=args.baud) as bus, EmulatedImu() as imu:
        if args.factory:
            for s in bus.servos:
                s.set("return_delay_time", 250)
        print(
            f"dynamixel bus  {bus.path}  (glob {bus.pattern}), protocol {args.protocol:g}, "
            f"{args.baud} bit/s, {len(bus.servos)} servos",
            flush=True,
        )
        print(f"mpu-6050 imu   {imu.path}", flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass


if __name__ == "__main__":
    main()
