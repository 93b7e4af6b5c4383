"""``polaris push --dir front --dist 40``: one push trial with its timeline."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from polaris_cli.commands.robot import ROBOT_HELP
from polaris_cli.output import console, print_json

GAIT_HELP = ("Walking engine: feedback (swing foot placed from the state estimate, plans "
             "act at once; default) | thesis (the thesis's open-loop engine, plans at the "
             "next step boundary).")
DIR_HELP = ("Side of the torso that is hit: front, back, left, right, or degrees "
            "(0 = back, 90 = right, 180 = front, 270 = left).")


def check_gait(gait: str) -> None:
    """``--gait`` names one of the walking engine's modes (exit 2 otherwise)."""
    from polaris_cli.errors import UnknownNameError
    from polaris_cli.gait import GAIT_MODES

    if gait not in GAIT_MODES:
        raise UnknownNameError("gait mode", gait, list(GAIT_MODES))


def register(app: typer.Typer) -> None:
    @app.command("push")
    def push_cmd(
        direction: str = typer.Option("front", "--dir", help=DIR_HELP),
        dist: float | None = typer.Option(
            40.0, "--dist", help="Pendulum release distance, cm (thesis: 30/40/50 = light/"
                                 "medium/strong; 2 kg on a 1.4 m rope, eqs. 3.27-3.32)."),
        impulse: float | None = typer.Option(
            None, "--impulse", help="Instead of --dist: the push impulse, N·s (over 0.1 s)."),
        strategy: str = typer.Option("dcm_step", "--strategy", help="Recovery strategy "
                                     "(see `polaris plugins`; the thesis's: cmp, rl, drl)."),
        policy: str | None = typer.Option(None, "--policy",
                                          help="Trained policy file for rl/drl."),
        backend: str = typer.Option("pybullet", "--backend", help="pybullet | fake | ..."),
        surface: str = typer.Option("concrete", "--surface",
                                    help="concrete | carpet | turf | path to a .toml"),
        robot: str = typer.Option("polaris", "--robot", help=ROBOT_HELP),
        phase: float | None = typer.Option(
            None, "--phase", help="Push at this fraction [0, 1) of the gait cycle after the "
                                  "first two steps (default: right after them)."),
        push_model: str = typer.Option(
            "force", "--push-model", help="force: eqs. 3.27-3.32 (F = m·v/Δt for 0.1 s at "
            "the bottom of the torso); pendulum: a real 2 kg body on the 1.4 m rope hits "
            "the torso (pybullet), and the impulse it delivers is reported."),
        gait: str = typer.Option("feedback", "--gait", help=GAIT_HELP),
        seed: int = typer.Option(0, "--seed", help="Seed of the trial (sensor noise)."),
        gui: bool = typer.Option(False, "--gui", help="Open the pybullet window."),
        video: Path | None = typer.Option(None, "--video", help="Write a .gif of the trial."),
        json_out: bool = typer.Option(False, "--json", help="Print one JSON document."),
    ) -> None:
        """Walk two steps, get pushed, detect, react: the timeline and the outcome."""
        from polaris_cli import __version__
        from polaris_cli.errors import ParameterError
        from polaris_cli.experiment import TrialSpec
        from polaris_cli.push import parse_direction
        from polaris_cli.trial import default_policy, run_trial

        parse_direction(direction)
        if impulse is not None:
            dist_m = None
        elif dist is None or not 0 < dist < 140:
            raise ParameterError(f"--dist {dist} cm: use a release distance in (0, 140) cm "
                                 "(the rope is 140 cm long)")
        else:
            dist_m = dist / 100.0
        if phase is not None and not 0 <= phase < 1:
            raise ParameterError(f"--phase {phase}: use a fraction in [0, 1)")
        if video is not None:
            from polaris_cli.video import check_video_path

            check_video_path(video)
        if push_model not in ("force", "pendulum"):
            raise ParameterError(f"--push-model {push_model}: use force or pendulum")
        check_gait(gait)
        spec = TrialSpec(strategy=strategy, surface=surface, robot=robot, backend=backend,
                         direction=direction, distance_m=dist_m, impulse_ns=impulse, seed=seed,
                         policy=policy or default_policy(strategy, robot), push_phase=phase,
                         options=(("push_model", push_model), ("gait", gait)))
        res = run_trial(spec, gui=gui, video=video)
        doc = {
            "robot": robot, "backend": backend, "model": res.model_label, "surface": surface,
            "strategy": strategy, "policy": spec.policy, "seed": seed, "version": __version__,
            "gait": gait,
            "push": {"direction": direction, "angle_deg": res.angle_deg,
                     "distance_cm": dist, "impulse_ns": res.impulse_ns, "force_n": res.force_n,
                     "model": push_model, "delivered_impulse_ns": res.delivered_impulse_ns},
            "detected": res.detected, "detect_latency_s": res.detect_latency,
            "plan": list(res.plan), "acted": res.acted, "survived": res.survived,
            "success": res.success, "fell_after_s": res.fell_at,
            "timeline": [{"t": t, "event": e} for t, e in res.timeline],
        }
        if json_out:
            print_json(doc)
            return
        t = Table(title=f"{strategy} on {surface}, {backend} ({res.model_label}), seed {seed}")
        t.add_column("t (s)", justify="right")
        t.add_column("event")
        for when, what in res.timeline:
            t.add_row(f"{when:.3f}", what)
        console.print(t)
        for i, p in enumerate(res.plan):
            console.print(f"step {i + 1}: " + ", ".join(f"{k}={v:.4g}" for k, v in p.items()))
        verdict = "[green]recovered[/green]" if res.success else (
            "[yellow]survived without acting[/yellow]" if res.survived else "[red]fell[/red]")
        console.print(f"outcome: {verdict}")
