"""Helpers for testing estimators: closed-form motion with exact IMU readings
(:mod:`vio_bench.testing.analytic`). Not used by the harness itself."""
