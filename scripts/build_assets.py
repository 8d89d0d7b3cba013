"""Write the USD assets under ``assets/usd`` from the URDFs and meshes that ``airo-models`` ships.

Users never need to run this: its output is committed. Run it after changing ``arm_warp/authoring/robot_usd.py``:

    python scripts/build_assets.py [--out assets/usd]

Why the stages are written with ``usd-core`` directly instead of NVIDIA's converter is in that module's docstring.
"""

import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=os.path.join(ROOT, "assets", "usd"), help="output folder")
    args = parser.parse_args(argv)
    try:
        from arm_warp.authoring.props_usd import write_props_usd
        from arm_warp.authoring.robot_usd import write_robot_usd
    except ImportError as exc:
        print(f"build_assets: {exc}; install the project first (pip install -e .)", file=sys.stderr)
        return 2
    start = time.perf_counter()
    try:
        paths = [write_robot_usd(args.out), *write_props_usd(args.out)]
    except (FileNotFoundError, OSError) as exc:
        print(f"build_assets: {exc}", file=sys.stderr)
        return 1
    names = ", ".join(os.path.basename(p) for p in paths)
    print(f"wrote {names} into {os.path.relpath(args.out)} in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
