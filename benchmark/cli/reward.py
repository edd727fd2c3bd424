"""``rsbench reward check`` and ``rsbench reward show``."""

from __future__ import annotations

import argparse
import difflib
from pathlib import Path

from benchmark.floor.errors import RsbenchError
from benchmark.floor.reward_code.program import check_file
from benchmark.harness.run_folder import read_attempts
from envs import get_task


def cmd_check(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if not path.is_file():
        raise RsbenchError(f"no such file: {path}")
    ok, category, message = check_file(path, get_task(args.task))
    if ok:
        print(f"{path}: {message}")
        return 0
    print(f"{path}: refused [{category}]\n{message}")
    return 1


def cmd_show(args: argparse.Namespace) -> int:
    attempts = read_attempts(Path(args.run_dir))
    previous: tuple[int, str] | None = None
    for a in attempts:
        outcome = "accepted" if a["accepted"] else f"refused [{a['category']}]"
        print(f"v{a['version']} attempt {a['index']}: "
              f"{outcome} ({a['file']})")
        if not a["accepted"]:
            print("    " + a["message"].splitlines()[0])
            continue
        code = a["code"] or ""
        if previous is None:
            print("    " + code.rstrip().replace("\n", "\n    "))
        else:
            diff = difflib.unified_diff(previous[1].splitlines(), code.splitlines(),
                                        f"v{previous[0]}", f"v{a['version']}", lineterm="")
            print("    " + "\n    ".join(diff))
        previous = (a["version"], code)
    return 0

