"""A sweep in a process of its own (to be killed, or run beside another), over the doubles.

:func:`start` runs ``run_sweep`` with the doubles' registries in a fresh interpreter; the
process prints its summary as one JSON line (``SUMMARY {...}``) when it ends, which
:func:`summary` reads back. Its temporary files go to a folder of the test's.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent

_SCRIPT = """
import json, sys
sys.path.insert(0, sys.argv[1])
import runner_doubles as d
from vio_bench.runner import run_sweep
from vio_bench.runner.lease import LeasePolicy

kw = json.loads(sys.argv[2])
policy = kw.pop("lease_policy", None)
s = run_sweep(estimator_registry=d.fault_estimators(*kw["estimators"]),
              dataset_registry=d.datasets(),
              lease_policy=LeasePolicy(**policy) if policy else None, **kw)
print("SUMMARY " + json.dumps({"run_id": s.run_id, "n_done": s.n_done, "n_failed": s.n_failed,
                               "n_skipped": s.n_skipped, "n_elsewhere": s.n_elsewhere,
                               "n_elsewhere_running": s.n_elsewhere_running}), flush=True)
"""


def start(log: Path, **kwargs: Any) -> subprocess.Popen[bytes]:
    """Start ``run_sweep(**kwargs)`` (JSON-ready arguments; ``lease_policy`` as a dict) in a
    new process whose output goes to ``log``; its temporary folder is beside ``log``."""
    tmp = log.with_suffix(".tmp")
    tmp.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "TMPDIR": str(tmp)}
    with open(log, "wb") as out:
        return subprocess.Popen(
            [sys.executable, "-c", _SCRIPT, str(HERE), json.dumps(kwargs, default=str)],
            stdout=out, stderr=subprocess.STDOUT, env=env)


def summary(log: Path) -> dict[str, Any]:
    """The summary a finished sweep printed into ``log``."""
    text = log.read_text(errors="replace")
    for line in text.splitlines():
        if line.startswith("SUMMARY "):
            return json.loads(line[len("SUMMARY "):])
    raise AssertionError(f"the sweep printed no summary:\n{text[-3000:]}")
