"""IMU calibration procedures (thesis §3.2.1.5 and §3.4.3.1) as library code.

``polaris calibrate-imu`` is a thin layer over this module; other commands read its
result through :func:`load_default_calibration`.

Four procedures, each on any backend that can provide what it needs:

1. **Stationary** (§3.2.1.5: 2800+ readings, three holding angles, gravity must read
   9.8 m/s²): the robot held still at each pose and its IMU fitted (stationary.py:
   who holds it on which backend).
2. **Walk** (no pushes).  Walking in place, the torso reads its own horizontal
   acceleration: ±2 m/s² of lateral weight shift and 3-4 m/s² jumps at touchdowns on
   the pybullet Polaris, as large as a 30 cm push (about 2 m/s² for 0.1 s).  The
   thesis's Gazebo walk peaked at 0.72 m/s², below its light pushes; ours does not, so
   a fixed onset on ``sqrt(ax² + ay²)`` false-fires while the robot merely walks.  The
   walk procedure therefore records the walk's mean reading from its start
   (:class:`~polaris_cli.imu.WalkTemplate`: the first ``template_strides`` strides
   as they come, then one steady stride), and the detector thresholds what is left.
   A second set of walks (other seeds) gives the largest detector feature seen while
   walking; the onset is that times ``onset_margin`` (the thesis's 0.72 m/s²
   observation, turned into a rule).
3. **Pushes** (§3.4.3.1: 150 pushes per state, 1800 in all).  Walking in place, the
   robot is hit after two steps as in trial.py (``t = 2 · step_pace``), by the pendulum
   of push.py, ``n`` times per side × release distance, seeds from
   :func:`polaris_cli.experiment.trial_seed`.  Per push the detector's features are
   kept: peak feature in its window after onset, detected angle, onset and detection
   time.  Half of the pushes (even trial index) fit the strength cuts and direction
   centres (:func:`~polaris_cli.imu.fit_thresholds`); the confusion table, the
   accuracies and the latencies are measured on the other half only.
4. **False positives**: a fresh walk (a seed used nowhere else) of ``fp_seconds``
   (60 s) with the calibrated detector; every event is a false positive.

Every walk is a :func:`~polaris_cli.trial.build_rig` rig, the same as a push trial's
(push scheduled or none).  Where calibrations live and which one a command uses:
calibration_files.py.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from polaris_cli import __version__
from polaris_cli.backends.base import model_label
from polaris_cli.detectors import make_detector
from polaris_cli.errors import ParameterError
from polaris_cli.executor import make_executor
from polaris_cli.experiment import (
    TrialOptions,
    TrialSpec,
    check_phase,
    operator_release,
    trial_seed,
)
from polaris_cli.imu import (
    CONDITION_LABELS,
    DetectorThresholds,
    ImuCalibration,
    WalkTemplate,
    confusion,
    fit_thresholds,
)
from polaris_cli.output import console
from polaris_cli.push import robot_pendulum
from polaris_cli.robot import load_robot
from polaris_cli.stationary import make_hold_source, run_stationary
from polaris_cli.stats import Rate
from polaris_cli.surfaces import load_surface
from polaris_cli.trial import build_rig, make_backend, push_time
from polaris_cli.types import ImuSample, State

#: strides of the walk recorded as they come before the template repeats one stride;
#: the pybullet walk from standing keeps changing stride to stride for many strides
TEMPLATE_STRIDES = 10
#: onset = this × the largest detector feature seen while walking without pushes
ONSET_MARGIN = 1.5
#: the lowest onset the walk may give (m/s^2): below it sensor noise and footfall
#: jitter on other seeds would fire the detector (the 60 s pybullet walks give 0.23)
ONSET_FLOOR = 0.2
#: the accel detector's settings the procedure calibrates with (s)
LOWPASS_TAU = 0.02
WINDOW = 0.04
TEMPLATE_SHIFT = 0.01
#: seconds recorded after each push starts
AFTER_PUSH = 0.35

DIRECTIONS = ("back", "right", "front", "left")
_STRENGTH_OF = {0.30: "light", 0.40: "medium", 0.50: "strong"}


# --------------------------------------------------------------------------- where
# --------------------------------------------------------------------------- walking runs


@dataclass(frozen=True)
class RunJob:
    """One walking run (optionally pushed); picklable for the executor."""

    robot: str
    backend: str
    surface: str
    seed: int
    seconds: float
    options: tuple[tuple[str, Any], ...] = ()
    calibration: str | None = None  # detector calibration as JSON text; None: none
    direction: str | None = None  # a push: side hit
    distance_m: float | None = None
    t_push: float | None = None
    keep_samples: bool = False
    index: int = 0
    release_offset_m: float = 0.0  # an operator's release (experiment.operator_release)
    push_height_m: float = 0.0

    def trial_spec(self) -> TrialSpec:
        """The walk as a trial spec (its push, if any, at ``t_push``)."""
        return TrialSpec("open_loop", self.surface, self.robot, self.backend,
                         self.direction or "front", self.distance_m, seed=self.seed,
                         options=self.options, release_offset_m=self.release_offset_m,
                         push_height_m=self.push_height_m)


@dataclass
class RunRecord:
    """What one run gave: detector events, its feature trace summary, samples if kept."""

    job: RunJob
    events: list[tuple[float, str, float, float, float | None]]  # t, state, mag, angle, onset t
    max_feature: float  # largest detector feature after the warm-up (m/s^2)
    max_feature_t: float
    step_times: list[float]  # when each step began (s)
    samples: np.ndarray | None = None  # (n, 7): t, acc, gyro
    model_label: str = ""


def run_walk(job: RunJob, operator: Any = None) -> RunRecord:
    """Walk in place for ``job.seconds`` (pushed at ``t_push`` if the job has a push),
    feeding every IMU sample to the detector; module-level so workers can run it.

    On the serial backend ``operator`` is asked to stand the robot up first and, for
    a pushed run, told at ``t_push`` to push; the record's ``t_push`` is then the moment
    of that instruction (so its latency includes the person's reaction)."""

    robot = load_robot(job.robot)
    cal = (_parse_calibration(job.calibration) if job.calibration is not None
           else ImuCalibration.identity(DetectorThresholds.for_robot(robot, onset=1e9)))
    det = make_detector("accel", cal)
    live = job.backend == "serial"
    events: list[tuple[float, str, float, float, float | None]] = []
    kept: list[ImuSample] = []
    peak = [0.0, 0.0]
    warm = det.warmup + 0.05

    def hook(obs: Any, burst: tuple[ImuSample, ...]) -> None:
        for s in burst:
            ev = det.update(s)
            if job.keep_samples:
                kept.append(s)
            if s.t >= warm and det.last_features[0] > peak[0]:
                peak[0], peak[1] = det.last_features[0], s.t
            if ev is not None:
                events.append((ev.t, ev.state.name, ev.magnitude, ev.angle_deg,
                               det.last_onset_t if ev.state.kind == "push" else None))
        return None

    told: list[float] = []
    if live and operator is not None:  # nothing opens before the rig resets the backend
        operator.wait("stand the robot up on its feet and hold it; press Enter to "
                      "switch its servos on")
    pushed = job.direction is not None and not live
    assert not pushed or (job.distance_m is not None and job.t_push is not None)
    rig = build_rig(job.trial_spec(), robot, [hook], push=pushed, t_push=job.t_push)
    gait = rig.gait
    try:
        steps: list[float] = []
        last = gait.steps_taken
        for _ in range(max(1, round(job.seconds / rig.backend.dt))):
            obs = rig.loop.tick()
            if (live and job.direction is not None and not told and job.t_push is not None
                    and obs.t >= job.t_push):
                told.append(obs.t)
                if operator is not None:
                    operator.say(f"push the robot on its {job.direction}, released at "
                                 f"{100 * (job.distance_m or 0.0):.0f} cm, now")
            if gait.steps_taken != last:
                last = gait.steps_taken
                steps.append(obs.t)
        label = model_label(rig.backend, job.backend)
        # the pendulum body's push begins when it touches the robot, which sways toward
        # or away from it: its latency and early events count from then
        contact = getattr(rig.backend, "pendulum_contact_t", None)
    finally:
        rig.close()
    arr = None
    if job.keep_samples:
        arr = np.array([[s.t, *s.acc, *s.gyro] for s in kept])
    # the calibration text stays behind: 1800 copies of it would only fill memory
    t_push = told[0] if told else (contact if contact is not None else job.t_push)
    done = replace(job, calibration=None, t_push=t_push)
    return RunRecord(done, events, peak[0], peak[1], steps, arr, label)


_CAL_CACHE: dict[str, ImuCalibration] = {}


def _parse_calibration(text: str) -> ImuCalibration:
    """Parsed once per worker process: every push of a run shares one calibration."""
    cal = _CAL_CACHE.get(text)
    if cal is None:
        import json

        _CAL_CACHE.clear()
        cal = _CAL_CACHE[text] = ImuCalibration.from_dict(json.loads(text))
    return cal


def _cal_text(cal: ImuCalibration) -> str:
    import json

    return json.dumps(cal.to_dict())


def stride_period(step_times: Sequence[float], fallback: float) -> float:
    """Two steps' duration from the step start times (the engine rounds to ticks)."""
    d = np.diff(np.asarray(step_times, dtype=float))
    if d.size < 2:
        return fallback
    return float(2.0 * np.median(d[1:] if d.size > 2 else d))


def build_template(records: Sequence[RunRecord], acc_bias: np.ndarray, period: float,
                   strides: int, source: str = "") -> WalkTemplate:
    """Mean bias-removed (ax, ay) over the runs, sample by sample from the walk's start:
    ``strides`` strides as they come, then the stride after them as the steady one."""
    if not records or any(r.samples is None for r in records):
        raise ParameterError("walk template needs recorded walking runs")
    s0 = records[0].samples
    assert s0 is not None
    dts = np.diff(s0[:, 0])
    rate = float(round(1.0 / float(np.median(dts[dts > 0]))))
    n = int(round(period * rate))
    n0 = strides * n
    need = n0 + n
    rows = []
    for r in records:
        s = r.samples
        assert s is not None
        if len(s) < need:
            raise ParameterError(f"walking run of {len(s)} samples is shorter than the "
                                 f"{need} the template needs")
        rows.append(s[:need, 1:3] - np.asarray(acc_bias)[:2])
    mean = np.mean(rows, axis=0)
    return WalkTemplate(rate=rate, period=n / rate, startup=mean[:n0], steady=mean[n0:need],
                        source=source)


# --------------------------------------------------------------------------- pushes


@dataclass
class PushRecord:
    """One calibration push and what the detector made of it."""

    direction: str
    distance_m: float
    seed: int
    index: int
    t_push: float
    fit: bool  # used for fitting (else held out for testing)
    detected: bool
    peak: float = math.nan  # m/s^2
    angle_deg: float = math.nan
    t_detect: float = math.nan
    t_onset: float = math.nan
    early_events: int = 0  # events before the push started: false positives
    #: the strength class of ``distance_m`` on the robot's pendulum ("" = the thesis's)
    strength_label: str = ""

    @property
    def condition(self) -> str:
        return f"{self.direction}-{self.strength}"

    @property
    def strength(self) -> str:
        return self.strength_label or _STRENGTH_OF[round(self.distance_m, 2)]

    def predicted(self, th: DetectorThresholds) -> str:
        if not self.detected:
            return "stable"
        d = th.classify_direction(self.angle_deg)
        return State("push", d, th.classify_strength(d, self.peak)).name

    def to_dict(self) -> dict[str, Any]:
        return {"condition": self.condition, "direction": self.direction,
                "distance_m": self.distance_m, "seed": self.seed, "index": self.index,
                "t_push": self.t_push, "fit": self.fit, "detected": self.detected,
                "peak": self.peak, "angle_deg": self.angle_deg, "t_detect": self.t_detect,
                "t_onset": self.t_onset, "early_events": self.early_events}


def push_record(rec: RunRecord) -> PushRecord:
    j = rec.job
    assert j.direction is not None and j.distance_m is not None and j.t_push is not None
    early = [e for e in rec.events if e[0] < j.t_push]
    after = [e for e in rec.events if e[0] >= j.t_push and e[1] != "fall"]

    pr = PushRecord(j.direction, j.distance_m, j.seed, j.index, j.t_push, j.index % 2 == 0,
                    bool(after), early_events=len(early),
                    strength_label=robot_pendulum(j.robot).strength_of(j.distance_m).label)
    if after:
        t, _, mag, ang, onset = after[0]
        pr.peak, pr.angle_deg, pr.t_detect = mag, ang, t
        pr.t_onset = onset if onset is not None else math.nan
    return pr


# --------------------------------------------------------------------------- the whole run


@dataclass
class CalibrationSettings:
    robot: str = "polaris"
    backend: str = "pybullet"
    surface: str = "concrete"
    samples: int = 2800
    pushes: int = 0
    seed: int = 0
    workers: int = 1
    executor: str | None = None  # --executor (executor.make_executor); None: local
    address: str | None = None  # --address (Ray)
    template_strides: int = TEMPLATE_STRIDES
    template_walks: int = 2
    onset_walks: int = 2
    onset_walk_s: float = 60.0
    onset_margin: float = ONSET_MARGIN
    fp_seconds: float = 60.0
    #: "random": each push released as an operator does (experiment.operator_release:
    #: a random phase of the stride after two steps, ±1 cm, ±2 cm); "fixed": after two steps
    phase: str = "random"
    thresholds_from: ImuCalibration | None = None  # evaluate these instead of fitting
    template_from: ImuCalibration | None = None  # use this walk template, record none
    #: with no pushes: (thresholds, file) whose strength cuts and direction sectors to keep
    #: (the calibration in force), so a quick re-calibration cannot undo a fitted one
    keep_cuts_from: tuple[DetectorThresholds, str] | None = None
    options: tuple[tuple[str, Any], ...] = ()
    command: str = ""
    #: the person at a real robot (output.Operator), for the serial backend's prompts
    operator: Any = None


@dataclass
class CalibrationReport:
    calibration: ImuCalibration
    result: dict[str, Any]
    pushes: list[PushRecord] = field(default_factory=list)
    thresholds_fit: bool = False


def _progress(total: int, label: str, show: bool) -> Any:
    from contextlib import nullcontext

    if not show:
        return nullcontext(None)
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )


    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), TimeRemainingColumn(), console=console,
                    transient=True)


def _run_all(jobs: Sequence[RunJob], cs: CalibrationSettings, label: str, show: bool,
             workers: int | None = None) -> list[RunRecord]:
    """The walks ``jobs``, on the executor ``cs`` names (at most ``workers`` at once)."""

    if jobs and jobs[0].backend == "serial":  # one robot: one run after another, here
        return [run_walk(job, cs.operator) for job in jobs]
    out: list[RunRecord | None] = [None] * len(jobs)
    n = min(cs.workers if workers is None else workers, max(1, len(jobs)))
    with _progress(len(jobs), label, show) as bar, make_executor(n, cs.executor,
                                                                 cs.address) as ex:
        task = bar.add_task(label, total=len(jobs)) if bar is not None else None
        for i, rec in ex.imap(run_walk, list(jobs)):
            out[i] = rec
            if bar is not None:
                bar.advance(task)
    return [r for r in out if r is not None]


def _quantiles_ms(x: Sequence[float]) -> dict[str, float]:
    a = np.asarray([v for v in x if math.isfinite(v)], dtype=float) * 1000.0
    if a.size == 0:
        return {"median": math.nan, "p95": math.nan, "n": 0}
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "n": int(a.size)}


def calibrate(cs: CalibrationSettings, progress: bool = False) -> CalibrationReport:
    """Stationary, walk template and onset, pushes (fit half / test half), false
    positives; everything the report and the calibration file need."""

    t_start = time.perf_counter()
    robot = load_robot(cs.robot)
    surface = load_surface(cs.surface)
    opts = dict(cs.options)
    if cs.pushes < 0:
        raise ParameterError(f"--pushes {cs.pushes} must be >= 0")
    result: dict[str, Any] = {
        "robot": robot.name, "backend": cs.backend, "surface": surface.name, "seed": cs.seed,
        "version": __version__, "samples": cs.samples, "pushes_per_condition": cs.pushes,
        "options": opts, "command": cs.command,
    }

    # 1. stationary
    be = make_backend(cs.backend, TrialOptions.of(cs.options), robot=robot)
    hold_seed = trial_seed(cs.seed, surface.name, 4_000_000)
    src = make_hold_source(cs.backend, be, robot, surface, hold_seed, cs.operator)
    try:
        st = run_stationary(src, cs.samples, device=f"{cs.backend}:{robot.imu_model}")
    finally:
        src.close()
    result["model_label"] = model_label(be, cs.backend)
    result["stationary"] = st.to_dict()
    cal = st.calibration
    # the robot's defaults: its mass and pendulum (strength cuts, until fitted), and
    # the fall tilt of its robot.toml [fall] tilt_deg (50 deg on Polaris)
    th_base = replace(DetectorThresholds.for_robot(robot), lowpass_tau_s=LOWPASS_TAU,
                      window_s=WINDOW, template_shift_s=TEMPLATE_SHIFT)
    if cs.thresholds_from is not None:
        th_base = cs.thresholds_from.thresholds

    # 2. walk template (no pushes) and stride period
    period_guess = 2.0 * robot.walk.step_pace
    if cs.template_from is not None:
        if cs.template_from.walk_template is None:
            raise ParameterError("the file given for the walk template has none")
        template = cs.template_from.walk_template
        walk_info: dict[str, Any] = {"template": "from file", "period_s": template.period}
    else:
        secs = (cs.template_strides + 1.2) * period_guess * 1.05 + 0.2
        jobs = [RunJob(cs.robot, cs.backend, surface.name,
                       trial_seed(cs.seed, surface.name, 5_000_000 + i), secs, cs.options,
                       None, keep_samples=True, index=i) for i in range(cs.template_walks)]
        recs = _run_all(jobs, cs, "walk template", progress)
        period = stride_period(recs[0].step_times, period_guess)
        template = build_template(recs, cal.acc_bias, period, cs.template_strides,
                                  source=f"{cs.template_walks} walks on {surface.name}, "
                                         f"{cs.backend}")
        walk_info = {"template": "recorded", "period_s": template.period,
                     "template_strides": cs.template_strides,
                     "template_walks": cs.template_walks, "rate_hz": template.rate}

    # 3. onset from walking without pushes (seeds used nowhere else)
    if cs.thresholds_from is not None:
        th = th_base
        walk_info["onset"] = th.onset
        walk_info["onset_source"] = "from file"
    else:
        cal_probe = cal.with_walk_template(template).with_thresholds(replace(th_base, onset=1e9))
        jobs = [RunJob(cs.robot, cs.backend, surface.name,
                       trial_seed(cs.seed, surface.name, 6_000_000 + i), cs.onset_walk_s,
                       cs.options, _cal_text(cal_probe), index=i)
                for i in range(cs.onset_walks)]
        recs = _run_all(jobs, cs, "walking, no pushes", progress)
        walk_max = max(r.max_feature for r in recs)
        onset = max(cs.onset_margin * walk_max, ONSET_FLOOR)
        th = replace(th_base, onset=round(onset, 4))
        walk_info.update({"max_walking_feature": walk_max,
                          "max_walking_feature_t": [r.max_feature_t for r in recs],
                          "onset_walks": cs.onset_walks, "onset_walk_s": cs.onset_walk_s,
                          "onset_margin": cs.onset_margin, "onset": th.onset,
                          "onset_floor": ONSET_FLOOR,
                          "onset_source": "margin x max walking feature (floor "
                                          f"{ONSET_FLOOR} m/s^2)"})
    result["walk"] = walk_info
    if cs.pushes == 0 and cs.thresholds_from is None:
        if cs.keep_cuts_from is not None:
            kept, where = cs.keep_cuts_from
            th = replace(th, strength_cuts=kept.strength_cuts,
                         direction_centers_deg=kept.direction_centers_deg,
                         n_pushes=kept.n_pushes, source=f"{kept.source}; kept from {where}")
            result["thresholds_note"] = (f"no pushes: strength cuts and direction sectors "
                                         f"kept from {where} ({kept.n_pushes} pushes); "
                                         "onset and walk template re-measured")
        else:
            result["thresholds_note"] = ("no pushes and no fitted calibration in force: the "
                                         "strength cuts are the untrained defaults; run "
                                         "with --pushes 150 to fit them")
    cal = cal.with_walk_template(template).with_thresholds(th)

    # 4. pushes
    records: list[PushRecord] = []
    fitted = False
    if cs.pushes > 0:
        cycle = 2.0 * robot.walk.step_pace
        jobs = []
        idx = 0
        cal_text = _cal_text(cal)
        spread = check_phase(cs.phase) == "random"
        for d in DIRECTIONS:
            for x in robot_pendulum(robot).distances:
                for _k in range(cs.pushes):
                    seed = trial_seed(cs.seed, surface.name, idx)
                    phase, off, height = operator_release(seed, True) if spread else (0, 0, 0)
                    tp = push_time(robot, TrialSpec("open_loop", push_phase=phase))
                    jobs.append(RunJob(cs.robot, cs.backend, surface.name, seed,
                                       tp + AFTER_PUSH, cs.options, cal_text, d, x, tp,
                                       index=idx, release_offset_m=off, push_height_m=height))
                    idx += 1
        recs = _run_all(jobs, cs, f"pushes on {surface.name}", progress)
        records = [push_record(r) for r in recs]
        if cs.thresholds_from is None:
            feats = [(p.direction, p.strength, p.peak, p.angle_deg)
                     for p in records if p.fit and p.detected]
            if len(feats) < 3:
                raise ParameterError(f"only {len(feats)} of the fitting pushes were detected; "
                                     "cannot fit thresholds (check the onset)")
            th = fit_thresholds(feats, base=th)
            th = replace(th, source=f"fit on {len(feats)} pushes on {surface.name} "
                                    f"({cs.backend})")
            fitted = True
            test = [p for p in records if not p.fit]
            split = ("fit on the even-indexed half of the pushes, measured on the "
                     "odd-indexed half (never used for fitting)")
        else:
            test = records
            split = "thresholds from the given file; every push is a test push"
        cal = cal.with_thresholds(th)
        conf = confusion([p.condition for p in test], [p.predicted(th) for p in test],
                         labels=list(CONDITION_LABELS) + ["stable"])
        ok_dir = sum(p.detected and th.classify_direction(p.angle_deg).label == p.direction
                     for p in test)
        ok_str = sum(p.detected and th.classify_strength(th.classify_direction(p.angle_deg),
                                                         p.peak).label == p.strength
                     for p in test)
        ok_both = sum(p.predicted(th) == p.condition for p in test)
        n = len(test)
        det = [p for p in test if p.detected]
        result["pushes"] = {
            "n_total": len(records), "n_test": n, "n_fit": len(records) - n, "split": split,
            "push_time_s": cycle, "phase": cs.phase,
            "detected": Rate(len(det), n).to_dict(),
            "direction_accuracy": Rate(ok_dir, n).to_dict(),
            "strength_accuracy": Rate(ok_str, n).to_dict(),
            "state_accuracy": Rate(ok_both, n).to_dict(),
            "latency_ms": _quantiles_ms([p.t_detect - p.t_push for p in det]),
            "onset_latency_ms": _quantiles_ms([p.t_onset - p.t_push for p in det]),
            "false_positives_before_push": int(sum(p.early_events for p in records)),
            "pushes_with_false_positive_before": int(sum(p.early_events > 0 for p in records)),
            "confusion": conf.to_dict(),
        }
    # 5. false positives in a fresh walk
    if cs.fp_seconds > 0:
        job = RunJob(cs.robot, cs.backend, surface.name,
                     trial_seed(cs.seed, surface.name, 7_000_000), cs.fp_seconds, cs.options,
                     _cal_text(cal))
        rec = _run_all([job], cs, f"false positives: {cs.fp_seconds:g} s walking", progress,
                       workers=1)[0]
        result["false_positives"] = {
            "seconds": cs.fp_seconds, "seed": job.seed, "count": len(rec.events),
            "events": [{"t": e[0], "state": e[1], "magnitude": e[2], "angle_deg": e[3]}
                       for e in rec.events[:20]],
            "max_feature": rec.max_feature, "onset": th.onset,
        }
    result["thresholds"] = th.to_dict()
    result["wall_s"] = time.perf_counter() - t_start
    cal = replace(cal, source=cs.command or "polaris calibrate-imu")
    return CalibrationReport(cal, result, records, fitted)
