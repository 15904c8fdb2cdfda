"""`python -m ugv_gym`: watch a controller drive the paper field, or record it as a video.

    python -m ugv_gym [--controller SPEC] [--config PRESET|YAML] [--set KEY=VALUE ...] [--seed N]
                      [--episodes N] [--record PATH.mp4|.gif]

Without `--record` a pygame window shows each episode at the env's frame rate (`render_mode="human"`); with
it, the frames are drawn off-screen and written to PATH (the `video` extra: moviepy). The controller is any
spec of the registry (`ugv_avoid.controllers`), so the demo lives here with the glue rather than in the
torch-free ugv_gym, whose `__main__` only calls it.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

from ugv_avoid.cli import OneLineParser, UsageError, add_config_arguments, load_env_settings, run_cli
from ugv_avoid.controllers import NAMES, make_controller
from ugv_avoid.evaluation import observation_of, run_episode
from ugv_common.optional import require

PROG = "python -m ugv_gym"
VIDEO_SUFFIXES = (".mp4", ".gif")


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog=PROG, description="Watch a controller drive UGVAvoid-v0 (the paper field by default) "
                                                  "in a window, or write the episodes to a video with --record.")
    parser.add_argument("--controller", default="fnn", metavar="SPEC",
                        help=f"the controller: {', '.join(NAMES)}, fnn:PATH or ppo:PATH (default: fnn, the shipped FNN)")
    add_config_arguments(parser, "the env config", "default", "scenario=random or --set faults=mild")
    parser.add_argument("--seed", type=int, default=0, metavar="N", help="reset seed of the first episode (default: 0)")
    parser.add_argument("--episodes", type=int, default=1, metavar="N", help="episodes to show, seeds N, N+1, ... (default: 1)")
    parser.add_argument("--record", metavar="PATH", default=None,
                        help="write the episodes to this video (.mp4 or .gif) instead of opening a window; needs the "
                             "video extra (pip install 'ugv-avoid[video]')")
    return parser


def write_video(path: Path, frames: list, fps: int) -> None:
    """The frames as a video at `path` (.mp4 or .gif), written beside it first so a failure leaves no half file."""
    require("moviepy", "video", "--record")
    from moviepy.video.io.ImageSequenceClip import ImageSequenceClip

    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.stem}.partial{path.suffix}")
    try:
        clip = ImageSequenceClip(frames, fps=fps)
        if path.suffix == ".gif":
            clip.write_gif(str(partial), fps=fps, logger=None)
        else:
            clip.write_videofile(str(partial), fps=fps, audio=False, logger=None)
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)


def _run(argv: list[str] | None) -> int:
    import gymnasium as gym

    import ugv_gym  # noqa: F401  (registers UGVAvoid-v0)

    args = build_parser().parse_args(argv)
    if args.episodes < 1:
        raise UsageError(f"--episodes: must be >= 1, got {args.episodes}")
    record = Path(args.record) if args.record else None
    if record is not None:
        if record.suffix.lower() not in VIDEO_SUFFIXES:
            raise UsageError(f"--record {record}: the video must end in {' or '.join(VIDEO_SUFFIXES)}")
        require("moviepy", "video", "--record")  # before any episode runs
    config = load_env_settings(args.config, args.overrides)
    render_mode = "rgb_array" if record else "human"
    env = gym.make("UGVAvoid-v0", config=config, render_mode=render_mode)
    frames: list = []
    try:
        controller = make_controller(args.controller, env)
        observation = observation_of(controller)
        if observation != config.observation:  # a model drives on the observation it was trained on
            env.close()
            env = gym.make("UGVAvoid-v0", config=replace(config, observation=observation), render_mode=render_mode)
            controller = make_controller(args.controller, env)
        for seed in range(args.seed, args.seed + args.episodes):
            keep = (lambda: frames.append(env.render())) if record else None
            result = run_episode(env, controller, seed=seed, name=args.controller, after_step=keep)
            print(f"{PROG}: {args.controller} on {result.scenario}, seed {seed}: {result.outcome} after {result.steps} "
                  f"steps, {result.path_length_m:.2f} m, closest {result.min_clearance_m:.3f} m")
        fps = env.metadata["render_fps"]
    finally:
        env.close()
    if record is not None:
        write_video(record, frames, fps)
        print(f"{PROG}: wrote {record} ({len(frames)} frames at {fps} fps)")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of `python -m ugv_gym`; returns the exit status (2 for bad arguments, one line)."""
    return run_cli(PROG, lambda: _run(argv))
