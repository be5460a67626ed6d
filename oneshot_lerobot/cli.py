"""`oneshot <verb>`: the command line. Parsing only; each verb calls one function of a stage.

Heavy modules (mujoco, torch, lerobot) are imported inside the verb that needs them, so `oneshot --help` and
`oneshot <verb> --help` answer at once. Errors a user can fix are one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .constants import CAMERA_HEIGHT, POLICY_MODES
from .errors import EXIT_INTERRUPTED, EXIT_USAGE, OneShotError
from .errors import UsageError as UserError
from .resources import DEFAULT_SUITE, SUITES, TWIN_RECIPE

BAG_FORMATS = ("ros1", "mcap", "sqlite3")
DEMO_EVAL_SUITE = DEFAULT_SUITE
DEMO_EVAL_EPISODES = 6  # the demo's evaluation: enough to see the spread, short enough for one command
DEMO_EVAL_VIDEOS = 2
MIN_CALIBRATION_DRAGS = 5  # one more than the constants of the larger RFT fit
DEMO_SELFEVAL_TRIALS = 16  # about 3 of `make demo`'s 19 minutes on 2 cores (its greedy decisions settle by ~12)
DEMO_COACH_GOAL_G = 100.0  # the paper's coaching goal ("unscoop 100 g")
DEMO_COACH_SCOOP_TRIALS = 12  # the scoop on z first: what it carries sets what the pour can deliver
DEMO_COACH_POUR_TRIALS = 6  # then the paper's input, the unscoop on pitch down
# Verbs that never need the hub: they run with HF_HUB_OFFLINE=1 (LeRobot would otherwise ask the hub about a local
# dataset root it finds incomplete). A verb that reads a repo id or pushes decides for itself. Decided here, once.
OFFLINE_VERBS = ("record", "inspect", "convert", "learn", "eval", "self-eval", "coach", "rft-calibrate", "demo",
                 "replay")
# Verbs that read a folder where a hub repo id (NS/NAME[@REVISION]) may stand instead: verb -> (argument, kind). The
# repo is fetched into the hub cache before the verb goes offline (hub.resolve_repo).
REPO_ARGS = {"eval": ("policy", "policy"), "learn": ("dataset", "dataset"), "self-eval": ("policy", "policy"),
             "coach": ("policy", "policy"), "replay": ("dataset", "dataset")}
COACH_SCRIPT_KEYS = ("goal_g", "skill", "axis", "direction", "trials", "method", "seed", "full_trials", "pour")


def _xy(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not 'X,Y' in metres (e.g. 0.02,0.13)") from exc
    return (x, y)


def _infer_format(out: Path, fmt: str | None) -> str:
    if fmt:
        return fmt
    return "ros1" if out.suffix == ".bag" else "mcap"


def _add_twin_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("twin settings")
    g.add_argument("--seed", type=int, default=0, help="randomizes container positions, ball count, speeds, tremor (default 0)")
    g.add_argument("--balls", type=int, default=None, help="number of steel balls (default: drawn from 270-330 by the seed)")
    g.add_argument("--radius", type=float, default=None, help="ball radius in m (default 0.005)")
    g.add_argument("--source-xy", type=_xy, default=None, metavar="X,Y", help="source container centre on the table, m (given positions are not shifted by the seed)")
    g.add_argument("--target-xy", type=_xy, default=None, metavar="X,Y", help="target container centre on the table, m")
    g.add_argument("--width", type=int, default=None, help="camera image width in pixels (default 640)")
    g.add_argument("--height", type=int, default=None, help="camera image height in pixels (default 480)")


def _given(value, default):
    """A flag's value where it was given (0 included: the check that follows refuses it in one line), else the
    default. `value or default` would quietly run a refused 0 as the default."""
    return default if value is None else value


def _add_runner_options(p: argparse.ArgumentParser, *, what: str, default_workers: str) -> None:
    """`--workers`, `--backend`, `--ray-address`: the same on every verb that runs jobs (parallel.py)."""
    from .parallel import BACKENDS, DEFAULT_BACKEND

    g = p.add_argument_group("parallel runs")
    g.add_argument("--workers", type=int, default=None, help=f"{what} run at once (default {default_workers})")
    g.add_argument("--backend", choices=BACKENDS, default=DEFAULT_BACKEND,
                   help="process: local worker processes (default); ray: Ray tasks, on a local Ray instance sized to "
                        "--workers or on the cluster at --ray-address")
    g.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="join this Ray cluster (e.g. auto, or ray://HEAD:10001) instead of starting a local instance; "
                        "its nodes need oneshot-lerobot installed")


def _base_config(args: argparse.Namespace):
    import dataclasses

    from .twin.config import TwinConfig

    cfg = TwinConfig()
    if args.radius is not None:
        cfg = cfg.replace(ball_radius=args.radius)
    if args.source_xy is not None:
        cfg = cfg.replace(source=dataclasses.replace(cfg.source, position=args.source_xy))
    if args.target_xy is not None:
        cfg = cfg.replace(target=dataclasses.replace(cfg.target, position=args.target_xy))
    if getattr(args, "width", None) is not None or getattr(args, "height", None) is not None:
        cam = dataclasses.replace(cfg.camera, width=_given(args.width, cfg.camera.width),
                                  height=_given(args.height, cfg.camera.height))
        scale = cam.height / float(CAMERA_HEIGHT)
        cfg = cfg.replace(camera=dataclasses.replace(cam, fx=cfg.camera.fx * scale, fy=cfg.camera.fy * scale))
    return cfg


def cmd_record(args: argparse.Namespace) -> int:
    from .twin.recorder import record_demonstration

    out = Path(args.out)
    fmt = _infer_format(out, args.format)
    summary = record_demonstration(out, fmt, seed=args.seed, n_balls=args.balls, operator=args.operator,
                                   overwrite=args.overwrite, base=_base_config(args), progress=not args.quiet,
                                   shift_containers=args.source_xy is None and args.target_xy is None)
    print("\n".join(summary.lines()))
    return 0


def _recipe_with_defs(path: str, msg_defs: list[str] | None):
    from .bags.recipe import Recipe, load_recipe

    recipe = load_recipe(path)
    if msg_defs:
        recipe = Recipe(**{**recipe.__dict__, "msg_definitions": tuple(recipe.msg_definitions) + tuple(
            str(Path(d).resolve()) for d in msg_defs)})
    return recipe


def cmd_inspect(args: argparse.Namespace) -> int:
    from .bags.inspect import format_report, inspect_bag, suggest_recipe, write_recipe

    reports = []
    for bag in args.bags:
        report = inspect_bag(Path(bag), args.msg_def or ())
        reports.append(report)
        print(format_report(report))
    if args.recipe_out:
        recipe = suggest_recipe(reports, fps=args.fps, task=args.task)
        write_recipe(recipe, Path(args.recipe_out), reports, overwrite=args.overwrite)
        print(f"suggested recipe written to {args.recipe_out}: edit it, then `oneshot convert ... --recipe {args.recipe_out}`")
    return 0


def cmd_convert(args: argparse.Namespace) -> int:
    """Convert (or dry-run) the bags; with --json the summary is the only thing on stdout, even on an error."""
    import contextlib
    import json

    from .bags.batch import BatchFailed, dry_run_lines, stdout_for_json, summary_json
    from .bags.convert import convert_bags, dry_run_bags
    from .bags.discover import expand_bags
    from .parallel import RunnerConfig

    with stdout_for_json() if args.json else contextlib.nullcontext(sys.stdout) as real_stdout:
        statuses: list = []
        out = Path(args.out) if args.out else None
        try:
            if out is None and not args.dry_run:
                raise UserError("--out is required (the dataset root folder to create), except with --dry-run")
            runner = RunnerConfig(args.backend, _given(args.workers, 1), args.ray_address)
            bags, notes = expand_bags(args.bags)
            for note in notes:
                print(note, file=sys.stderr if args.json else sys.stdout)
            recipe = _recipe_with_defs(args.recipe, args.msg_def)
            if args.dry_run:
                dry = dry_run_bags(bags, recipe, runner=runner, vcodec=args.vcodec, quiet=args.quiet)
                if args.json:
                    payload = summary_json(dry.statuses, out=None, repo_id=None, dry_run=True,
                                           seconds=dry.seconds, alignments=dry.alignments)
                    print(json.dumps(payload, indent=1), file=real_stdout)
                else:
                    print("\n".join(dry_run_lines(dry.statuses, dry.alignments)))
                return EXIT_USAGE if dry.failed else 0
            summary = convert_bags(bags, recipe, out, repo_id=args.repo_id, runner=runner, overwrite=args.overwrite,
                                   vcodec=args.vcodec, quiet=args.quiet, skip_failed=args.skip_failed,
                                   resume=args.resume)
        except OneShotError as exc:  # BatchFailed says what became of every bag; nothing was written
            if args.json:
                statuses = exc.statuses if isinstance(exc, BatchFailed) else statuses
                payload = summary_json(statuses, out=None, repo_id=args.repo_id, dry_run=args.dry_run,
                                       error=" ".join(str(exc).split()))
                print(json.dumps(payload, indent=1), file=real_stdout)
            raise
        if args.json:
            payload = summary_json(summary.statuses, out=summary.out, repo_id=summary.repo_id, dry_run=False,
                                   episodes=summary.episodes, frames=summary.frames, seconds=summary.seconds)
            print(json.dumps(payload, indent=1), file=real_stdout)
        else:
            print("\n".join(summary.lines()))
    if summary.failed:
        print(f"oneshot convert: error: {len(summary.failed)} of {len(summary.statuses)} bag(s) did not convert "
              f"({', '.join(s.bag for s in summary.failed)}); the dataset at {summary.out} holds the others",
              file=sys.stderr)
        return EXIT_USAGE
    return 0


def cmd_learn(args: argparse.Namespace) -> int:
    from .learn import learn

    result = learn(Path(args.dataset), Path(args.out), episode=args.episode, objects=args.objects, poses=args.poses,
                   overwrite=args.overwrite, bc_dataset=Path(args.bc_dataset) if args.bc_dataset else None,
                   progress=not args.quiet)
    print("\n".join(result.lines()))
    return 0


def _eval_suite(args: argparse.Namespace):
    """The suite file with the command line's overrides; `--episodes 0` is refused like a bad suite."""
    from .evaluation.suite import load_suite

    if args.episodes is not None and args.episodes < 1:
        raise UserError(f"--episodes {args.episodes}: run at least 1 episode")
    if args.seed is not None and args.seed < 0:
        raise UserError(f"--seed {args.seed}: a seed is 0 or more")
    from .resources import find

    return load_suite(find(args.suite, SUITES)).replace(episodes=args.episodes, seed=args.seed)


def cmd_eval(args: argparse.Namespace) -> int:
    from .evaluation import evaluate

    policy = Path(args.policy)
    out = Path(args.out)
    suite = _eval_suite(args)
    derived = None
    if args.goal_g is not None:  # a coached policy at any goal in its coached range, by interpolation
        from .evaluation.coaching import goal_policy
        from .outputs import refuse_existing

        refuse_existing(out, overwrite=args.overwrite, what="output")  # before the derived policy is written
        derived = goal_policy(policy, args.goal_g / 1000.0, out.with_name(f"{out.name}-policy-{args.goal_g:g}g"),
                              overwrite=args.overwrite)
        print(f"policy at the goal {args.goal_g:g} g (coached parameters interpolated): {derived}")
    try:
        result = evaluate(derived or policy, out, suite=suite, mode=args.mode, workers=args.workers,
                          backend=args.backend, ray_address=args.ray_address, videos=args.videos,
                          overwrite=args.overwrite, repo_id=args.repo_id, progress=not args.quiet,
                          rollouts=not args.no_rollouts)
    except BaseException:
        if derived is not None:  # the derived policy belongs to this eval: it goes with it (Ctrl-C included)
            import shutil

            shutil.rmtree(derived, ignore_errors=True)
        raise
    print("\n".join(result.lines()))
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from .evaluation.replay import replay
    from .parallel import RunnerConfig

    chosen = [x for x in (args.episode is not None, args.episodes is not None, args.all) if x]
    if len(chosen) > 1:
        raise UserError("--episode, --episodes and --all: give one of them")
    spec = None if args.all else (str(args.episode) if args.episode is not None else (args.episodes or "0"))
    runner = RunnerConfig(args.backend, _given(args.workers, 1), args.ray_address)
    result = replay(Path(args.dataset), Path(args.out), episodes=spec, video=args.video, runner=runner,
                    overwrite=args.overwrite, progress=not args.quiet)
    print("\n".join(result.lines()))
    return 0


def cmd_self_eval(args: argparse.Namespace) -> int:
    from .evaluation.selfeval import rebuild_offline, self_evaluate
    from .parallel import RunnerConfig, default_workers

    if args.offline:
        if not args.rollouts:
            raise UserError("--offline rebuilds the Q-table from stored trials: pass --rollouts DIR (a selfeval/rollouts "
                            "folder `oneshot self-eval` wrote)")
        result = rebuild_offline(Path(args.rollouts), Path(args.out), policy=args.policy, overwrite=args.overwrite)
        print(f"rebuilt offline from {result.report['rollouts']} ({result.report['trials']} trials, no simulator): "
              f"greedy offsets {[round(v, 3) for v in result.report['greedy_offsets']]} rad, depth "
              f"{1000 * result.report['greedy_depth_offset_m']:+.0f} mm")
        print(f"policy folder: {result.out} (Q-table {result.out / 'qtables' / (result.report['qtable'] + '.json')})")
        return 0
    if args.rollouts:
        raise UserError("--rollouts is read only with --offline (an online run writes its own trial dataset)")
    if not args.policy:
        raise UserError("--policy is required (the policy folder to self-evaluate, e.g. out/demo/policy)")
    runner = RunnerConfig(args.backend, _given(args.workers, default_workers()), args.ray_address)
    from .evaluation.suite import load_suite
    from .resources import find

    if args.seed < 0:
        raise UserError(f"--seed {args.seed}: a seed is 0 or more")
    result = self_evaluate(args.policy, Path(args.out), trials=args.trials, bootstrap=args.bootstrap, seed=args.seed,
                           suite=load_suite(find(args.suite, SUITES)), runner=runner, overwrite=args.overwrite, progress=not args.quiet)
    print("\n".join(result.lines()))
    return 0


def _ask(prompt: str, parse, allowed: str) -> object:
    """Ask until the answer parses; a wrong one is asked again with the allowed values, or with why it cannot be
    (a goal beyond what the container holds). The end of input ends the dialogue with one line."""
    while True:
        try:
            answer = input(prompt).strip()
        except EOFError:
            print()
            raise UserError("--interactive: the input ended before the coach answered; nothing was run") from None
        try:
            return parse(answer)
        except OneShotError as exc:
            print(f"  {exc}; try again")
        except ValueError:
            print(f"  '{answer}' is not one of {allowed}; try again")


def _interactive_input(policy: str) -> tuple[float, str, str]:
    """The paper's dialogue: the robot asks the coach for the goal quantity (kg), then the axis and the direction."""
    from .evaluation.coaching import check_goal
    from .learning.bandit import AXIS_DIRECTIONS, direction_sign

    if not sys.stdin.isatty():
        raise UserError("--interactive needs a terminal (stdin is not one): give --goal-g, --axis and --direction, or "
                        "--coach FILE")
    from .policies.oneshot import policy_folder as pf

    pf.read_skill_sequence(pf.resolve_policy_folder(policy))  # a policy that cannot be coached fails before a question

    def goal(text: str) -> float:
        value = float(text) / 1000.0
        check_goal(policy, value)
        return value

    def known_axis(text: str) -> str:
        if text not in AXIS_DIRECTIONS:
            raise ValueError(text)
        return text

    goal_kg = _ask("robot: how many grams should I transfer? ", goal, "a quantity in grams above 0")
    axes = ", ".join(AXIS_DIRECTIONS)
    axis = _ask(f"robot: along which degree of motion should I change my skill ({axes})? ", known_axis, axes)

    def known_direction(text: str) -> str:
        direction_sign(axis, text)
        return text

    words = ", ".join(AXIS_DIRECTIONS[axis])
    direction = _ask(f"robot: which direction ({words})? ", known_direction, words)
    return goal_kg, axis, direction


COACH_SCRIPT_TYPES = {"goal_g": (int, float), "skill": str, "axis": str, "direction": str, "trials": int,
                      "method": str, "seed": int, "full_trials": bool, "pour": str}  # what each key of a coach script holds
COACH_SCRIPT_WORDS = {(int, float): "a number", str: "a word", int: "a whole number", bool: "true or false"}


def _scripted_input(path: str) -> dict:
    """A coach script's settings (COACH_SCRIPT_KEYS), each checked for its type: a typo is one line, not a
    traceback, and a quoted "false" is not taken for true."""
    from .yaml_files import load_yaml, reject_unknown_keys, require_mapping

    data = require_mapping(load_yaml(path, what="coach script", error=UserError), where=path, what="coach script")
    reject_unknown_keys(data, COACH_SCRIPT_KEYS, where=path)
    if "goal_g" not in data:
        raise UserError(f"{path}: a coach script needs goal_g (grams to transfer)")
    for key, value in data.items():
        kind = COACH_SCRIPT_TYPES[key]
        # YAML's true/false are bools, which Python also counts as ints: only full_trials takes one
        if isinstance(value, bool) is not (kind is bool) or not isinstance(value, kind):
            raise UserError(f"{path}: {key}: {value!r} is not {COACH_SCRIPT_WORDS[kind]}")
    return dict(data)


def cmd_coach(args: argparse.Namespace) -> int:
    from .evaluation.coaching import CoachInput, coach, rebuild_offline
    from .parallel import RunnerConfig

    if args.offline:
        if not args.rollouts:
            raise UserError("--offline rebuilds the bandit from stored trials: pass --rollouts DIR (a coach/rollouts "
                            "folder `oneshot coach` wrote)")
        if args.out or args.policy:
            raise UserError("--offline rebuilds the bandit's values from --rollouts and prints them; it writes no "
                            "policy: drop --out and --policy (the coached policy is the folder the trials came from)")
        import json

        from .constants import COACH_META_FILE
        from .learning.bandit import arm_label

        bandit = rebuild_offline(Path(args.rollouts))
        axis = json.loads((Path(args.rollouts) / COACH_META_FILE).read_text())["input"]["axis"]
        print(f"rebuilt offline from {args.rollouts} ({len(bandit.records)} trials, no simulator): values "
              f"{[round(v, 3) for v in bandit.values.tolist()]}, greedy arm {bandit.greedy()} "
              f"({arm_label(bandit.arms[bandit.greedy()], axis)})")
        return 0
    if not args.policy or not args.out:
        raise UserError("--policy and --out are required (the policy folder to coach and the new folder)")
    settings = {"skill": args.skill, "axis": args.axis, "direction": args.direction, "trials": args.trials,
                "method": args.method, "seed": args.seed, "full_trials": args.full_trials, "pour": args.pour}
    if args.coach:
        script = _scripted_input(args.coach)
        settings.update({k: v for k, v in script.items() if k != "goal_g"})
        goal_g = float(script["goal_g"])
    elif args.interactive:
        goal_kg, axis, direction = _interactive_input(args.policy)
        goal_g = 1000 * goal_kg
        settings.update(axis=axis, direction=direction)
    else:
        if args.goal_g is None:
            raise UserError("--goal-g is required (grams to transfer), or --interactive, or --coach FILE")
        goal_g = args.goal_g
    if int(settings["seed"]) < 0:
        raise UserError(f"--seed {settings['seed']}: a seed is 0 or more")
    request = CoachInput(goal_g / 1000.0, str(settings["skill"]), str(settings["axis"]), str(settings["direction"]))
    runner = RunnerConfig(args.backend, _given(args.workers, 1), args.ray_address)
    from .evaluation.suite import load_suite
    from .resources import find

    suite = load_suite(find(args.suite, SUITES))
    run = dict(trials=int(settings["trials"]), method=str(settings["method"]), seed=int(settings["seed"]),
               full_trials=bool(settings["full_trials"]), runner=runner, suite=suite, progress=not args.quiet,
               pour=str(settings["pour"]))
    if args.interactive:
        return _coach_interactively(args.policy, Path(args.out), request, run, overwrite=args.overwrite)
    result = coach(args.policy, Path(args.out), request, overwrite=args.overwrite, **run)
    print("\n".join(result.lines()))
    return 0


def _next_input(request, trials_left: int):
    """After a trial of the dialogue: go on (Enter), or the coach's new axis and direction ("z up"), asked again
    until it is one; None to go on."""
    from .evaluation.coaching import CoachInput
    from .learning.bandit import AXIS_DIRECTIONS, direction_sign

    def parse(text: str):
        if not text:
            return None
        words = text.split()
        if len(words) != 2 or words[0] not in AXIS_DIRECTIONS:
            raise ValueError(text)
        direction_sign(words[0], words[1])
        return CoachInput(request.goal_kg, request.skill, words[0], words[1])

    axes = "; ".join(f"{axis} {'/'.join(words)}" for axis, words in AXIS_DIRECTIONS.items())
    return _ask(f"robot: {trials_left} trial(s) left. Enter to go on with {request.axis} {request.direction}, or a new "
                f"input (axis direction, e.g. 'z up'): ", parse, f"an axis and a direction ({axes})")


def _coach_interactively(policy: str, out: Path, request, run: dict, *, overwrite: bool) -> int:
    """The dialogue's trials: after each the robot says what it delivered and the goal, and the coach may change the
    input. A change ends the run of the old input with its answer and starts one of the new input from that policy
    for the trials left. Each run writes a hidden folder beside --out; the last becomes --out, keeping the earlier
    ones' trials (`coaching.EARLIER_DIR`). Nothing is left at --out or beside it when the dialogue is cut short."""
    import os
    import shutil

    from .evaluation.coaching import coach
    from .outputs import refuse_existing

    refuse_existing(out, overwrite=overwrite, what="policy folder")

    def between(bandit, row, trials_left: int):
        carried = (f" of the {1000 * row['carried_kg']:.1f} g I carried to the pour (I aim to carry "
                   f"{1000 * bandit.target_kg:.0f} +-{1000 * bandit.band_kg:.0f} g)"
                   if bandit.quantity == "carried" and row.get("carried_kg") is not None else "")
        print(f"robot: trial {row['trial'] + 1}: I delivered {1000 * row['delivered_kg']:.1f} g{carried}; the goal "
              f"is {1000 * request.goal_kg:g} g")
        return _next_input(current, trials_left) if trials_left > 0 else None

    runs: list[Path] = []
    source, left, current = policy, run["trials"], request
    try:
        while True:
            folder = out.with_name(f".{out.name}.input-{len(runs) + 1}")
            result = coach(source, folder, current, **{**run, "trials": left}, overwrite=True,
                           between_trials=between, earlier=tuple(runs), publish_as=out)
            runs.append(folder)
            left -= result.report["trials"]
            if result.next_input is None:
                break
            print(f"input {len(runs)} ({current.skill} on {current.axis} {current.direction}): "
                  f"{result.lines()[1]}; now {result.next_input.axis} {result.next_input.direction}")
            source, current = folder, result.next_input
        if out.exists():
            shutil.rmtree(out)  # --overwrite was given (refused above otherwise)
        os.replace(runs.pop(), out)
    finally:
        for folder in runs:
            shutil.rmtree(folder, ignore_errors=True)
    from .evaluation.coaching import CoachResult

    print("\n".join(CoachResult(out, result.report).lines()))
    return 0


def cmd_rft_calibrate(args: argparse.Namespace) -> int:
    """Drags through the twin's bed, read with the wrist F/T, fitted by least squares into the policy folder's
    `rft_calibration.json` (self-evaluation's RFT bootstrap then uses it instead of the shipped default)."""
    from .outputs import refuse_existing
    from .perception.objects import load_objects
    from .policies.oneshot import policy_folder as pf
    from .rft.calibration import calibrate
    from .rft.model import scoop_dimensions
    from .twin.config import TwinConfig, source_bed_site
    from .twin.env import make_env

    if args.balls < 1:
        raise UserError(f"--balls {args.balls}: the bed needs at least one ball")
    if len(args.pitches) * len(args.depths) < MIN_CALIBRATION_DRAGS:
        raise UserError(f"--pitches x --depths gives {len(args.pitches) * len(args.depths)} drags: the fit of "
                        f"{MIN_CALIBRATION_DRAGS - 1} constants (Zhang-Goldman's k, C, tan gamma0 and the surface "
                        f"offset) needs at least {MIN_CALIBRATION_DRAGS}")
    folder = pf.resolve_policy_folder(args.policy)
    out = folder / pf.RFT_CALIBRATION_FILE
    refuse_existing(out, overwrite=args.overwrite, what="RFT calibration")
    db = load_objects(folder / pf.OBJECTS_FILE)
    cfg = TwinConfig(n_balls=args.balls)
    site = source_bed_site(cfg, db["source"].dimensions)
    env = make_env(cfg, obs_type="state", render_mode=None, max_episode_steps=100_000)
    from tqdm import tqdm

    bar = tqdm(desc="rft drags", unit="drag", disable=args.quiet, dynamic_ncols=True)
    try:
        cal = calibrate(env, site, scoop_dimensions(db), seed=args.seed, pitches=args.pitches, depths=args.depths,
                        progress=lambda run: (bar.set_postfix_str(f"pitch {run.pitch:+.2f} rad, depth "
                                                                  f"{1000 * run.depth:.0f} mm: {run.mean_drag:.2f} N"),
                                              bar.update(1)))
    finally:
        bar.close()
        env.close()
    cal.procedure["twin"] = {"n_balls": args.balls, "seed": args.seed}
    cal.save(out, overwrite=args.overwrite)
    for name, fit in cal.laws.items():
        params = ", ".join(f"{k}={v:.3g}" for k, v in fit["params"].items() if k != "rho")
        mark = " (preferred)" if name == cal.preferred else ""
        print(f"{name}{mark}: {params}; fit median relative error {fit['quality']['median_relative_error']:.1%}, "
              f"R2 {fit['quality']['r2']:.2f} over {fit['quality']['n_drags']} drags")
    print(f"wrote {out}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """The main job on the twin: record a demonstration as a rosbag, inspect, convert, learn, self-evaluate, and
    evaluate the untuned and the self-evaluated policy side by side on the same episodes."""
    from .twin.recorder import record_demonstration

    if args.eval_episodes < 1:
        raise UserError(f"--eval-episodes {args.eval_episodes}: evaluate at least 1 episode")
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    bag = out_dir / ("demo.bag" if args.format == "ros1" else "demo")
    steps = 9
    print(f"[1/{steps}] recording a human demonstration in the twin -> {bag}")
    summary = record_demonstration(bag, args.format, seed=args.seed, n_balls=args.balls, operator="human",
                                   overwrite=args.overwrite, base=_base_config(args), progress=not args.quiet,
                                   shift_containers=args.source_xy is None and args.target_xy is None)
    print("\n".join(summary.lines()))

    from .bags.convert import convert_bags
    from .bags.inspect import format_report, inspect_bag

    print(f"\n[2/{steps}] inspecting {bag}")
    print(format_report(inspect_bag(bag)))
    dataset = out_dir / "dataset"
    print(f"\n[3/{steps}] converting it with the shipped recipe {TWIN_RECIPE.name} -> {dataset}")
    converted = convert_bags([bag], _recipe_with_defs(str(TWIN_RECIPE), None), dataset, overwrite=args.overwrite,
                             quiet=args.quiet)
    print("\n".join(converted.lines()))

    from .learn import learn

    policy = out_dir / "policy"
    print(f"\n[4/{steps}] learning the skill sequence from the demonstration's pixels -> {policy}")
    learned = learn(dataset, policy, overwrite=args.overwrite, bc_dataset=out_dir / "dataset_bc")
    print("\n".join(learned.lines()))

    from .evaluation import evaluate
    from .evaluation.selfeval import self_evaluate
    from .evaluation.suite import load_suite

    tuned = out_dir / "policy_selfeval"
    print(f"\n[5/{steps}] self-evaluating the scoop on the twin ({DEMO_SELFEVAL_TRIALS} trials, Q-learning "
          f"bootstrapped by RFT) -> {tuned}")
    from .parallel import RunnerConfig, default_workers

    # two trials at once, like `oneshot self-eval`: the table is the same with any number of workers
    selfeval = self_evaluate(policy, tuned, trials=DEMO_SELFEVAL_TRIALS, overwrite=args.overwrite,
                             progress=not args.quiet, runner=RunnerConfig(workers=default_workers()))
    print("\n".join(selfeval.lines()))

    suite = load_suite(DEMO_EVAL_SUITE).replace(episodes=args.eval_episodes)
    results = {}
    for name, folder in (("untuned", policy), ("self-evaluated", tuned)):
        evaluation = out_dir / ("eval" if name == "untuned" else "eval_selfeval")
        print(f"\n[6/{steps}] evaluating the {name} policy on {suite.episodes} randomized twin episodes "
              f"({suite.describe()}) -> {evaluation}")
        results[name] = evaluate(folder, evaluation, suite=suite, overwrite=args.overwrite, progress=not args.quiet,
                                 videos=min(DEMO_EVAL_VIDEOS, suite.episodes))
        print("\n".join(results[name].lines()))
    print("\nside by side (same episodes):")
    for name, res in results.items():
        agg = res.info["aggregated"]
        print(f"  {name:15s} success {agg['pc_success']:5.1f}%  median {agg['median_transferred_g']:.1f} g "
              f"transferred, {agg['median_spilled_g']:.1f} g spilled, joint effort {agg['median_effort_j']:.0f} J")
    s = selfeval.report["summary"]
    print(f"  scoop effort (F/T work, median of the first vs last {s['window']} trials): {s['first_ft_work_j']:.3f} "
          f"-> {s['last_ft_work_j']:.3f} J")

    coached = _demo_coaching(args, out_dir, tuned, results["self-evaluated"], suite, steps)

    from .evaluation.replay import replay

    replayed = out_dir / "replay"
    print(f"\n[9/{steps}] replaying the first eval episode on the twin from its dataset alone -> {replayed}")
    print("\n".join(replay(out_dir / "eval" / "rollouts", replayed, episodes="0", overwrite=args.overwrite,
                           progress=not args.quiet).lines()))
    print(f"\ndone: bag     {bag.resolve()}\n      dataset {dataset.resolve()} "
          f"(load it with LeRobotDataset('{converted.repo_id}', root='{dataset}'))\n      policy  {policy.resolve()}"
          f"\n      tuned   {tuned.resolve()} (Q-table in qtables/, trials in selfeval/rollouts, plots in selfeval/)"
          f"\n      coached {coached.resolve()} (bandit tables in qtables/coach_*, trials in coach/rollouts, plots "
          f"in coach/)"
          f"\n      eval    {(out_dir / 'eval').resolve()}, {(out_dir / 'eval_selfeval').resolve()} and "
          f"{(out_dir / 'eval_coached').resolve()}"
          f"\n      replay  {replayed.resolve()}; the demonstration as a behaviour-cloning dataset: "
          f"{(out_dir / 'dataset_bc').resolve()}")
    return 0


def _demo_coaching(args: argparse.Namespace, out_dir: Path, tuned: Path, tuned_eval, suite, steps: int) -> Path:
    """make demo's coaching: the paper's goal (100 g) through the scripted coach, in two inputs. First the scoop on
    z, in the direction a person watching the self-evaluated policy would give: down (dig deeper) unless the scoop
    already carries more than the band its bandit aims at (`bandit.carry_band`), since the metered pour delivers
    the goal of what the scoop carries; then the paper's own input, the unscoop on pitch down. Then the coached
    policy is evaluated at the goal."""
    import statistics

    from .evaluation import evaluate
    from .evaluation.coaching import CoachInput, coach
    from .learning.bandit import scoop_direction

    goal_kg = DEMO_COACH_GOAL_G / 1000.0
    delivered_g = float(tuned_eval.info["aggregated"]["median_transferred_g"])
    # what a person sees the scoop bring to the pour (the robot's F/T carried payload): the metered pour delivers
    # the goal of any payload above it, so the scoop is coached towards the band it is rewarded on, down (the
    # issue's "dig deeper") unless it already carries more than the band's top
    carried = [e["ft_estimate_g"]["carried_g"] for e in tuned_eval.info["per_episode"]
               if (e.get("ft_estimate_g") or {}).get("carried_g") is not None]
    carried_g = statistics.median(carried) if carried else float("nan")
    direction = scoop_direction(carried_g / 1000 if carried else None, goal_kg)
    scooped = out_dir / "policy_coached_scoop"
    coached = out_dir / "policy_coached"
    # the scoop's depth with the model-based bandit (benchmarks/coaching.py, demo seed 0: it met 100 g on 3 of 3
    # beds within 10 trials, epsilon-greedy on 2), the pour with the paper's epsilon-greedy
    inputs = ((scooped, CoachInput(goal_kg, "scoop", "z", direction), "model", DEMO_COACH_SCOOP_TRIALS, tuned),
              (coached, CoachInput(goal_kg, "unscoop", "pitch", "down"), "epsilon", DEMO_COACH_POUR_TRIALS, scooped))
    for out, request, method, trials, source in inputs:
        print(f"\n[7/{steps}] coaching {source.name} to deliver {DEMO_COACH_GOAL_G:g} g: {request.skill} on "
              f"{request.axis} {request.direction} (the self-evaluated policy delivered a median {delivered_g:.1f} g, "
              f"carrying {carried_g:.1f} g to the pour), "
              f"{method} bandit, {trials} trials -> {out}")
        result = coach(source, out, request, trials=trials, method=method, overwrite=args.overwrite,
                       progress=not args.quiet)
        print("\n".join(result.lines()))
    evaluation = out_dir / "eval_coached"
    print(f"\n[8/{steps}] evaluating the coached policy at {DEMO_COACH_GOAL_G:g} g on the same {suite.episodes} "
          f"episodes -> {evaluation}")
    res = evaluate(coached, evaluation, suite=suite, overwrite=args.overwrite, progress=not args.quiet,
                   videos=min(DEMO_EVAL_VIDEOS, suite.episodes))
    print("\n".join(res.lines()))
    from .learning.bandit import BanditSettings

    band_g = 1000 * BanditSettings().tolerance_kg
    grams = [e["transferred_g"] for e in res.info["per_episode"]]
    hits = sum(abs(g - DEMO_COACH_GOAL_G) <= band_g for g in grams)
    print(f"  coached at {DEMO_COACH_GOAL_G:g} g: delivered {', '.join(f'{g:.0f}' for g in grams)} g; {hits}/"
          f"{len(grams)} within +-{band_g:g} g of the goal")
    return coached


def cmd_push(args: argparse.Namespace) -> int:
    from . import hub

    if args.quiet:
        from huggingface_hub.utils import disable_progress_bars

        disable_progress_bars()
    result = hub.push(args.path, args.repo_id, revision=args.revision, tag=args.tag, private=args.private,
                      message=args.message, with_datasets=args.with_datasets, eval_run=args.eval)
    print("\n".join(result.lines()))
    return 0


def cmd_pull(args: argparse.Namespace) -> int:
    from . import hub

    if args.quiet:
        from huggingface_hub.utils import disable_progress_bars

        disable_progress_bars()
    result = hub.pull(args.repo, args.out, revision=args.revision, repo_type=args.repo_type, overwrite=args.overwrite)
    print("\n".join(result.lines()))
    return 0


def _fetch_repo_arg(args: argparse.Namespace, name: str, kind: str) -> None:
    """A hub repo id given where the verb reads a folder: downloaded now (hub cache), replaced by its local path."""
    value = getattr(args, name, None)
    if not value or Path(value).expanduser().exists() or "/" not in value:
        return  # a local path (or a mistake the verb reports): nothing to fetch, huggingface_hub not even imported
    from . import hub

    if hub.is_repo_ref(value):
        setattr(args, name, str(hub.resolve_repo(value, kind)))
        print(f"{name} {value}: fetched into the hub cache: {getattr(args, name)}")
        hub.go_offline()


class OneLineErrors(argparse.ArgumentParser):
    """argparse with its usage errors (an unknown flag, a value not among the choices, a number that is not one) as
    one line and exit 2, like every other error of the tool: `oneshot VERB: error: ... (see oneshot VERB --help)`.
    argparse itself prints the whole usage block first."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrors(
        prog="oneshot",
        description="One demonstration of a contact-rich task in, a LeRobot policy out. Stages read and write "
                    "artefacts (rosbags, LeRobot v3.0 datasets, policy folders); the MuJoCo twin of the scooping "
                    "cell stands in for the robot.",
    )
    from . import __version__

    parser.add_argument("--version", action="version", version=f"oneshot-lerobot {__version__}")
    sub = parser.add_subparsers(dest="verb", metavar="VERB")

    p = sub.add_parser("record", help="record a demonstration in the twin and write it as a rosbag",
                       description="Run the twin's human demonstrator (or the robot replaying its path) and write "
                                   "a real rosbag with Kinect-style RGB-D topics, ground-truth /tf and /demo/phase, "
                                   "and for robot episodes /wrist/ft and /joint_states.")
    p.add_argument("--out", required=True, help="output bag: a .bag file (ros1) or a bag folder (mcap, sqlite3)")
    p.add_argument("--format", choices=BAG_FORMATS, default=None, help="bag storage (default: ros1 for *.bag, else mcap)")
    p.add_argument("--operator", choices=("human", "robot"), default="human",
                   help="who moves the scoop: the human hand (demonstration) or the arm replaying it (default human)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_twin_options(p)
    p.set_defaults(func=cmd_record)

    p = sub.add_parser("inspect", help="what a bag holds: topics, rates, gaps, stamp skews, images; a recipe",
                       description="Print, per bag: storage format, duration, and per topic the type, count, mean "
                                   "rate, gaps, header-vs-log stamp skew (median, p95), image sizes and encodings. "
                                   "With --recipe-out, write a suggested recipe to edit and pass to `convert`.")
    p.add_argument("bags", nargs="+", metavar="BAG", help="ROS1 .bag, ROS2 bag folder (sqlite3/mcap), or bare .mcap/.db3")
    p.add_argument("--recipe-out", metavar="FILE", help="write a suggested recipe (YAML) here")
    p.add_argument("--fps", type=int, default=30, help="fps of the suggested recipe (default 30)")
    p.add_argument("--task", default=None, help="task string of the suggested recipe")
    p.add_argument("--msg-def", action="append", metavar="FILE", help=".msg/.idl file (or folder) for types the bag lacks; repeatable")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --recipe-out file")
    p.set_defaults(func=cmd_inspect)

    p = sub.add_parser("convert", help="rosbags -> a LeRobot v3.0 dataset, per a recipe",
                       description="Convert bags into one LeRobot v3.0 dataset (one episode per bag or per the "
                                   "recipe's split) through LeRobot's own writer: RGB as video, depth lossless "
                                   "(RGB-packed PNG, exact mm), zero-order-hold alignment onto the fps grid with "
                                   "staleness bounds, provenance in meta/conversion.json.")
    p.add_argument("bags", nargs="+", metavar="BAG",
                   help="ROS1 .bag, ROS2 bag folder (sqlite3/mcap), bare .mcap/.db3, or a folder of bags (the bags "
                        "directly inside it, by name)")
    p.add_argument("--recipe", required=True, help="recipe YAML (see datasets/recipes/; `oneshot inspect --recipe-out` suggests one)")
    p.add_argument("--out", default=None, help="dataset root folder to create (required except with --dry-run)")
    p.add_argument("--repo-id", default=None, help="dataset repo id (default local/<out folder name>)")
    _add_runner_options(p, what="bags", default_workers="1")
    p.add_argument("--vcodec", default="libsvtav1", choices=("libsvtav1", "h264", "hevc"), help="RGB video codec (default libsvtav1)")
    p.add_argument("--msg-def", action="append", metavar="FILE", help=".msg/.idl file (or folder) for types the bag lacks; repeatable")
    g = p.add_argument_group("many bags")
    g.add_argument("--skip-failed", action="store_true",
                   help="convert the bags that convert, list each one that did not with its reason, exit 2 if any "
                        "failed (default: the first bad bag stops the run and nothing is written)")
    g.add_argument("--resume", action="store_true",
                   help="--out exists from a run that was cut off (or has fewer bags): keep its episodes, convert "
                        "only the bags it does not hold (known by sha256) and append them")
    g.add_argument("--dry-run", action="store_true",
                   help="check the recipe against every bag and print what the conversion would make of each "
                        "(frames; fresh/held/stale/missing frames and dropped samples per stream); write nothing")
    g.add_argument("--json", action="store_true",
                   help="print a machine-readable summary on stdout (per bag: status, reason, episodes, frames, "
                        "sha256; totals; the output); progress and notes go to stderr")
    p.add_argument("--overwrite", action="store_true", help="replace an existing dataset at --out")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("learn", help="one demonstration -> the skill sequence (PIKs, segments, decision tree)",
                       description="Infer the paper's skill sequence from one demonstration episode of a dataset: "
                                   "RGB-D perception of the tool and objects, contact features, physical interaction "
                                   "keypoints, segments, decision-tree skill classes. Writes a policy folder with the "
                                   "sequence (JSON), tracked poses, the classifier and a timeline plot.")
    p.add_argument("--dataset", required=True, help="a LeRobot dataset folder (from `oneshot convert`)")
    p.add_argument("--episode", type=int, default=0, help="which episode is the demonstration (default 0)")
    p.add_argument("--out", required=True, help="policy folder to create, e.g. policies/local/scoop")
    p.add_argument("--objects", default=None, help="object database YAML (default datasets/objects/twin_cell.yaml)")
    p.add_argument("--poses", choices=("perception", "ground_truth"), default="perception",
                   help="where poses come from: RGB-D perception (default) or the twin's ground truth (to compare)")
    p.add_argument("--bc-dataset", default=None, metavar="DIR",
                   help="also write the demonstration as a behaviour-cloning LeRobot dataset at DIR: observation.state "
                        "(the tracked tool pose), action (the next pose as the twin's 13-D action), skill.index, "
                        "segment.index and pik per frame, the RGB video (default: not written)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing policy folder (and --bc-dataset)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_learn)

    p = sub.add_parser("eval", help="evaluate a policy on randomized twin episodes: eval_info.json, videos, plots",
                       description="Run N episodes of a policy on the twin with the containers moved around where "
                                   "they stood in the demonstration and the ball count drawn per episode (per the "
                                   "suite), in parallel worker processes. Writes eval_info.json (lerobot-eval's keys, "
                                   "pc_success included, plus grams scooped/transferred/spilled, the F/T estimate, "
                                   "effort, duration, skill outcomes), a LeRobot rollout dataset of every episode, "
                                   "mp4 videos of the first episodes and metrics.png. Success: at least 40 g in the "
                                   "target container and at most 10 g spilled (ground truth).")
    p.add_argument("--policy", required=True, help="policy folder (from `oneshot learn`, e.g. out/demo/policy)")
    p.add_argument("--out", required=True, help="folder to create for the results, e.g. eval/runs/scoop")
    p.add_argument("--suite", default="default",
                   help="evaluation suite: a YAML file, or the name of a shipped one (default 'default'; 'smoke' is "
                        "tiny; they live in eval/ of a checkout)")
    p.add_argument("--episodes", type=int, default=None, help="number of episodes (default: the suite's)")
    p.add_argument("--seed", type=int, default=None, help="seed of episode 0; episode i uses seed + i (default: the suite's)")
    p.add_argument("--mode", choices=POLICY_MODES, default=None,
                   help="skills: the learned skill sequence; replay: the demonstrated trajectory replayed open loop "
                        "(the baseline) (default: the policy's config)")
    _add_runner_options(p, what="episodes", default_workers="min(2, CPUs)")
    p.add_argument("--videos", type=int, default=2, help="film the first K episodes as mp4 (default 2)")
    p.add_argument("--repo-id", default=None, help="repo id of the rollout dataset (default local/<out name>-rollouts)")
    p.add_argument("--no-rollouts", action="store_true",
                   help="skip the rollout dataset (metrics, videos and plot only; faster)")
    p.add_argument("--goal-g", type=float, default=None,
                   help="a coached policy (`oneshot coach`) at this goal in grams: its coached parameters interpolated "
                        "between the coached goals (the policy used is written beside --out)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("replay", help="re-run a dataset's episodes on the twin from the dataset alone; divergence report",
                       description="Re-execute episodes of a dataset this project wrote on the twin, from the dataset "
                                   "alone. A rollout episode (eval, self-eval, coaching): the twin is rebuilt from the "
                                   "dataset's metadata (seed, ball count, twin config) and the recorded actions are "
                                   "sent open loop; the report compares, frame by frame, the TCP pose, joints and "
                                   "wrench recorded vs replayed, the masses, and the first frame where they part "
                                   "(exactly zero on the machine that wrote it). A demonstration dataset: the arm "
                                   "replays the tool trajectory the camera tracked, and the report says where and by "
                                   "how much it could not follow the person. Writes replay_report.json and "
                                   "replay.png (and with --video recorded | replayed mp4s).")
    p.add_argument("--dataset", required=True, help="dataset root (e.g. out/demo/eval/rollouts or out/demo/dataset)")
    p.add_argument("--out", required=True, help="folder to create for the report")
    g = p.add_argument_group("which episodes (default: episode 0)")
    g.add_argument("--episode", type=int, default=None, metavar="K", help="one episode")
    g.add_argument("--episodes", default=None, metavar="K1,K2", help="several episodes, comma-separated")
    g.add_argument("--all", action="store_true", help="every episode of the dataset")
    p.add_argument("--video", action="store_true", help="write recorded | replayed side by side as mp4")
    _add_runner_options(p, what="episodes", default_workers="1")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_replay)

    from .evaluation.selfeval import DEFAULT_TRIALS
    from .learning.qlearning import BOOTSTRAPS

    p = sub.add_parser("self-eval", help="tune the scoop's orientation and depth by Q-learning on twin trials "
                                         "(RFT-bootstrapped)",
                       description="Self-evaluation (paper section IV-A): trials of approach -> scoop -> retract on the "
                                   "twin, containers and ball counts drawn per trial as in eval; at the entry the "
                                   "robot picks the drag's depth (-6 to +2 mm) and at K waypoints of the drag a pitch "
                                   "change around the RFT least-resistance path (or the demonstration's); it is "
                                   "rewarded by reaching s* (what it saw the person carry, weighed with the wrist F/T "
                                   "after the lift) and penalised by the effort its F/T and joints measured. Writes "
                                   "--out: a policy folder whose scoop runs the greedy profile and depth, "
                                   "qtables/scoop_<class>{,_depth}.{npz,json}, selfeval/rollouts (a LeRobot "
                                   "dataset, one episode per trial), plots and self_eval_report.json. With --offline "
                                   "--rollouts DIR it rebuilds the table from stored trials alone.")
    p.add_argument("--policy", default=None, help="policy folder to self-evaluate (from `oneshot learn`)")
    p.add_argument("--out", required=True, help="new policy folder for the tuned policy")
    p.add_argument("--trials", type=int, default=DEFAULT_TRIALS, help=f"trials on the twin (default {DEFAULT_TRIALS})")
    p.add_argument("--bootstrap", choices=BOOTSTRAPS, default="rft",
                   help="rft: search around the RFT least-resistance path (default); none: around the demonstration")
    p.add_argument("--seed", type=int, default=0, help="seeds exploration and the trials' episodes (default 0)")
    p.add_argument("--suite", default="default", help="suite the trials draw containers and balls from (default)")
    _add_runner_options(p, what="trials", default_workers="min(2, CPUs)")
    p.add_argument("--offline", action="store_true", help="rebuild from --rollouts without the simulator")
    p.add_argument("--rollouts", default=None, help="with --offline: a selfeval/rollouts dataset folder")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_self_eval)

    from .evaluation.coaching import DEFAULT_COACH_TRIALS
    from .learning.bandit import AXIS_DIRECTIONS, METHODS, POURS

    p = sub.add_parser("coach", help="coach a skill to a goal quantity: a person's input, a bandit on twin trials",
                       description="Coaching (paper section IV-B): the person gives a goal (grams to transfer) and a "
                                   "coaching input (a skill, one of x y z roll pitch yaw, and a direction); the robot "
                                   "tries offsets of that skill along it (discrete arms from the demonstrated pose) "
                                   "with a bandit rewarded by what its wrist F/T weighed it deliver, until the goal is "
                                   "met. Trials branch from one saved twin state before the coached skill (or run as "
                                   "full episodes with --full-trials). Writes --out: the coached policy folder, "
                                   "qtables/coach_<skill>_<axis>.{npz,json}, coach/rollouts (a LeRobot dataset, one "
                                   "episode per trial), coach/rewards.png (expected reward per arm), "
                                   "coach/delivered.png, coach_report.json and coach_answers.json (coach the result "
                                   "at more goals; `oneshot eval --goal-g` interpolates between them). The pour is "
                                   "metered (--pour metered, the default): held near level, the scoop is flicked and "
                                   "weighed still after each flick until the F/T says the goal has left, so it "
                                   "delivers any goal up to what the scoop carries; coach a goal above that on the "
                                   "scoop's depth (--skill scoop --axis z --direction down). With --pour open the "
                                   "pour delivers all the scoop carries or nothing at the coached tilt.")
    p.add_argument("--policy", default=None, help="policy folder to coach (e.g. the self-evaluated one)")
    p.add_argument("--out", default=None, help="new policy folder for the coached policy")
    p.add_argument("--goal-g", type=float, default=None, help="grams to transfer (e.g. 25)")
    p.add_argument("--skill", default="unscoop", help="the skill to coach (default unscoop)")
    p.add_argument("--axis", choices=tuple(AXIS_DIRECTIONS), default="pitch", help="degree of motion (default pitch)")
    p.add_argument("--direction", default="down",
                   help="direction along the axis: " + "; ".join(f"{a}: {'/'.join(w)}" for a, w in
                                                                  AXIS_DIRECTIONS.items()) + "; or + / - (default down)")
    p.add_argument("--trials", type=int, default=DEFAULT_COACH_TRIALS,
                   help=f"trials on the twin (default {DEFAULT_COACH_TRIALS})")
    p.add_argument("--method", choices=METHODS, default="epsilon",
                   help="epsilon: the paper's epsilon-greedy bandit; model: a monotone fit of grams vs arm")
    p.add_argument("--seed", type=int, default=0, help="seeds exploration and the trials' episodes (default 0)")
    p.add_argument("--full-trials", action="store_true",
                   help="every trial a full episode on its own bed (default: branch from one saved state)")
    p.add_argument("--pour", choices=POURS, default="metered",
                   help="metered: the pour flicks out the goal, weighing with the F/T after each flick (default); "
                        "open: it pours whatever leaves at the coached tilt (the paper's open-loop unscoop)")
    p.add_argument("--interactive", action="store_true",
                   help="the paper's dialogue in the terminal: the robot asks for the goal, axis and direction")
    p.add_argument("--coach", default=None, metavar="FILE",
                   help="a scripted coach: a YAML file with goal_g and optionally " + ", ".join(COACH_SCRIPT_KEYS[1:]))
    p.add_argument("--suite", default="default", help="suite the trials draw containers and balls from (default)")
    _add_runner_options(p, what="trials", default_workers="1: trials run one after another, each on the last")
    p.add_argument("--offline", action="store_true", help="rebuild the bandit from --rollouts without the simulator")
    p.add_argument("--rollouts", default=None, help="with --offline: a coach/rollouts dataset folder")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_coach)

    from .rft.calibration import DEFAULT_DEPTHS, DEFAULT_PITCHES

    p = sub.add_parser("rft-calibrate", help="fit the RFT model to drags through the twin's bed (F/T, least squares)",
                       description="Calibration of resistive force theory by the robot itself: a touch probe finds "
                                   "the bed's surface, then drags at several attack angles and depths are read with "
                                   "the wrist F/T and both laws (Li, Zhang & Goldman 2013; Zhang & Goldman 2014) are "
                                   "fitted by least squares. Writes POLICY/rft_calibration.json (the fit, its drags "
                                   "and its quality); `oneshot self-eval` then bootstraps from it instead of the "
                                   "shipped default. About 10 drags, a few minutes.")
    p.add_argument("--policy", required=True, help="policy folder the calibration is stored in")
    p.add_argument("--balls", type=int, default=200, help="balls in the calibration bed (default 200)")
    p.add_argument("--seed", type=int, default=0, help="seeds the beds (default 0)")
    p.add_argument("--pitches", type=float, nargs="+", default=list(DEFAULT_PITCHES), metavar="RAD",
                   help=f"attack angles of the drags, rad nose down (default {' '.join(map(str, DEFAULT_PITCHES))})")
    p.add_argument("--depths", type=float, nargs="+", default=list(DEFAULT_DEPTHS), metavar="M",
                   help=f"depths of the tool's lowest corner below the surface, m (default "
                        f"{' '.join(map(str, DEFAULT_DEPTHS))})")
    p.add_argument("--overwrite", action="store_true", help="replace an existing rft_calibration.json")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_rft_calibrate)

    p = sub.add_parser("demo", help="the main job on the twin, end to end, with a report",
                       description="Record a demonstration in the twin as a rosbag, inspect it, convert it into a "
                                   "LeRobot dataset with the shipped Kinect recipe, learn the skill sequence from its "
                                   "pixels, self-evaluate the scoop (Q-learning, RFT bootstrap), evaluate the learned "
                                   "and the self-evaluated policy side by side on randomized twin episodes, coach the "
                                   "self-evaluated policy to the paper's 100 g and evaluate it there, replay the first "
                                   "eval episode from its dataset, and report what each holds (about 19 minutes on 2 "
                                   "cores).")
    p.add_argument("--out", default="out/demo", help="folder for everything the run makes (default out/demo)")
    p.add_argument("--format", choices=BAG_FORMATS, default="ros1", help="bag storage (default ros1)")
    p.add_argument("--eval-episodes", type=int, default=DEMO_EVAL_EPISODES,
                   help=f"episodes of the final evaluation (default {DEMO_EVAL_EPISODES}; suite eval/default.yaml)")
    p.add_argument("--overwrite", action="store_true", help="replace outputs of an earlier run")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    _add_twin_options(p)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("push", help="share a dataset or a policy folder on a Hugging Face hub, with its card",
                       description="Push a LeRobot v3.0 dataset (through LeRobot's push_to_hub: the files, a dataset "
                                   "card with the provenance of meta/conversion.json or the rollout metadata, and "
                                   "LeRobot's v3.0 tag) or a one-shot policy folder (every file and a model card in "
                                   "one commit: the skill sequence, the latest evaluation, the self-evaluation and "
                                   "coaching runs with their Q-tables' hashes, and the lineage: parent policy, "
                                   "demonstration and trial datasets by repo id and commit where known). The token "
                                   "is huggingface_hub's (HF_TOKEN, or `hf auth login`); HF_ENDPOINT picks the hub.")
    p.add_argument("path", metavar="PATH", help="a dataset root (holds meta/info.json) or a policy folder (config.json)")
    p.add_argument("--repo-id", required=True, metavar="NS/NAME", help="the repo to push to (created if missing)")
    p.add_argument("--revision", default=None, metavar="BRANCH",
                   help="push to this branch (made from main if new; default main)")
    p.add_argument("--tag", default=None, help="tag the pushed commit (a tag that exists is refused, not moved)")
    p.add_argument("--private", action="store_true", help="create the repo private (an existing one keeps its setting)")
    p.add_argument("--message", default=None, metavar="M", help="the commit message")
    p.add_argument("--with-datasets", action="store_true",
                   help="a policy: first push the datasets it came from as their own dataset repos, linked from its "
                        "card (selfeval/rollouts -> NS/NAME-selfeval-rollouts, coach/rollouts -> "
                        "NS/NAME-coach-rollouts, the demonstration dataset -> NS/NAME-demo)")
    p.add_argument("--eval", default=None, metavar="RUN",
                   help="a policy: the `oneshot eval` run whose figures go on the card (default: the newest run "
                        "beside the policy folder that evaluated it)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_push)

    p = sub.add_parser("pull", help="download a dataset or policy repo from a Hugging Face hub into a new folder",
                       description="Download a repo (a version: a branch, a tag or a commit) into a new folder, "
                                   "whole or not at all (it is downloaded beside DIR and renamed). Offline "
                                   "(HF_HUB_OFFLINE=1) it is copied from the hub cache if the cache holds it.")
    p.add_argument("repo", metavar="NS/NAME", help="the repo id (NS/NAME, or NS/NAME@REVISION)")
    p.add_argument("--out", required=True, metavar="DIR", help="the folder to create")
    p.add_argument("--revision", default=None, help="a branch, a tag or a commit sha (default main)")
    p.add_argument("--repo-type", choices=("auto", "model", "dataset"), default="auto",
                   help="auto: whichever of the two exists (default)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing DIR")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_pull)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "verb", None):
        parser.print_help()
        return EXIT_USAGE
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")  # the process's choice of renderer, made here and nowhere in the library
    os.environ.setdefault("SVT_LOG", "1")  # the AV1 encoder's banner on every video
    try:
        if args.verb in REPO_ARGS:  # before the verb goes offline: huggingface_hub reads the switch at import
            _fetch_repo_arg(args, *REPO_ARGS[args.verb])
        if args.verb in OFFLINE_VERBS:
            os.environ.setdefault("HF_HUB_OFFLINE", "1")
        return args.func(args)
    except KeyboardInterrupt:
        import signal

        signal.signal(signal.SIGINT, signal.SIG_IGN)  # exiting now: a second Ctrl-C must not turn 130 into a kill
        print("oneshot: interrupted; nothing half-written was left at the output", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (OneShotError, FileExistsError) as exc:  # a user can fix it: one line; anything else is a bug
        message = " ".join(str(exc).split()) or type(exc).__name__
        print(f"oneshot {args.verb}: error: {message}", file=sys.stderr)
        return EXIT_USAGE


def run() -> None:
    """The process's entry point (the `oneshot` script, `python -m oneshot_lerobot.cli`): `main`'s status as its exit
    status. After a Ctrl-C (everything already cleaned up by then) it leaves at once with 130 through `os._exit`,
    because CPython's own exit would not: once a KeyboardInterrupt has passed through a nested `PyRun_String` (pybind11's
    `py::exec`, which MuJoCo's callbacks module uses) CPython marks it unhandled even though `main` caught it, and at
    exit kills itself with SIGINT instead of returning 130 (seen in CI as returncode -2)."""
    code = main()
    if code == EXIT_INTERRUPTED:
        import os

        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    run()
