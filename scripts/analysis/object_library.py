"""Write ``docs/objects.md``, the object library at rest and which of its draws no top-down grasp can hold, from the
committed ``assets/usd/objects.usda`` (``--check``: say whether the page is current).

    python scripts/analysis/object_library.py [--out docs/objects.md] [--check]

Per object: the rest it spawns in (its centre of mass's height and tipping angle, recorded in the stage), its width
across the gripper's fingers at the narrowest and the widest horizontal closing direction, and the share of closing
directions at which it fits — what a grasp that does not turn the wrist to the object gets at a uniform random yaw.
An object no top-down grasp holds is one whose narrowest width exceeds what the task's "held" test can count as held
(``arm_warp.sim.target_geometry.holdable``); since the object of an episode is drawn uniformly from the library, its
share of the draws is its share of the objects.
"""

from __future__ import annotations

import math
import os
import sys

from arm_warp.cli import ArgumentParser, fail, write_text

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
STAGE = ("objects.usda", "/objects")
TIGHT = 0.006
"""Stroke left around the narrowest width below which an object is listed as a tight fit [m]."""


def page() -> str:
    """The Markdown of ``docs/objects.md``."""
    import numpy as np

    from arm_warp.sim import target_geometry as tg
    from arm_warp.sim.robot_spec import ROBOTIQ_STROKE

    names = tg.variant_names(*STAGE)
    points = tg.variant_points(*STAGE, names)
    rests = tg.rest_records(*STAGE, names)
    width, _ = tg.closing_widths(points)
    holdable = tg.holdable(points)
    lines = [
        "# The object library at rest",
        "",
        "Written by `python scripts/analysis/object_library.py` from `assets/usd/objects.usda`. Every object spawns "
        "at rest on the face it is authored on, turned by the drawn yaw: a cube on a face, a cylinder on its end or, "
        "when its diameter exceeds the stroke, on its side (free to roll, at rest where it is put), a polyhedron on "
        "the face with the largest tipping angle (`arm_warp/authoring/props_usd.py`, `rest_pose`). The tipping angle "
        "is the tilt that carries the centre of mass over the nearest edge of what the object stands on. Widths are "
        f"across the fingers, over horizontal closing directions every {math.degrees(tg.CLOSING_ANGLES[1]):g}°; "
        f'"fits" is the share of those directions at which the width is within {tg.HOLD_WIDTH * 1000:.0f} mm, the '
        f'widest object the task\'s "held" test counts as held (the {ROBOTIQ_STROKE * 1000:.0f} mm stroke less '
        "each finger's margin from open): what a grasp that keeps the wrist at one yaw gets at a uniform random yaw. "
        "The scripted controller (`arm_warp/sim/scripted.py`) closes across the narrowest width.",
        "",
        "| object | centre of mass at rest [mm] | tipping angle [°] | narrowest width [mm] | widest width [mm] "
        "| fits at a random yaw | a top-down grasp holds it |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, rest, w, ok in zip(names, rests, width, holdable, strict=True):
        fits = float(np.mean(w <= tg.HOLD_WIDTH))
        lines.append(
            f"| {name} | {rest['comHeight'] * 1000:.1f} | {math.degrees(rest['tippingAngle']):.0f} "
            f"| {w.min() * 1000:.1f} | {w.max() * 1000:.1f} | {fits:.2f} | {'yes' if ok else '**no**'} |"
        )
    held_not = [n for n, ok in zip(names, holdable, strict=True) if not ok]
    tight = [
        f"{n} ({w.min() * 1000:.1f} mm)"
        for n, w, ok in zip(names, width, holdable, strict=True)
        if ok and w.min() > ROBOTIQ_STROKE - TIGHT
    ]
    share = len(held_not) / len(names)
    lines += [
        "",
        f"**Draws no top-down grasp can hold:** {', '.join(held_not) if held_not else 'none'} — "
        f"{len(held_not)} of the {len(names)} objects, {share:.0%} of the draws (the object is drawn uniformly).",
    ]
    if tight:
        lines.append(
            f"Tight fits, less than {TIGHT * 1000:.0f} mm of the stroke left around the narrowest width: "
            f"{', '.join(tight)}; the open pads clear them by under {TIGHT * 500:.0f} mm a side on the way down."
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="object_library.py", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=os.path.join(ROOT, "docs", "objects.md"))
    parser.add_argument("--check", action="store_true", help="exit 1 if the page is not what the stage gives")
    args = parser.parse_args(argv)
    text = page()
    if args.check:
        current = open(args.out, encoding="utf-8").read() if os.path.isfile(args.out) else ""
        if current != text:
            fail(parser.prog, f"{args.out} is not what the stage gives; run {parser.prog}")
        return 0
    write_text(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
