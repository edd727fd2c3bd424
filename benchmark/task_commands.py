"""``rsbench demo`` and ``rsbench render``: a task's scripted demonstration and its scene."""

from __future__ import annotations

import argparse

from benchmark.errors import RsbenchError


def cmd_demo(args: argparse.Namespace) -> int:
    """Prints the scripted demo's success rate on the eval seeds; optionally records it."""
    from envs.demos import demo_success, record_demonstrations

    if args.episodes < 1:
        raise RsbenchError(f"--episodes must be at least 1 (got {args.episodes})")
    rate, steps_per_s = demo_success(args.task, args.episodes)
    print(f"{args.task}: scripted demo success {rate:.3f} over {args.episodes} eval episodes "
          f"({steps_per_s:.0f} env steps/s, policy included)")
    if args.record:
        demos = record_demonstrations(args.task, args.record_episodes or args.episodes,
                                      args.record)
        print(f"recorded {len(demos.episodes)} demonstrations (success "
              f"{demos.success_rate:.3f}) to {args.record}")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    """Writes a PNG of a task's initial scene."""
    from envs.demos import render_initial

    if args.size < 16:
        raise RsbenchError(f"--size must be at least 16 pixels (got {args.size})")
    out, frame_s = render_initial(args.task, args.seed, args.out, args.size, args.repeat)
    timing = f"; median render {frame_s * 1e3:.1f} ms over {args.repeat - 1} renders" \
        if args.repeat > 1 else ""
    print(f"wrote {out} ({args.size}x{args.size}, {args.task}, seed {args.seed}){timing}")
    return 0


def add_parsers(sub) -> None:
    """Registers ``demo`` and ``render`` under the main parser's subcommands."""
    p = sub.add_parser("demo", help="run a task's scripted demonstration and print its "
                                    "success rate")
    p.add_argument("--task", required=True, help="task name (see `rsbench list`)")
    p.add_argument("--episodes", type=int, default=50,
                   help="evaluation episodes, played on the task's fixed eval seeds "
                        "(default: 50)")
    p.add_argument("--record", default=None, metavar="FILE.npz",
                   help="also record demonstrations to this .npz file (on demonstration "
                        "seeds, away from the eval seeds)")
    p.add_argument("--record-episodes", type=int, default=None, metavar="N",
                   help="number of demonstrations to record (default: --episodes)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("render", help="write a PNG of a task's initial scene")
    p.add_argument("--task", required=True, help="task name (see `rsbench list`)")
    p.add_argument("--seed", type=int, default=0, help="env seed of the reset (default: 0)")
    p.add_argument("--out", required=True, metavar="FILE.png", help="output PNG file")
    p.add_argument("--size", type=int, default=256,
                   help="frame width and height in pixels (default: 256)")
    p.add_argument("--repeat", type=int, default=1,
                   help="render the frame this many times and print the median render time "
                        "(the first render, which sets up the GL context, is not timed)")
    p.set_defaults(func=cmd_render)
