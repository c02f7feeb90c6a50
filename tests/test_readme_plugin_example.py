"""The README's "Adding your own estimator" example, run as written (the docs cannot drift)."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import numpy as np

from vio_bench.core import so3
from vio_bench.datasets.synthetic import simulate

README = Path(__file__).resolve().parents[1] / "README.md"


def _example_module(tmp_path):
    text = README.read_text(encoding="utf-8")
    m = re.search(r"```python\n# my_package/vio\.py\n(.*?)```", text, re.S)
    assert m, "the README lost its plugin example"
    path = tmp_path / "vio.py"
    path.write_text(m.group(1), encoding="utf-8")
    spec = importlib.util.spec_from_file_location("readme_example_vio", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_readme_plugin_example_meets_the_estimator_contract(tmp_path, monkeypatch):
    from vio_bench.registry import EstimatorRegistry

    monkeypatch.setenv("VIO_BENCH_CACHE_DIR", str(tmp_path / "cache"))
    cls = _example_module(tmp_path).MyVio
    reg = EstimatorRegistry()
    reg.register("my-vio", cls, "README")  # the registry's protocol checks
    est = reg.create("my-vio")
    seq = simulate("euroc-like", 5, 3.0, resolution=(80, 60))
    out = est.run(seq, est.default_params())
    assert out.status == "ok"
    np.testing.assert_array_equal(out.trajectory.t_ns, seq.camera_t_imu_ns())
    T0 = seq.initial_state().T_W_I
    assert out.extras["initial_state"]["source"]
    np.testing.assert_allclose(out.trajectory.p[0], T0[:3, 3], atol=1e-9)
    # it integrates the gyro: its attitude follows the ground truth's (to the gyro's drift)
    gt = seq.groundtruth.trajectory.interpolate(out.trajectory.t_ns[-1:]).R[0]
    turned = so3.angle_between(T0[:3, :3], gt)
    assert turned > np.radians(20.0)
    assert so3.angle_between(out.trajectory.R[-1], gt) < 0.25 * turned
