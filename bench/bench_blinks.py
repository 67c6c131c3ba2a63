"""Blink detection on ground truth: our avatar rendered by the receiver as site a's webcam sees it
(bench/make_test_clips.py), each frame through the full estimator as if from a camera.

    .venv/bin/python bench/bench_blinks.py [--quick] [--out bench/results/blinks.json]
                                           [--trace bench/results/blinks-trace.npz] [--replay TRACE]

Reports (and writes as JSON):
- blinks: on the rendered blink clips (three poses), precision, recall and F1 of the published
  blink events against the rendered blinks, and the onset delay in frames — the frame whose
  estimator result carries the BlinkEvent minus the first frame in which the rendered lid weight
  is below 0.5 (the same matching as bench/bench_accuracy.py's blink section);
- the same on a held-out set ("blinks_extra": other poses, lightings and random seeds than
  bench/make_test_clips.py's, so that figures tuned on those 12 blinks are checked on others);
- false positives: published events on clips where nobody blinks — the snapping clips (gaze
  changes between a face and points 10–15 cm away), the quick accuracy clips (fixation jumps over
  the whole screen, three distances and yaws), and clips made here for the cases that must not be
  blinks: squints (lid weight held at 0.45–0.7; also at two of the held-out poses, where a shut lid
  measures shallow) and long looks at the screen's bottom edge after a saccade from its top;
- eyes shut for 1.5 s: at its onset a long closure looks like any blink, so one onset event is
  expected there (sender/blinks.py: its end says "eyes closed"); more than one is wrong;
- winks: a clip where one eye closes (0.3 s), three times each eye: each must publish one wink of
  that eye and no blink of both.

`--trace` also saves each frame's lid contours (what the estimator's lid stage read), so
`--replay TRACE` re-runs only the lid and blink stages (the current sender/lids.py and
sender/blinks.py) on them in a fraction of a second: for tuning. The figures to report come from
the full run.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import blink_scoring  # noqa: E402
import make_test_clips as sets  # noqa: E402

from gazelink import machine  # noqa: E402
from tests.support import clips  # noqa: E402
from gazelink.camera_sim import Lighting  # noqa: E402
from gazelink.protocol.messages import Eyes  # noqa: E402
from gazelink.sender.blinks import BlinkDetector  # noqa: E402
from gazelink.sender.estimator import EstimatorConfig, GazeEstimator  # noqa: E402
from gazelink.sender.lids import EyeContour, LidEstimator  # noqa: E402

#: One eye's contour packed as 16 points: outer, inner, upper lid (7), lower lid (7).
_PACKED = 16


@dataclass
class Trace:
    """What one clip gave: per frame the published events' eyes (0 none, else Eyes values summed
    over events), the openness, the lid contours (NaN where not measured), and the truth."""

    name: str
    kind: str  # "blinks", "no-blink", "wink"
    events: list[list[int]]           # per frame: the Eyes value of each published event
    openness: np.ndarray              # (n, 2)
    contours: np.ndarray              # (n, 2, 16, 2)
    face: np.ndarray                  # (n,) bool
    lid_weight: np.ndarray            # (n, 2) rendered (left, right)
    truth: list[tuple[int, int]]      # blink clips: (first, last) frame of each blink


def pack(c: EyeContour | None) -> np.ndarray:
    if c is None:
        return np.full((_PACKED, 2), np.nan)
    return np.vstack([c.outer[None], c.inner[None], c.upper, c.lower])


def unpack(a: np.ndarray) -> EyeContour | None:
    if not np.all(np.isfinite(a)):
        return None
    return EyeContour(upper=a[2:9], lower=a[9:16], outer=a[0], inner=a[1])


# --- clips where nobody blinks, and winks -------------------------------------------------------


def _shot(site, eye, point, yaw, openness, seed, lighting: Lighting | None = None) -> clips.Shot:
    light = Lighting(noise=1.0, seed=seed) if lighting is None else replace(lighting, seed=seed)
    return clips.look_at_screen(site, eye, point, yaw_deg=yaw, openness=openness, lighting=light, label="")


def squint_clip(site, quick: bool, yaw: float = 0.0, dist: float = 0.65, lighting: Lighting | None = None,
                levels: tuple[float, ...] | None = None) -> list[clips.Shot]:
    """Open 1 s, then lids lowered to a squint over 3 frames, held ~0.7 s, reopened; per level."""
    eye, shots = (0.0, 0.03, dist), []
    if levels is None:
        levels = (0.7, 0.55) if quick else (0.7, 0.6, 0.55, 0.45)
    for level in levels:
        ramp = [1.0] * 30 + list(np.linspace(1.0, level, 4)[1:]) + [level] * 20 + list(np.linspace(level, 1.0, 4)[1:])
        for o in ramp:
            shots.append(_shot(site, eye, (0.05, 0.0), yaw, (float(o), float(o)), len(shots), lighting))
    return shots + [_shot(site, eye, (0.05, 0.0), yaw, (1.0, 1.0), len(shots) + k, lighting) for k in range(10)]


#: Squints also where a shut lid measures shallow (the held-out blink poses whose blinks need the
#: fast-dip rule of sender/blinks.py): there a squint must still not look like a blink.
SQUINT_POSES = ((0.0, 1.0, "dim-warm-left"), (35.0, 0.6, "bright-cool-right"))


def downward_clip(site, quick: bool) -> list[clips.Shot]:
    """Saccades between the screen's top edge and its bottom edge (where the upper lid follows the
    eye down), 20 frames each, at two poses."""
    shots = []
    for yaw, dist in ((0.0, 0.65),) if quick else ((0.0, 0.65), (25.0, 0.9)):
        eye = (0.0, 0.03, dist)
        for k in range(4):
            point = (0.1 * (k % 2) - 0.05, 0.16 if k % 2 == 0 else -0.17)
            shots += [_shot(site, eye, point, yaw, (1.0, 1.0), len(shots)) for _ in range(20)]
    return shots


def closed_clip(site) -> list[clips.Shot]:
    """Eyes shut for 1.5 s (lids down over ~3 frames as in a blink, up again after)."""
    eye = (0.0, 0.03, 0.65)
    lids = [1.0] * 30 + [0.6, 0.25] + [0.0] * 45 + [0.3, 0.7] + [1.0] * 20
    return [_shot(site, eye, (0.0, 0.0), 0.0, (o, o), i) for i, o in enumerate(lids)]


def wink_clip(site) -> tuple[list[clips.Shot], list[tuple[int, int, Eyes]]]:
    """Three winks of each eye (0.3 s: closing in 40 % of it), 1.2 s apart."""
    eye, shots, truth = (0.0, 0.03, 0.65), [], []
    profile = [0.55, 0.1, 0.0, 0.0, 0.15, 0.35, 0.55, 0.75, 0.9]
    for k in range(6):
        which = Eyes.LEFT if k % 2 == 0 else Eyes.RIGHT
        shots += [_shot(site, eye, (0.0, 0.0), 0.0, (1.0, 1.0), len(shots)) for _ in range(30)]
        first = len(shots)
        for o in profile:
            pair = (o, 1.0) if which is Eyes.LEFT else (1.0, o)
            shots.append(_shot(site, eye, (0.0, 0.0), 0.0, pair, len(shots)))
        truth.append((first, len(shots) - 1, which))
    shots += [_shot(site, eye, (0.0, 0.0), 0.0, (1.0, 1.0), len(shots)) for _ in range(10)]
    return shots, truth


#: The held-out blink clips: (yaw, distance, lighting) — not the poses the main set uses.
EXTRA_POSES = ((0.0, 1.0, "dim-warm-left"), (35.0, 0.6, "bright-cool-right"), (-10.0, 0.5, "default"),
               (15.0, 1.4, "default"))


def extra_blink_clips(layout, quick: bool) -> list[tuple[str, list[clips.Shot], list]]:
    site = layout.site(sets.SITE)
    out = []
    for k, (yaw, dist, light) in enumerate(EXTRA_POSES[:2] if quick else EXTRA_POSES):
        rng = np.random.default_rng(500 + k)
        shots, truth = clips.blink_clip(site, (0.0, 0.03, dist), 150 if quick else 300, sets.FPS, rng,
                                        yaw_deg=yaw, lighting=sets.LIGHTINGS[light])
        out.append((f"extra_blinks_yaw{yaw:+.0f}_d{dist:.2f}_{light}", shots, [tuple(b) for b in truth]))
    return out


def all_clips(layout, quick: bool) -> list[tuple[str, str, list[clips.Shot], list]]:
    site = layout.site(sets.SITE)
    out: list[tuple[str, str, list[clips.Shot], list]] = []
    for c in sets.blink_clips(layout, quick):
        out.append((c.name, "blinks", c.shots, [tuple(b) for b in c.meta["blinks"]]))  # type: ignore[union-attr]
    for name, shots, truth in extra_blink_clips(layout, quick):
        out.append((name, "blinks_extra", shots, truth))
    for c in sets.snapping_clips(layout, quick) + sets.accuracy_clips(layout, quick=True):
        out.append((c.name, "no-blink", c.shots, []))
    out.append(("squints", "no-blink", squint_clip(site, quick), []))
    for yaw, dist, light in SQUINT_POSES[:1] if quick else SQUINT_POSES:
        out.append((f"squints_yaw{yaw:+.0f}_d{dist:.2f}_{light}", "no-blink",
                    squint_clip(site, quick, yaw, dist, sets.LIGHTINGS[light], (0.6, 0.45)), []))
    out.append(("downward_gaze", "no-blink", downward_clip(site, quick), []))
    out.append(("eyes_closed_1.5s", "closed", closed_clip(site), []))
    shots, truth = wink_clip(site)
    out.append(("winks", "wink", shots, [(a, b, int(e)) for a, b, e in truth]))
    return out


# --- running --------------------------------------------------------------------------------------


def run_estimator(args: argparse.Namespace) -> list[Trace]:
    from gazelink.sender.landmarks import LandmarkConfig, load_landmarker

    layout, sim = sets.layout_and_sim()
    move = args.iris_alternate
    config = LandmarkConfig() if move is None else \
        LandmarkConfig(iris_alternate=True, alternate_max_lid=move, alternate_max_iris=move)
    landmarker = load_landmarker(args.backend, config)
    traces = []
    for name, kind, shots, truth in all_clips(layout, args.quick):
        if args.only and not any(name.startswith(prefix) for prefix in args.only):
            continue
        estimator = GazeEstimator(landmarker, sets.CAMERA, layout, sets.SITE, None, EstimatorConfig())
        events, opens, conts, face = [], [], [], []
        for i, (frame, _) in enumerate(clips.render(sim, shots)):
            r = estimator.process(frame, int(i * 1e9 / sets.FPS))
            events.append([int(b.eyes) for b in r.blinks])
            opens.append(r.openness)
            f = r.landmarks.face
            if f is None:
                conts.append(np.full((2, _PACKED, 2), np.nan))
            else:
                left, right = GazeEstimator._contours(f)
                conts.append(np.stack([pack(left), pack(right)]))
            face.append(f is not None)
        traces.append(Trace(name, kind, events, np.asarray(opens, np.float64), np.asarray(conts, np.float64),
                            np.asarray(face, bool), np.asarray([s.openness for s in shots], np.float64),
                            truth))
        print(f"  {name}: {len(shots)} frames, {sum(len(e) > 0 for e in events)} with events", flush=True)
    sim.release()
    return traces


def replay(trace: Trace) -> Trace:
    """The lid and blink stages again on the saved contours, as GazeEstimator.process runs them."""
    config = EstimatorConfig()
    lids, detector = LidEstimator(config.lids), BlinkDetector(config.blinks)
    events, opens = [], []
    for i in range(len(trace.face)):
        t_ns = int(i * 1e9 / sets.FPS)
        if not trace.face[i]:
            detector.reset()
            events.append([])
            opens.append((math.nan, math.nan))
            continue
        lid = lids.update(t_ns, unpack(trace.contours[i, 0]), unpack(trace.contours[i, 1]))
        step = detector.update(t_ns, lid.openness_left, lid.openness_right)
        events.append([int(e.eyes) for e in step.events if e.publish])
        opens.append((lid.openness_left, lid.openness_right))
    return Trace(trace.name, trace.kind, events, np.asarray(opens), trace.contours, trace.face,
                 trace.lid_weight, trace.truth)


def save(path: Path, traces: list[Trace]) -> None:
    meta = [{"name": t.name, "kind": t.kind, "events": t.events, "truth": t.truth} for t in traces]
    arrays = {}
    for k, t in enumerate(traces):
        arrays[f"o{k}"], arrays[f"c{k}"] = t.openness, t.contours
        arrays[f"f{k}"], arrays[f"w{k}"] = t.face, t.lid_weight
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, meta=np.array(json.dumps(meta)), **arrays)


def load(path: Path) -> list[Trace]:
    z = np.load(path)
    meta = json.loads(str(z["meta"]))
    return [Trace(m["name"], m["kind"], m["events"], z[f"o{k}"], z[f"c{k}"], z[f"f{k}"], z[f"w{k}"],
                  [tuple(x) for x in m["truth"]]) for k, m in enumerate(meta)]


# --- scoring --------------------------------------------------------------------------------------


def score_blinks(traces: list[Trace], kind: str) -> dict[str, object]:
    tp = fp = fn = 0
    delays: list[int] = []
    per_clip: dict[str, object] = {}
    for t in (t for t in traces if t.kind == kind):
        events = [i for i, ev in enumerate(t.events) for _ in ev]
        c_tp, c_fp, c_fn, c_delays = blink_scoring.match_blinks(events, t.truth, t.lid_weight)
        per_clip[t.name] = {"blinks": len(t.truth), "tp": c_tp, "fp": c_fp, "fn": c_fn, "delays": c_delays}
        tp, fp, fn = tp + c_tp, fp + c_fp, fn + c_fn
        delays += c_delays
    return {**blink_scoring.summary(tp, fp, fn, delays), "per_clip": per_clip}


def score(traces: list[Trace]) -> dict[str, object]:
    blinks, extra = score_blinks(traces, "blinks"), score_blinks(traces, "blinks_extra")
    no_blink = {t.name: {"frames": len(t.events), "events": sum(len(e) for e in t.events),
                         "at": [i for i, e in enumerate(t.events) if e]}
                for t in traces if t.kind == "no-blink"}
    fp_total = sum(v["events"] for v in no_blink.values())  # type: ignore[misc]
    winks = {}
    for t in (t for t in traces if t.kind == "wink"):
        found = []
        for first, last, eyes in t.truth:
            got = [e for i in range(first, min(last + 3, len(t.events))) for e in t.events[i]]
            found.append({"frames": [first, last], "eyes": Eyes(eyes).name, "published": [Eyes(e).name for e in got]})
        inside = {i for first, last, _ in t.truth for i in range(first, last + 3)}
        stray = sum(len(e) for i, e in enumerate(t.events) if i not in inside)
        correct = sum(f["published"] == [f["eyes"]] for f in found)
        winks[t.name] = {"winks": len(found), "correct": correct, "stray_events": stray, "each": found}
    closed = {t.name: {"events": sum(len(e) for e in t.events), "at": [i for i, e in enumerate(t.events) if e]}
              for t in traces if t.kind == "closed"}
    return {"blinks": blinks, "blinks_extra": extra, "long_closure": closed,
            "no_blink_clips": {"false_positives": fp_total,
                               "frames": sum(v["frames"] for v in no_blink.values()),  # type: ignore[misc]
                               "per_clip": no_blink},
            "winks": winks}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a smaller set (for a quick look)")
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--iris-alternate", type=float, default=None, metavar="MOVE",
                    help="turn LandmarkConfig.iris_alternate on, with this largest still move (lid gap and "
                         "iris, crop units)")
    ap.add_argument("--out", type=Path, default=Path("bench/results/blinks.json"))
    ap.add_argument("--trace", type=Path, help="also save the per-frame lid contours here (.npz)")
    ap.add_argument("--replay", type=Path, help="re-run only the lid and blink stages on a saved trace")
    ap.add_argument("--only", nargs="+", metavar="PREFIX",
                    help="run only the clips whose names start with these (for a look, not for the figures)")
    args = ap.parse_args(argv)
    t_start = time.time()
    if args.replay:
        traces = [replay(t) for t in load(args.replay)]
    else:
        traces = run_estimator(args)
        if args.trace:
            save(args.trace, traces)
    doc = {"machine": machine.describe(),
           "quick": args.quick, "replayed_from": str(args.replay) if args.replay else None,
           "seconds": time.time() - t_start, **score(traces)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2))
    for key in ("blinks", "blinks_extra"):
        b = doc[key]
        if not b["true"]:
            continue
        print(f"{key}: {b['true']} rendered, {b['events']} events; precision {b['precision']:.3f} recall "
              f"{b['recall']:.3f} F1 {b['f1']:.3f}; onset delay median {b['onset_delay_frames']['median']} "
              f"max {b['onset_delay_frames']['max']} histogram {b['onset_delay_frames']['histogram']}")
    nb = doc["no_blink_clips"]
    print(f"no-blink clips: {nb['false_positives']} events in {nb['frames']} frames "
          f"{ {k: v['events'] for k, v in nb['per_clip'].items() if v['events']} }")
    for name, c in doc["long_closure"].items():
        print(f"{name}: {c['events']} published (1 expected: the onset) at frames {c['at']}")
    for name, w in doc["winks"].items():
        print(f"{name}: {w['correct']}/{w['winks']} published as one wink of that eye, {w['stray_events']} stray; "
              f"{[f['published'] for f in w['each']]}")
    print(f"wrote {args.out} ({doc['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
