"""StereoPath perception: from a drone's stereo pair and its calibration to a scene model.

Everything the paper's Section II extracts from the images (Iz & Unel, "An Image-Based Path
Planning Algorithm Using a UAV Equipped with Stereo Vision"), in world metres: disparity, depth
and a height map; a traversability grid for the UGV; the paper's single-image occupancy grid;
Canny / FAST / Hough features with the corner elimination; the start (ArUco marker) and the goal
(Hough circle). Perception reads pixels and the calibration only.

    scene = perceive(left, right, calibration, PerceptionConfig())
"""

from stereopath.perception.config import (
    PROCESS_TUNING,
    FeatureParams,
    GoalParams,
    ImageMapParams,
    MapParams,
    PerceptionConfig,
    StereoParams,
    UGVSpec,
    stereo_preset,
)
from stereopath.perception.errors import (
    GoalNotFoundError,
    InsufficientDisparityError,
    MarkerNotFoundError,
    PerceptionError,
)
from stereopath.perception.goal import GoalDetection
from stereopath.perception.grid import GridSpec
from stereopath.perception.markers import StartPose
from stereopath.perception.pipeline import detect_start, find_start_or_reason, perceive
from stereopath.perception.scene import Reliability, SceneFeatures, SceneModel

__all__ = (
    "FeatureParams", "GoalDetection", "GoalNotFoundError", "GoalParams", "GridSpec", "ImageMapParams",
    "InsufficientDisparityError", "MapParams", "MarkerNotFoundError", "PROCESS_TUNING", "PerceptionConfig",
    "PerceptionError",
    "Reliability", "SceneFeatures", "SceneModel", "StartPose", "StereoParams", "UGVSpec", "detect_start",
    "find_start_or_reason", "perceive", "stereo_preset",
)
