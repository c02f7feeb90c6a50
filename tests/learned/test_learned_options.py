"""``train --option``/``--model`` read values by the one grammar, exactly as ``run --param``."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from vio_bench import cli
from vio_bench.core.errors import ConfigError
from vio_bench.learned.option_values import (
    flow_option_values,
    model_option_values,
    train_option_values,
)
from vio_bench.learned.train_options import FLAG_FIELDS, TrainOptions, option_defaults
from vio_bench.runner.params import resolve_params

BOOLS = ["yes", "no", "on", "off", "true", "false", "1", "0", "Yes", "OFF"]
INTEGERS = ["1e3", "12", "0", "-3", "2.0"]
FLOATS = ["1e-3", "0.5", "2", "-1.25", "3e2"]
LISTS = ["0.2,0.3", "[0.2, 0.3]", "1,2", "[1, 2]", "0.5"]
INT_LISTS = ["64,80", "[64, 80]", "[64.0, 80]"]
ANY = ["1e3", "100", "0.998", "[1, 2]", "null", "true", "some/file.pt"]


def _as_param(text: str, default):
    """What ``run --param key=text`` gives a parameter of this default."""
    out = resolve_params([f"key={text}"], {"est": {"key": default}})
    return out.get("est", {}).get("key", default)


def _same(a, b) -> bool:
    return type(a) is type(b) and a == b


@pytest.mark.parametrize(("key", "texts"), [
    ("keep_checkpoints", BOOLS),  # bool
    ("batch_size", INTEGERS),  # int
    ("lr", FLOATS),  # float
    ("optimizer", ["adam", "rmsprop"]),  # str
    ("val_every_steps", ANY),  # default None: JSON, else the text
    ("ema_decay", ANY),
])
def test_training_options_read_every_spelling_as_run_param_does(key, texts):
    default = option_defaults()[key]
    for text in texts:
        got = train_option_values({key: text})[key]
        assert _same(got, _as_param(text, default)), (key, text, got)


@pytest.mark.parametrize(("key", "texts"), [
    ("gyro_residual", BOOLS), ("imu_hidden", INTEGERS), ("align_gain", FLOATS),
    ("gyro_align", ["gravity"]), ("head_scale", LISTS), ("input_hw", INT_LISTS),
])
def test_model_options_read_every_spelling_as_run_param_does(key, texts):
    from vio_bench.learned.option_values import model_defaults

    default = model_defaults()[key]
    for text in texts:
        got = model_option_values({key: text})[key]
        assert _same(got, _as_param(text, default)), (key, text, got)


def test_flow_options_read_by_the_grammar_too():
    assert flow_option_values({"n_pairs": "1e3", "lr": "1e-3", "duration_s": "4"}) == {
        "n_pairs": 1000, "lr": 1e-3, "duration_s": 4.0}
    with pytest.raises(ConfigError, match="unknown flow option 'window'"):
        flow_option_values({"window": "8"})


def test_unknown_keys_are_one_line_listing_the_known_ones():
    with pytest.raises(ConfigError) as exc:
        train_option_values({"bogus": "1"}, "--option")
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("--option: unknown training option 'bogus'")
    assert "batch_size" in msg and "keep_checkpoints" in msg
    with pytest.raises(ConfigError, match="unknown model option 'far_frame_gap'"):
        model_option_values({"far_frame_gap": "8"})
    with pytest.raises(ConfigError, match="cannot read 'maybe' as a boolean"):
        train_option_values({"keep_checkpoints": "maybe"})
    with pytest.raises(ConfigError, match="'loss' is not set here; use --loss"):
        train_option_values({"loss": "f2f"}, set_elsewhere=FLAG_FIELDS)


def test_optional_options_are_type_checked_and_integral_floats_are_integers():
    assert TrainOptions(val_every_steps=1e3, steps=2.0).val_every_steps == 1000
    with pytest.raises(ConfigError, match="val_every_steps: expected an integer"):
        TrainOptions(val_every_steps=[1, 2])
    with pytest.raises(ConfigError, match="ema_decay: expected a number"):
        TrainOptions(ema_decay="fast")
    with pytest.raises(ConfigError, match="init_weights: expected a file path"):
        TrainOptions(init_weights=3)


runner = CliRunner()


def _train(*args: str):
    return runner.invoke(cli.app, ["train", *args], env={"COLUMNS": "200"})


def test_the_train_command_takes_yes_for_a_bool_and_refuses_bad_keys(tmp_path):
    tiny = ["vinet", "--preset", "tiny", "--steps", "2", "--train-sequences", "1",
            "--val-sequences", "1", "--train-duration", "2", "--val-duration", "2",
            "--option", "batch_size=1", "--option", "window=8", "--option", "threads=1",
            "--option", "val_every_steps=1"]
    ok = _train(*tiny, "--out", str(tmp_path / "a"), "--option", "keep_checkpoints=yes")
    assert ok.exit_code == 0, ok.output
    assert sorted(p.name for p in (tmp_path / "a").glob("vinet-step*.pt")) == [
        "vinet-step1.pt", "vinet-step2.pt"]
    for extra, message in ((["--option", "bogus=1"], "unknown training option 'bogus'"),
                           (["--option", "loss=f2f"], "use --loss"),
                           (["--model", "far_gain=2"], "unknown model option 'far_gain'"),
                           (["--option", "keep_checkpoints=maybe"], "as a boolean")):
        bad = _train(*tiny, "--out", str(tmp_path / "b"), *extra)
        assert bad.exit_code == 2 and message in bad.output, bad.output


def test_the_train_command_lists_its_choices_and_budget_defaults():
    from vio_bench.learned.config import PRESETS
    from vio_bench.learned.losses import LOSS_MODES
    from vio_bench.learned.stage import DEFAULT_MINUTES, TRAIN_KINDS

    assert {m.value for m in cli.TrainKind} == set(TRAIN_KINDS) == set(DEFAULT_MINUTES)
    assert {m.value for m in cli.ModelPreset} == set(PRESETS)
    assert {m.value for m in cli.TrainLoss} == set(LOSS_MODES)
    result = _train("--help")
    text = " ".join(result.output.replace("│", " ").split())
    for shown in ("vinet|vnet|flow", "small|paper|tiny", "joint|f2f|se3",
                  "40 for vinet/vnet, none with --steps; 15 for flow"):
        assert shown in text, shown
    assert _train("sgd").exit_code == 2


def test_the_train_command_refuses_flags_that_do_not_apply(tmp_path):
    flow = _train("flow", "--preset", "tiny", "--steps", "3", "--out", str(tmp_path))
    assert flow.exit_code == 2 and "a flow stage does not take steps" in flow.output
    both = _train("vinet", "--recipe", "vnet", "--out", str(tmp_path))
    assert both.exit_code == 2 and "drop KIND" in both.output
    neither = _train("--out", str(tmp_path))
    assert neither.exit_code == 2 and "give KIND" in neither.output


def test_the_train_command_runs_a_recipe_and_resumes(tmp_path, tiny_recipe):
    path = tmp_path / "tiny.toml"
    path.write_text(tiny_recipe, encoding="utf-8")
    out = tmp_path / "run"
    first = _train("--recipe", str(path), "--out", str(out))
    assert first.exit_code == 0, first.output
    assert "stage one: done" in first.output and "stage two: done" in first.output
    again = _train("--recipe", str(path), "--out", str(out))
    assert again.exit_code == 0 and again.output.count(": skipped") == 2, again.output
    assert f"recipe done: {out / 'two' / 'vinet-last.pt'}" in again.output
