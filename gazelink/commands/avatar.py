"""`gazelink avatar check FILE`: what gazelink finds in an avatar file (VRM 0.x, VRM 1.0, glTF
with ARKit-style or our own names; .vrm, .glb or .gltf), and a contact sheet of it: open,
closed, looking to its left, right, up, down, and at the viewer."""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from gazelink.commands.common import Fatal, configure_logging, run_command
from gazelink.models.avatar import AvatarModel
from gazelink.models.gltf import AvatarError, load_avatar
from gazelink.models.vrm import LID_SLOTS, describe_range
from gazelink.receiver.portrait import POSES, sight_errors_deg

log = logging.getLogger("gazelink.avatar")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gazelink avatar", description=__doc__)
    sub = p.add_subparsers(dest="action", required=True)
    check = sub.add_parser("check", help="report what the file holds and write its contact sheet")
    check.add_argument("file", help="avatar file (.vrm, .glb, .gltf)")
    check.add_argument("--sheet", help="contact sheet PNG to write (default: FILE's name + .contact.png, "
                                       "in the current directory)")
    check.add_argument("--force", action="store_true", help="overwrite an existing contact sheet")
    check.add_argument("-v", "--verbose", action="store_true")
    return p


def _mm(v: float) -> str:
    return f"{v * 1000:.1f} mm"


def describe(model: AvatarModel) -> list[str]:
    """The report, one finding a line."""
    c = model.eye_centres
    facing = "+z" if model.facing > 0 else "-z (turned to +z)"
    lines = [f"format: {model.source}, facing {facing}"]
    look = model.look_at
    head = model.head
    if look is None:
        how = "as whole eyeball meshes under the eye nodes, shaded procedurally"
    elif look.kind == "bone":
        assert head.eye_weights is not None
        counts = [(head.eye_weights[:, s] > 0).sum() for s in (0, 1)]
        how = f"by their bones ({counts[0]} vertices follow the left eye joint, {counts[1]} the right)"
    else:
        gaze_deltas = np.abs(head.deltas[LID_SLOTS:]).reshape(len(head.deltas) - LID_SLOTS, -1)
        slots = int(np.count_nonzero(gaze_deltas.max(axis=1)))
        how = f"by expression morphs ({slots} gaze targets, {'per eye' if look.per_eye else 'both eyes together'})"
    lines.append(f"eyes: left at ({c[0][0]:+.3f}, {c[0][1]:+.3f}, {c[0][2]:+.3f}) m, right at "
                 f"({c[1][0]:+.3f}, {c[1][1]:+.3f}, {c[1][2]:+.3f}) m, {_mm(2 * model.eye.half_ipd)} apart; "
                 f"they turn {how}")
    travel = [float(np.linalg.norm(head.deltas[s], axis=1).max()) for s in (0, 1)]
    moved = [int((np.linalg.norm(head.deltas[s], axis=1) > 1e-7).sum()) for s in (0, 1)]
    lines.append(f"blinks: left lid {moved[0]} vertices (up to {_mm(travel[0])}), "
                 f"right lid {moved[1]} vertices (up to {_mm(travel[1])})")
    if look is None:
        lines.append("lookAt: gazelink's own (eyeballs turn to the true angle, human limits)")
    elif look.kind == "bone":
        ranges = (("inner", look.horizontal_inner), ("outer", look.horizontal_outer),
                  ("down", look.vertical_down), ("up", look.vertical_up))
        limits = ", ".join(f"{n} {m.limit:g}°" for n, m in ranges)
        lines.append(f"lookAt: bone, limits {limits} (the file's range maps: {describe_range(look)}); gazelink "
                     "turns the eyes to the true angle, so the line of sight stays exact, and stops there")
    else:
        lines.append(f"lookAt: expression; angle to weight: {describe_range(look)}")
    lo, hi = head.positions.min(axis=0), head.positions.max(axis=0)
    lines.append(f"scale: eye radius {_mm(model.eye.radius)}; the model spans {hi[0] - lo[0]:.2f} x "
                 f"{hi[1] - lo[1]:.2f} x {hi[2] - lo[2]:.2f} m; {len(head.positions)} vertices, "
                 f"{len(head.indices)} triangles")
    lines.append("line of sight, measured from the posed eyes, off the fixation (left, right eye): " + "; ".join(
        f"{pose.name} {left:.1f}°, {right:.1f}°" for pose in POSES if pose.openness > 0
        for left, right in [sight_errors_deg(model, pose)]))
    if look is not None and look.kind == "expression" and not look.per_eye:
        lines.append("note: VRM look expressions turn both eyes together, so near fixations miss by the vergence")
    lines += [f"note: {n}" for n in model.notes]
    return lines


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.verbose)
    from gazelink.receiver.portrait import Portrait, contact_sheet

    model = load_avatar(args.file)
    lines = describe(model)
    sheet = Path(args.sheet) if args.sheet else Path(Path(args.file).name + ".contact.png")
    if sheet.exists() and not args.force:
        raise Fatal(f"{sheet} exists; pass --force to overwrite it")
    portrait = Portrait(model)
    try:
        image = contact_sheet(portrait, f"{Path(args.file).name}\n{model.source}")
    finally:
        portrait.release()
    if not cv2.imwrite(str(sheet), image[:, :, ::-1]):
        raise Fatal(f"cannot write the contact sheet {sheet}")
    print(f"avatar: {args.file}")
    for line in lines:
        print(f"  {line}")
    print(f"  contact sheet: {sheet}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from gazelink.receiver.render import RenderUnavailable

    return run_command(_run, argv, (AvatarError, RenderUnavailable))
