"""Capture-point stepping: put each step where the LIPM says the robot stops, at the
walk's own timing.

The capture point (Pratt et al. 2006) is the DCM ξ = x + ẋ/ω at rest; stepping onto
where it will be at touchdown, ``ξ_T = p + (ξ − p) e^{ωT}`` about the stance sole p,
captures the LIPM in one step.  This strategy is dcm_step (plugins/dcm_step) with its
timing adaptation switched off: the same state estimate (obs.estimate: IMU attitude +
leg FK, never sim truth), the same choice of foot, reach and no cross-over, re-planned
every tick until captured, but every step touches down when the walk would have put it
down (the foot in the air at its own touchdown, a foot on the ground after a nominal
step pace).  It is the baseline that shows what step-timing adaptation (Khadiv et al.
2016) adds over step-location adaptation alone, so it keeps none of what dcm_step
gained since (session 13): the CoP stays under the ankle and the foot goes all the
way to the target.

Until session 12 capture_point was a one-shot plan: on the push event, its own leaky
integral of the accelerometer for ẋ, one step of Table 3.4 parameters toward ξ predicted
half a step ahead (clipped to the learning ranges) at the shortest step pace, then the
other foot alongside.  It did worse than walking on for back hits (97 against open
loop's 136 of 180, seed 2027, random phase): one step to a predicted point, not
re-planned, left the DCM ahead of the feet, and the second step only closed the feet.
Now, on the same 720 pushes: 90.0 / 80.8% (concrete / turf) against open loop's 69.7 /
57.8%, ahead on every side; dcm_step then 93.1 / 92.8%.  Aimed at the DCM predicted at the
walk's touchdown instead of the DCM as it is, it did worse on turf (59 against 88 of
108: ``python benchmarks/dcm_ablation.py``): the LIPM's prediction over a whole step
overshoots where the robot actually is when the foot lands.

On the kid robot (tests/robots/kid, a BNO055) it did worse than walking on until session
16 (98 against 117 of 120, seed 2031; 2 / 21 paired), stepping out to the lateral reach
limit after light pushes.  Not the strategy: every simulated trial carried another IMU
unit than the one calibrated, and the BNO055's ±80 mg offsets tilted the estimate by
~5° (its DCM 2.5 cm off sideways), which a step onto the instantaneous DCM chases.  One
knob at a time on those pushes: the sim's true DCM in the plan 102, the CoM segment not
re-planned 85, the DCM predicted at touchdown 99, the calibrated unit in every trial
120 of 120 (``imu_noise.IMU_UNITS``: the robot's one unit is the default since).
"""

from __future__ import annotations

from typing import ClassVar

from polaris_cli.plugins import Registry, hookimpl
from polaris_plugins.dcm_step import DcmStep


class CapturePoint(DcmStep):
    """Step location onto the capture point every tick; the walk's own step timing."""

    name: ClassVar[str] = "capture_point"
    description: ClassVar[str] = ("steps onto the estimated capture point at the walk's own "
                                  "step timing (dcm_step without timing adaptation)")

    def __init__(self) -> None:
        super().__init__(adapt_timing=False, predict=False, ankle=0.0, overstep=1.0,
                         outer_swing=1.0)


@hookimpl
def polaris_register(registry: Registry) -> None:
    registry.add_strategy(CapturePoint)
