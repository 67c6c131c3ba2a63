"""Per-user gaze calibration: a correction fitted from (estimated, true) points on the screen
plane, per head pose, kept in a profile file that `gazelink send --profile` applies.

- `fit` — the correction models (offset, affine, poly2) and their ridge fit by leave-one-out error;
- `targets` — where the targets are and when, the 9-point grid, the further head poses, and the
  (estimated, true) pairs from a stream of gaze samples;
- `profile` — a user's corrections per head pose and how they blend at the current pose;
- `files` — the target-list and profile TOML formats (typed schemas; errors name file and key);
- `samples` — the gaze collected while targets are shown, and the profile fitted from it.

The names below are the package's surface; import them from here.
"""

from gazelink.sender.calibration.files import (PROFILE_FORMAT, PROFILE_VERSION, READABLE_PROFILE_VERSIONS,
                                               TARGETS_FORMAT, TARGETS_VERSION, CalibrationFileError,
                                               ProfileError, TargetListError, load_profile, load_targets,
                                               parse_profile, parse_targets, profile_to_text, save_profile,
                                               save_targets, targets_to_text)
from gazelink.sender.calibration.fit import (DEFAULT_RIDGES, N_FEATURES, SIMPLER_MARGIN, CalibrationError, Correction,
                                             Model, features, fit_correction, identity, metres_to_degrees)
from gazelink.sender.calibration.profile import (POSE_BLEND_SOFTENING, POSE_FADE_DISTANCE_M, POSE_FADE_TURN_DEG,
                                                 USER_PATTERN, PoseCorrection, Profile)
from gazelink.sender.calibration.samples import Collector, FitReport, PoseReport, fit_profile
from gazelink.sender.calibration.targets import (POSE_INSTRUCTIONS, CalibrationTarget, TargetList,
                                                 pairs_from_samples, standard_grid, with_poses)

__all__ = [
    "DEFAULT_RIDGES", "N_FEATURES", "POSE_BLEND_SOFTENING", "POSE_FADE_DISTANCE_M", "POSE_FADE_TURN_DEG",
    "POSE_INSTRUCTIONS", "PROFILE_FORMAT", "PROFILE_VERSION", "READABLE_PROFILE_VERSIONS", "SIMPLER_MARGIN",
    "TARGETS_FORMAT", "TARGETS_VERSION", "USER_PATTERN", "CalibrationError", "CalibrationFileError",
    "CalibrationTarget", "Collector", "Correction", "FitReport", "Model", "PoseCorrection", "PoseReport",
    "Profile", "ProfileError", "TargetList", "TargetListError", "features", "fit_correction", "fit_profile",
    "identity", "load_profile", "load_targets", "metres_to_degrees", "pairs_from_samples", "parse_profile",
    "parse_targets", "profile_to_text", "save_profile", "save_targets", "standard_grid", "targets_to_text",
    "with_poses",
]
