"""``msckf`` and ``msckf-calib``: the multi-state constraint Kalman filter (monocular VIO)."""

from vio_bench.baselines.msckf.estimator import Msckf, MsckfCalib

__all__ = ["Msckf", "MsckfCalib"]
