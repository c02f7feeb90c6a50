"""``vio-bench estimators``: versions, sources, parameters with their meanings, ``--name``."""

from __future__ import annotations

import json
from typing import Any

import pytest
from typer.testing import CliRunner

from vio_bench import cli
from vio_bench.registry import EstimatorRegistry

runner = CliRunner()


class Described:
    """An estimator with the optional ``describe_params()`` hook."""

    name = "described"
    version = "2.1.0"

    def default_params(self) -> dict[str, Any]:
        return {"window_s": 1.5, "mode": "fast", "limit": float("inf")}

    def describe_params(self) -> dict[str, str]:
        return {"window_s": "smoothing window, s", "mode": "fast or exact",
                "unknown_key": "not a parameter, left out"}

    def run(self, seq, params):  # pragma: no cover - never run here
        raise NotImplementedError


class Plain:
    """An estimator without the hook."""

    name = "plain"
    version = "0.3"
    run_by_default = False

    def default_params(self) -> dict[str, Any]:
        return {"gain": 2}

    def run(self, seq, params):  # pragma: no cover - never run here
        raise NotImplementedError


class Broken:
    name = "broken"

    def __init__(self) -> None:
        raise RuntimeError("missing weights")


@pytest.fixture(autouse=True)
def registry(monkeypatch) -> EstimatorRegistry:
    reg = EstimatorRegistry()
    reg.register("described", Described, "tests:Described")
    reg.register("plain", Plain, "tests:Plain")
    reg.register("broken", Broken, "tests:Broken")
    monkeypatch.setattr("vio_bench.registry.default_estimators", lambda: reg)
    return reg


def invoke(*args: str):
    return runner.invoke(cli.app, ["estimators", *args])


def test_text_lists_versions_sources_defaults_and_meanings():
    result = invoke()
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert "described 2.1.0  [tests:Described]" in lines
    assert "plain 0.3  [tests:Plain]  (runs only when named)" in lines
    assert "broken  (cannot load: PluginError: estimator 'broken': factory tests:Broken raised " \
           "RuntimeError: missing weights)" in lines
    assert "    window_s = 1.5  smoothing window, s" in lines
    assert "    mode = 'fast'   fast or exact" in lines
    assert "    limit = inf" in lines  # no meaning given: nothing extra
    assert "    gain = 2" in lines  # no hook: nothing extra
    assert "unknown_key" not in result.output


def test_json_carries_the_descriptions_and_is_strict():
    result = invoke("--format", "json")
    assert result.exit_code == 0, result.output
    info = {e["name"]: e for e in json.loads(result.output, parse_constant=_refuse)}
    assert info["described"]["params"] == {"window_s": 1.5, "mode": "fast", "limit": None}
    assert info["described"]["descriptions"] == {"window_s": "smoothing window, s",
                                                 "mode": "fast or exact"}
    assert info["described"]["run_by_default"] is True
    assert info["plain"]["descriptions"] == {} and info["plain"]["run_by_default"] is False
    assert "missing weights" in info["broken"]["error"]


def test_name_shows_one_estimator():
    result = invoke("--name", "plain")
    assert result.exit_code == 0, result.output
    assert result.output.splitlines() == ["plain 0.3  [tests:Plain]  (runs only when named)",
                                          "    gain = 2"]
    js = json.loads(invoke("--name", "described", "-f", "json").output)
    assert [e["name"] for e in js] == ["described"]


def test_an_unknown_name_is_one_line_listing_the_known_ones():
    result = invoke("--name", "nope")
    assert result.exit_code == 2
    assert result.output.strip() == ("error: unknown estimator 'nope'; known: broken, "
                                     "described, plain")


def test_a_hook_that_returns_no_mapping_adds_nothing(monkeypatch):
    monkeypatch.setattr(Described, "describe_params", lambda self: "window_s: text")
    result = invoke("--name", "described")
    assert result.exit_code == 0, result.output
    assert "    window_s = 1.5" in result.output.splitlines()


def _refuse(name: str):
    raise ValueError(name)
