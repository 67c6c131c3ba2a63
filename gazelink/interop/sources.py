"""`gazelink send --pupil` / `--lsl`: the Pupil and LSL captures behind the HID estimator (their
samples are screen-tracker samples in the display frame, like a HID tracker's)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import TYPE_CHECKING

from gazelink.protocol.layout import SessionLayout
from gazelink.sender.estimator import EstimatorConfig, HidEstimator
from gazelink.sender.sources import HidSource

if TYPE_CHECKING:
    from gazelink.sender.calibration.profile import Profile


def build_interop_source(args: argparse.Namespace, layout: SessionLayout, site_id: str, clock: Callable[[], int],
                         profile: Profile | None, config: EstimatorConfig) -> HidSource:
    site = layout.site(site_id)
    size = (site.display.width, site.display.height)
    eye = site.default_viewer_eye()
    capture: object
    if args.pupil:
        from gazelink.interop.pupil_source import PupilCapture, PupilConfig

        surface = None if args.pupil_surface in ("", "none") else args.pupil_surface
        capture = PupilCapture(args.pupil, size, eye, config=PupilConfig(surface=surface), clock=clock)
    else:
        from gazelink.interop.lsl_source import ChannelMap, LslGazeCapture, resolve

        channel_map = ChannelMap.load(args.lsl_map) if args.lsl_map else ChannelMap()
        capture = LslGazeCapture(resolve(args.lsl), channel_map, size, eye, clock=clock)
    # HidSource names the HID capture's class; these captures give the same read()/close()
    return HidSource(capture, HidEstimator(layout, site_id, profile, config), clock)  # type: ignore[arg-type]
