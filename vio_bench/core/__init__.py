"""Base types, geometry and time conventions. numpy only; imports nothing else of the project."""

from vio_bench.core import se3, so3
from vio_bench.core.errors import (
    ConfigError,
    DataFormatError,
    EstimatorFailure,
    PerturbSpecError,
    PluginError,
    VioBenchError,
)
from vio_bench.core.events import FrameEvent, ImuEvent, event_stream
from vio_bench.core.timeutil import NS_PER_S, associate, ns_to_sec, sec_to_ns
from vio_bench.core.trajectory import Trajectory
from vio_bench.core.types import (
    GRAVITY_W,
    VEHICLE_FORWARD_KEY,
    Calibration,
    CameraStream,
    Estimate,
    GroundTruth,
    ImuNoise,
    ImuSeries,
    InitialState,
    PinholeCamera,
    Sequence,
)

__all__ = [
    "GRAVITY_W",
    "NS_PER_S",
    "Calibration",
    "CameraStream",
    "ConfigError",
    "DataFormatError",
    "Estimate",
    "EstimatorFailure",
    "FrameEvent",
    "GroundTruth",
    "ImuEvent",
    "ImuNoise",
    "ImuSeries",
    "InitialState",
    "PerturbSpecError",
    "PinholeCamera",
    "PluginError",
    "Sequence",
    "Trajectory",
    "VEHICLE_FORWARD_KEY",
    "VioBenchError",
    "associate",
    "event_stream",
    "ns_to_sec",
    "sec_to_ns",
    "se3",
    "so3",
]
