"""Benchmark: one Live update, from the panel's property callback to the new vertex positions.

Runs as ``python scripts/bench_live.py`` (the ``bpy`` module) or
``blender -b -P scripts/bench_live.py -- [--runs 20] [--rig default|game_engine|none]``.
The extension is loaded from this checkout and registered; a body is generated
(the default rig, one forearm bone posed), *Live* is switched on, and each run
sets the locked stature to a new value (the update callback: panel
predictions + the live request) and then runs the coalescing timer's work
(:func:`services.live.flush`: predict + the preview body, plan, mesh write,
rig re-placement).  The runs are a drag in 5 mm steps with a 120 mm jump
every 10th run (and back).  With the default models every body of the drag is
the vertex regression's (exact, ~1 ms); a model without a regression
decodes the jumps and the first step exactly and linearises the rest; both
kinds are reported, and the settle step (the body at rest: Generate's
unrefined body, with the measurement feedback; measurement set) once at the
end.  ``--accuracy`` prints, for the shape model linearised (the model
without its regression), the preview's distance to the exact body for
stature steps of +-20 and +-50 mm; and after a body at rest the preview's
(with its feedback offset) distance to the body at rest where such a step
stops.  Without a window Blender's timers do not fire on their own,
so the script calls what the timer calls.

Prints the median of ``--runs`` wall times (ms), the median thread CPU time
(less sensitive to other processes on a shared machine) and each step's median
share.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import statistics
import sys
import time
from pathlib import Path

import bpy

ROOT = Path(__file__).resolve().parent.parent
PKG = "bodysize_bench_live"
sys.path.insert(0, str(ROOT))


def _args():
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20, help="drag steps timed (default 20)")
    ap.add_argument("--rig", default="default", choices=("default", "game_engine", "none"))
    ap.add_argument("--sex", default="female", choices=("female", "male"))
    ap.add_argument("--accuracy", action="store_true", help="also print the preview's distance to the exact body")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error(f"--runs {args.runs}: need at least 1")
    return args


def _register():
    from bodysize_build import checkout_extension

    return checkout_extension.register(PKG)[0]


def _median_line(label: str, values: list) -> str:
    if not values:
        return f"  {label:42s}     (none)"
    return f"  {label:42s} {statistics.median(values):7.1f} ms   (n {len(values)}, min {min(values):.1f}, max {max(values):.1f})"


def _accuracy(gen_module, sex: str) -> None:
    """Preview vs exact body: max and mean vertex distance (mm) for stature steps from an anchor."""
    import dataclasses

    import numpy as np

    Generator = gen_module.Generator
    Preview = importlib.import_module(f"{PKG}.bodysize_addon.preview").Preview
    default = Generator(sex)
    # the linearised shape model: what a model without a vertex regression previews
    gen = Generator(sex, dataclasses.replace(default.shape, vertex_regression=None))
    base = {"stature": 1700.0, "waist_girth": 800.0}
    pv = Preview(gen)

    def exact_body(given):
        pred = gen.predict(given)
        return gen.body_from_values(np.array([pred.values[k] for k in gen_module.KEYS]))

    pv.exact(base)
    pv.body({**base, "stature": 1705.0})  # learns the stature column
    print(
        "the shape model linearised (a model without a vertex regression): stature steps from an anchor at"
        " 1700 mm; max / mean vertex distance to the exact body"
    )
    for step in (-50.0, -20.0, 20.0, 50.0):
        given = {**base, "stature": 1700.0 + step}
        x, _, exact = pv.body(given)
        d = 1000 * np.linalg.norm(x - exact_body(given), axis=1)
        print(f"  {step:+6.0f} mm   {d.max():6.3f} / {d.mean():6.3f} mm{'   (decoded exactly)' if exact else ''}")
    # what a drag shows after a body at rest: the preview plus that body's feedback offset, against
    # the body at rest where the drag stops (and the preview's own body there, without the offset)
    for g in (default, gen):
        _after_rest(g, Preview, base)


def _after_rest(gen, Preview, base: dict) -> None:
    """After a body at rest at ``base``: the previews' distance to the body at rest where a stature step stops."""
    import numpy as np

    pv = Preview(gen)
    pv.settled(base)
    kind = "the vertex regression" if pv.regression is not None else "the shape model linearised"
    print(
        f"{kind}, after a body at rest at 1700 mm: max / mean vertex distance to the body at rest where the"
        " drag stops (generate --no-refine), preview + feedback offset | the preview's own body"
    )
    for step in (-50.0, -20.0, 20.0, 50.0):
        given = {**base, "stature": 1700.0 + step}
        x, _, exact = pv.body(given)
        there = gen.generate(given, refine=False).vertices
        own = Preview(gen).exact(given)[0]  # no body at rest: no offset
        d, dp = (1000 * np.linalg.norm(y - there, axis=1) for y in (x, own))
        print(
            f"  {step:+6.0f} mm   {d.max():6.3f} / {d.mean():6.3f} mm | {dp.max():6.3f} / {dp.mean():6.3f} mm"
            f"{'   (exact)' if exact else ''}"
        )


def main() -> int:
    args = _args()
    module = _register()
    live = importlib.import_module(f"{PKG}.services.live")
    s = bpy.context.scene.bodysize
    bpy.ops.bodysize.reset()
    s.sex = args.sex
    s.stature, s.waist_girth = 1.70, 0.80  # typing a value locks it
    bpy.ops.bodysize.generate(refine=False, rig=args.rig)
    obj = bpy.context.active_object
    if obj.parent is not None:
        pb = obj.parent.pose.bones[0]
        pb.rotation_mode = "XYZ"
        pb.rotation_euler = (0.3, 0.0, 0.2)  # a posed body: the pose must survive, and costs nothing extra
    s.live = True
    s.stature = 1.69
    live.flush()  # warm-up: the first call loads the rig asset and the template loops (an exact decode)
    walls, cpus, steps, exact_walls, preview_walls = [], [], [], [], []
    for i in range(args.runs):
        t0, c0 = time.perf_counter(), time.thread_time()
        # a drag: small steps of the locked stature; every 10th run a jump of 120 mm (beyond the
        # preview's trust region, so decoded exactly), then back
        value = 1700.0 + 5.0 * (i % 7 + 1) + (120.0 if i % 10 == 9 else 0.0)
        s.stature = value / 1000.0  # the update callback: predictions + live request
        callback = (time.perf_counter() - t0) * 1000
        timings = live.flush()  # the timer's work
        wall = (time.perf_counter() - t0) * 1000
        walls.append(wall)
        cpus.append((time.thread_time() - c0) * 1000)
        if timings is None:
            print("live update failed:", s.status, file=sys.stderr)
            return 1
        (exact_walls if timings["exact"] else preview_walls).append(wall)
        steps.append({**timings, "callback": callback})
    t0 = time.perf_counter()
    live.settle_now()  # the body at rest: Generate's unrefined body (feedback), measurement set, tape lines
    settle = (time.perf_counter() - t0) * 1000
    med = statistics.median(walls)
    print(f"live update ({args.sex}, rig {args.rig}, {args.runs} runs, {os.cpu_count()} cores)")
    print(f"  median wall   {med:7.1f} ms   (min {min(walls):.1f}, max {max(walls):.1f})")
    print(f"  median CPU    {statistics.median(cpus):7.1f} ms   (this thread)")
    print(_median_line("updates from a linearisation, wall", preview_walls))
    print(_median_line("updates with the exact body, wall", exact_walls))
    print(f"  {'settle (body at rest: unrefined + feedback)':42s} {settle:7.1f} ms")
    names = {
        "callback": "callback (panel predictions, request)",
        "predict_decode": "body (predict + regression, preview or decode)",
        "plan": "plan (topology check, placement, bones)",
        "mesh": "mesh write",
        "rig": "rig (edit-mode bone re-placement)",
    }
    for key, label in names.items():
        m = statistics.median(t[key] for t in steps)
        print(f"  {label:42s} {m:7.1f} ms  {100 * m / med:5.1f} %")
    if hasattr(os, "getloadavg"):
        print("  load average: " + " ".join(f"{x:.1f}" for x in os.getloadavg()))
    if args.accuracy:
        _accuracy(importlib.import_module(f"{PKG}.bodysize_addon.generate"), args.sex)
    module.unregister()
    return 0


if __name__ == "__main__":
    sys.exit(main())
