"""Command-line plumbing shared by ``scripts/``: one clear line and a non-zero exit for every bad argument."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys


class ArgumentParser(argparse.ArgumentParser):
    """An ``argparse.ArgumentParser`` whose errors are one line on stderr (no usage dump) and exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"{self.prog}: {message} (see --help)", file=sys.stderr)
        raise SystemExit(2)


def positive_int(text: str) -> int:
    """An ``int`` of at least 1, for counts such as ``--num-envs``."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def positive_float(text: str) -> float:
    """A ``float`` above 0, for durations such as ``--episode-length-s``."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"must be above 0, got {value}")
    return value


def warp_device(text: str) -> str:
    """A Warp device name that exists on this machine (``cpu``, ``cuda:0``, …)."""
    import warp as wp

    quiet_warp()
    names = [d.alias for d in wp.get_devices()]
    if text == "cuda" and any(n.startswith("cuda") for n in names):
        return "cuda:0"
    if text not in names:
        raise argparse.ArgumentTypeError(f"device {text!r} is not available here; choose one of {', '.join(names)}")
    return text


def quiet_warp() -> None:
    """Keep Warp's start-up banner out of a script's output (call before Warp initialises)."""
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING


def fail(prog: str, message: str, code: int = 1) -> None:
    """Print ``prog: message`` on stderr and exit with ``code``."""
    print(f"{prog}: {message}", file=sys.stderr)
    raise SystemExit(code)


def provenance(device) -> dict:
    """What a result file records of its making: the command line, the git commit, the date and the device (a Warp
    device or its name)."""
    import time

    import warp as wp

    device = wp.get_device(device)
    return {
        "command": "python " + " ".join([os.path.relpath(sys.argv[0]), *sys.argv[1:]]),
        "git_commit": git_commit(),
        "date": time.strftime("%Y-%m-%d"),
        "device": str(device),
        "device_name": device.name,
    }


def write_text(path: str, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file renamed into place, so that a kill mid-write leaves the
    previous file, never a truncated one."""
    partial = f"{path}.partial"
    with open(partial, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(partial, path)


def write_json(path: str, data: dict) -> None:
    """``data`` as indented JSON, written as ``write_text`` does."""
    import json

    write_text(path, json.dumps(data, indent=2))


def git_commit() -> str:
    """The commit of the code that runs: the value of ``ARM_WARP_COMMIT`` if set — a copy of the tree on another
    machine may carry a stale git repository, whose HEAD is not the code it holds — else the commit of the checkout
    this package runs from, with ``+dirty`` if tracked files have uncommitted changes (untracked files, such as the
    results a run is writing, do not count), else ``unknown``."""
    if os.environ.get("ARM_WARP_COMMIT"):
        return os.environ["ARM_WARP_COMMIT"]
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True)
        tracked = ["git", "status", "--porcelain", "--untracked-files=no"]
        status = subprocess.run(tracked, cwd=root, capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head.stdout.strip() + ("+dirty" if status.stdout.strip() else "")
