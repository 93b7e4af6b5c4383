"""``polaris calibrate-imu``: stationary IMU calibration, walk template, push thresholds.

Thin: parses, calls :func:`polaris_cli.calibration.calibrate`, renders, writes the
calibration file (JSON, atomically) that the other commands read
(:func:`polaris_cli.calibration_files.load_default_calibration`), and the figures.
"""

from __future__ import annotations

import math
import shlex
import sys
from pathlib import Path
from typing import Any

import typer

from polaris_cli.calibration import CalibrationSettings, calibrate
from polaris_cli.calibration_files import (
    default_calibration_path,
    resolve_calibration,
    surface_calibration_name,
)
from polaris_cli.commands import options
from polaris_cli.commands.options import check_push_model, serial_flags
from polaris_cli.errors import ParameterError, PolarisError
from polaris_cli.experiment import check_phase
from polaris_cli.imu import ImuCalibration
from polaris_cli.output import (
    Operator,
    check_out_dir,
    check_out_file,
    console,
    print_json,
    write_atomic,
)
from polaris_cli.report import _plt, _save
from polaris_cli.robot import load_robot
from polaris_cli.surfaces import load_surface

ROBOT_HELP = "Robot name (a plugin registered it) or path to a folder with robot.toml."

_COLOURS = {"back": "tab:blue", "right": "tab:orange", "front": "tab:green", "left": "tab:red"}


def _rate(d: dict[str, Any]) -> str:
    if not d.get("n"):
        return "-"
    return (f"{100 * d['rate']:.1f}% [{100 * d['ci95_low']:.1f}, {100 * d['ci95_high']:.1f}] "
            f"({d['successes']}/{d['n']})")


# --------------------------------------------------------------------------- figures


def write_figures(out_dir: Path, pushes: list[Any], result: dict[str, Any]) -> list[Path]:
    """Figure 3.27 (polar: detected angle vs peak acceleration of every push, coloured by
    the side hit, size by strength) and one figure per condition like 3.28-3.39
    (detected angles on top, accelerations below)."""

    plt = _plt()
    tag = (f"n={len(pushes)}, seed {result['seed']}, {result['backend']}, "
           f"{result['surface']}, {result['robot']}, v{result['version']}")
    written: list[Path] = []
    det = [p for p in pushes if p.detected]
    fig = plt.figure(figsize=(6.5, 6.8))
    ax = fig.add_subplot(projection="polar")
    ax.set_theta_zero_location("N")  # 0 deg = back at the top, as the thesis draws it
    ax.set_theta_direction(-1)  # clockwise: 90 = right
    sizes = {"light": 12, "medium": 30, "strong": 60}
    for side, col in _COLOURS.items():
        for strength, sz in sizes.items():
            sel = [p for p in det if p.direction == side and p.strength == strength]
            if sel:
                ax.scatter([math.radians(p.angle_deg) for p in sel], [p.peak for p in sel],
                           s=sz, c=col, alpha=0.5, edgecolors="none",
                           label=f"{side}" if strength == "medium" else None)
    ax.legend(loc="lower left", bbox_to_anchor=(-0.15, -0.12), fontsize=8, title="side hit")
    ax.set_title(f"detected angle and peak acceleration (m/s²) of every push\n{tag}",
                 fontsize=8)
    written.append(_save(fig, out_dir / "pushes_polar.png"))
    for side in ("back", "right", "front", "left"):
        for strength, dist in (("light", 30), ("medium", 40), ("strong", 50)):
            sel = [p for p in det if p.direction == side and p.strength == strength]
            n_all = sum(p.direction == side and p.strength == strength for p in pushes)
            fig, (a1, a2) = plt.subplots(2, 1, figsize=(6, 5))
            if sel:
                a1.hist([p.angle_deg if side != "back" or p.angle_deg < 180 else
                         p.angle_deg - 360 for p in sel], bins=30, color=_COLOURS[side])
                a2.hist([p.peak for p in sel], bins=30, color=_COLOURS[side])
            a1.set_xlabel("detected angle (deg; 0 back, 90 right, 180 front, 270 left)")
            a2.set_xlabel("peak horizontal acceleration (m/s²)")
            for a in (a1, a2):
                a.set_ylabel("pushes")
            a1.set_title(f"{n_all} pushes on the {side} from {dist} cm ({len(sel)} detected)"
                         f"\n{tag}", fontsize=8)
            fig.tight_layout()
            written.append(_save(fig, out_dir / f"pushes_{side}_{dist}cm.png"))
    return written


# --------------------------------------------------------------------------- rendering


def _short(label: str) -> str:
    if "-" not in label:
        return label[:2]
    side, strength = label.split("-")
    return side[0].upper() + strength[0]


def render(result: dict[str, Any]) -> None:
    from rich.table import Table

    st = result["stationary"]
    t = Table(title=f"stationary: {st['n_samples']} readings at {st['n_poses']} holding "
                    f"poses ({result['backend']}, seed {result['seed']})")
    t.add_column("")
    for ax in ("x", "y", "z"):
        t.add_column(ax, justify="right")
    t.add_row("acc bias (m/s²)", *[f"{v:+.5f}" for v in st["acc_bias"]])
    t.add_row("  ± std error", *[f"{v:.5f}" for v in st["acc_bias_stderr"]])
    if "simulated_acc_bias" in st:
        t.add_row("simulated unit's bias", *[f"{v:+.5f}" for v in st["simulated_acc_bias"]])
        t.add_row("error / 3σ/√N", *[f"{e:+.5f} / {tol:.5f}" for e, tol in
                                       zip(st["acc_bias_error"],
                                           st["acc_bias_tolerance_3sigma_rootN"], strict=True)])
    t.add_row("acc noise σ (m/s²)", *[f"{v:.5f}" for v in st["acc_noise"]])
    t.add_row("gyro bias (°/s)", *[f"{math.degrees(v):+.4f}" for v in st["gyro_bias"]])
    t.add_row("gyro noise σ (°/s)", *[f"{math.degrees(v):.4f}" for v in st["gyro_noise"]])
    console.print(t)
    console.print(f"gravity reads {st['gravity']:.4f} ± {st['gravity_stderr']:.4f} m/s²")
    w = result.get("walk", {})
    if "onset" in w:
        extra = ""
        if "max_walking_feature" in w:
            extra = (f" = {w['onset_margin']:g} × {w['max_walking_feature']:.3f} m/s², the "
                     f"largest feature in {w['onset_walks']} × {w['onset_walk_s']:g} s of "
                     "walking without pushes")
        console.print(f"walk: stride {w['period_s']:.3f} s, template {w['template']}; "
                      f"onset {w['onset']:.3f} m/s²{extra}")
    p = result.get("pushes")
    if p:
        conf = p["confusion"]
        labels = conf["labels"]
        tab = Table(title=f"confusion on {p['n_test']} test pushes (rows: true condition, "
                          f"columns: detected state); {p['split']}")
        tab.add_column("true")
        short = [_short(lab) for lab in labels]
        for s in short:
            tab.add_column(s, justify="right")
        for lab, row in zip(labels, conf["matrix"], strict=True):
            if sum(row) == 0 and lab == "stable":
                continue
            tab.add_row(_short(lab), *[str(v) if v else "." for v in row])
        console.print(tab)
        console.print("B/R/F/L = hit on the back/right/front/left, l/m/s = light/medium/"
                      "strong (30/40/50 cm), st = stable (missed)")
        console.print(f"detected:  {_rate(p['detected'])}")
        console.print(f"direction: {_rate(p['direction_accuracy'])}")
        console.print(f"strength:  {_rate(p['strength_accuracy'])}")
        console.print(f"state:     {_rate(p['state_accuracy'])}")
        lat, on = p["latency_ms"], p["onset_latency_ms"]
        console.print(f"latency from push start: detection median {lat['median']:.0f} ms, "
                      f"p95 {lat['p95']:.0f} ms (onset median {on['median']:.0f} ms, p95 "
                      f"{on['p95']:.0f} ms)")
        console.print(f"false positives before the push: {p['false_positives_before_push']}"
                      f" (in {p['pushes_with_false_positive_before']} of {p['n_total']} runs)")
    fp = result.get("false_positives")
    if fp:
        console.print(f"false positives in {fp['seconds']:g} s of walking without pushes: "
                      f"[bold]{fp['count']}[/bold] (largest feature {fp['max_feature']:.3f} "
                      f"m/s², onset {fp['onset']:.3f})")
    if result.get("out"):
        console.print(f"calibration written to {result['out']}")
    if result.get("replaced"):
        r = result["replaced"]
        console.print(f"it replaced the previous {r['file']}, kept as {r['backup']} "
                      f"(restore: {r['restore']})")
    if result.get("thresholds_note"):
        console.print(result["thresholds_note"])
    for f in result.get("figures", []):
        console.print(f"figure {f}")
    console.print(f"wall time {result['wall_s']:.1f} s")


def _describe(path: Path) -> str:
    """What a calibration file holds, in a few words, for the refusal to replace it."""

    try:
        cal = ImuCalibration.load(path)
    except PolarisError:
        return "not a readable calibration"
    th = cal.thresholds
    return (f"{cal.device or 'unknown device'}, strength cuts fitted on {th.n_pushes} pushes"
            if th.n_pushes else f"{cal.device or 'unknown device'}, no fitted strength cuts")


# --------------------------------------------------------------------------- command


def register(app: typer.Typer) -> None:
    @app.command("calibrate-imu")
    def calibrate_imu(
        backend: str = typer.Option("pybullet", "--backend", help="pybullet | fake | ..."),
        robot: str = typer.Option("polaris", "--robot", help=ROBOT_HELP),
        samples: int = typer.Option(2800, "--samples",
                                    help="Stationary readings in all, split over the three "
                                         "holding poses (thesis: 2800+)."),
        pushes: int = typer.Option(150, "--pushes",
                                   help="Pushes per side × release distance while walking "
                                        "(150: the thesis's 1800); 0: none, and the strength "
                                        "cuts and sectors of the calibration in force are "
                                        "kept."),
        surface: str = typer.Option("concrete", "--surface",
                                    help="concrete | carpet | turf | a surface .toml"),
        out: str | None = typer.Option(None, "--out",
                                       help="Calibration file to write (default "
                                            "$POLARIS_HOME/<robot>/imu_calibration.<surface>"
                                            ".json, POLARIS_HOME defaulting to ~/.polaris; "
                                            "imu_calibration.<backend>.<surface>.json for "
                                            "a simulator other than pybullet)."),
        force: bool = typer.Option(False, "--force",
                                   help="Replace an existing calibration file (the old one "
                                        "is kept as FILE.bak)."),
        plot: str | None = typer.Option(None, "--plot", help="Write figures to this folder."),
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of every run (trial seeds derive "
                                                   "from it)."),
        workers: int = typer.Option(1, "--workers", help="Parallel worker processes."),
        executor: str | None = options.EXECUTOR,
        address: str | None = options.ADDRESS,
        thresholds: str | None = typer.Option(
            None, "--thresholds",
            help="Use the push thresholds (onset, cuts, sectors, filter) of this calibration "
                 "file instead of fitting; every push is then a test push (e.g. turf with "
                 "concrete thresholds)."),
        template_from: str | None = typer.Option(
            None, "--template-from",
            help="Use the walk template of this calibration file instead of recording one "
                 "on --surface."),
        fp_seconds: float = typer.Option(60.0, "--fp-seconds",
                                         help="Seconds of walking without pushes in which "
                                              "every detection is a false positive."),
        walk_seconds: float = typer.Option(60.0, "--walk-seconds",
                                           help="Length of each of the two walks without "
                                                "pushes that the onset is fitted on."),
        onset_margin: float = typer.Option(1.5, "--onset-margin",
                                           help="Onset = margin × the largest feature seen "
                                                "while walking without pushes."),
        phase: str = typer.Option("random", "--phase",
                                  help="random: each push at a random phase of the stride "
                                       "after two steps, ±1 cm release, ±2 cm height, as "
                                       "`polaris eval` (default) | fixed: right after two "
                                       "steps (the thesis's moment)."),
        imu: str | None = typer.Option(None, "--imu",
                                       help="IMU noise model: phidget_spatial_precision | "
                                            "mpu6050 | ideal (default: the robot's); with "
                                            "--backend serial the IMU device: phidget | "
                                            "mpu6050 | none (default robot.toml [serial])."),
        physics_hz: float | None = typer.Option(None, "--physics-hz",
                                                help="pybullet physics rate (Hz)."),
        imu_rate: float | None = typer.Option(None, "--imu-rate", help="IMU samples/s."),
        push_model: str = typer.Option(
            "force", "--push-model",
            help="The simulated pushes: force (eqs. 3.27-3.32, the default) | pendulum (the "
                 "robot's pendulum body hits the torso; pybullet, mujoco)."),
        json_out: bool = typer.Option(False, "--json", help="Print one JSON document."),
        port: str | None = options.PORT,
        baud: int | None = options.BAUD,
        protocol: str | None = options.PROTOCOL,
        imu_port: str | None = options.IMU_PORT,
        yes: bool = typer.Option(False, "--yes", help="Serial: wait for no Enter between "
                                                      "the operator's instructions."),
    ) -> None:
        """Calibrate the IMU and the push detector (thesis §3.2.1.5, §3.4.3.1).

        Stationary: bias, noise and gravity from --samples readings at three holding
        poses.  Walking without pushes: the walk's own reading (template) and the onset.
        With --pushes N: N pushes per side × 30/40/50 cm (--phase), strength cuts
        and direction sectors fitted on half, confusion and accuracy on the other half.
        Then --fp-seconds of walking in which every detection is a false positive.

        With --backend serial the robot is real: you are told how to hold it for each
        stationary pose (Enter when it is still), to stand it up before each walk, and
        when and where to push it.
        """

        serial = serial_flags(backend, port=port, baud=baud, protocol=protocol,
                              imu=imu if backend == "serial" else None, imu_port=imu_port)
        if workers < 1:
            raise ParameterError(f"--workers {workers} must be >= 1")
        if serial is not None and workers != 1:
            raise ParameterError(f"--workers {workers}: one real robot walks one run at a "
                                 "time; use --workers 1 with --backend serial")
        check_push_model(push_model)
        if serial is not None:
            if push_model != "force":
                raise ParameterError("--push-model sets the simulated push; with --backend "
                                     "serial the person's push is the push")
            if physics_hz or imu_rate:
                raise ParameterError("--physics-hz and --imu-rate set the simulator, not "
                                     "--backend serial")
            imu = None  # the device, in serial
        if not (math.isfinite(fp_seconds) and fp_seconds >= 0):
            raise ParameterError(f"--fp-seconds {fp_seconds} must be >= 0")
        if not (math.isfinite(walk_seconds) and walk_seconds > 0):
            raise ParameterError(f"--walk-seconds {walk_seconds} must be > 0")
        if not (math.isfinite(onset_margin) and onset_margin >= 1.0):
            raise ParameterError(f"--onset-margin {onset_margin} must be >= 1")
        check_phase(phase)
        spec = load_robot(robot)
        surf = load_surface(surface).name
        path = check_out_file(Path(out).expanduser() if out else default_calibration_path(
            spec.name).with_name(surface_calibration_name(surf, backend)))
        backup = path.with_name(path.name + ".bak")
        if path.exists() and not force:
            raise ParameterError(f"--out {path} exists ({_describe(path)}); pass --force to "
                                 f"replace it (the old one is kept as {backup.name}), or "
                                 "choose another --out")
        if plot:
            check_out_dir(plot, "--plot")
        keep = None
        if pushes == 0 and thresholds is None:
            cur, cur_path = resolve_calibration(spec, None, warn=False, backend=backend,
                                                surface=surf)
            if cur.thresholds.n_pushes == 0 and serial is not None:
                # no calibration of the real robot yet: the cuts fitted in simulation are
                # a start (recalibrate with pushes for the robot's own)
                cur, cur_path = resolve_calibration(spec, None, warn=False, surface=surf)
            if cur.thresholds.n_pushes > 0:
                keep = (cur.thresholds, str(cur_path))
        th_from = ImuCalibration.load(thresholds) if thresholds else None
        tm_from = ImuCalibration.load(template_from) if template_from else None
        options = tuple((k, v) for k, v in (("imu_model", imu), ("physics_hz", physics_hz),
                                             ("imu_rate", imu_rate), ("serial", serial),
                                             ("push_model", None if push_model == "force"
                                              else push_model))
                        if v is not None)
        command = "polaris " + " ".join(shlex.quote(a) for a in sys.argv[1:]) \
            if sys.argv and sys.argv[0].endswith("polaris") else \
            f"polaris calibrate-imu --backend {backend} --robot {robot} --surface {surface} " \
            f"--samples {samples} --pushes {pushes} --seed {seed}"
        cs = CalibrationSettings(
            robot=robot, backend=backend, surface=surface, samples=samples, pushes=pushes,
            seed=seed, workers=workers, executor=executor, address=address,
            onset_margin=onset_margin, fp_seconds=fp_seconds,
            onset_walk_s=walk_seconds,
            phase=phase, thresholds_from=th_from, template_from=tm_from, keep_cuts_from=keep,
            options=options, command=command,
            operator=Operator(yes) if serial is not None else None)
        rep = calibrate(cs, progress=not json_out)
        result = dict(rep.result)
        if path.exists():
            write_atomic(backup, path.read_bytes())
            result["replaced"] = {"file": str(path), "backup": str(backup),
                                  "restore": f"mv {shlex.quote(str(backup))} "
                                             f"{shlex.quote(str(path))}"}
        rep.calibration.save(path)
        result["out"] = str(path)
        if plot:
            figs = write_figures(Path(plot), rep.pushes, result) if rep.pushes else []
            result["figures"] = [str(f) for f in figs]
        if json_out:
            result["push_records"] = [p.to_dict() for p in rep.pushes]
            print_json(result)
            return
        render(result)
