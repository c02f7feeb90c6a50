"""Training recipes: the shipped ones parse and agree with the cards; a run resumes."""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from vio_bench.core.errors import ConfigError
from vio_bench.learned import recipe as recipe_mod
from vio_bench.learned.estimator import CHECKPOINT_DIR
from vio_bench.learned.recipe import (
    RECIPE_DIR,
    STAGE_RECORD,
    read_recipe,
    run_recipe,
    shipped_recipes,
)
from vio_bench.learned.stage import LATER_FIELDS

CURVES = Path(__file__).resolve().parents[2] / "benchmarks" / "training-curves" / "shipped"
SHIPPED = {"vinet": "vinet", "vinet-aug": "vinet-aug", "vnet": "vnet",  # recipe -> checkpoint
           "vinet-kitti": "vinet-kitti", "vnet-kitti": "vnet-kitti"}
# a street recipe -> the room model it starts from (vinet-stage11: vinet's stage 11, the vinet
# shipped when the street models were trained)
STREETS = {"vinet-kitti": "vinet-stage11", "vnet-kitti": "vnet"}


def test_every_shipped_checkpoint_has_a_recipe_and_every_recipe_parses():
    assert set(shipped_recipes()) == {*SHIPPED, "flow-small"}
    for name in shipped_recipes():
        rec = read_recipe(RECIPE_DIR / f"{name}.toml")  # all keys known, types right
        assert rec.description and rec.stages
        if name in STREETS:  # from a shipped room model, which its own recipe makes
            assert rec.stages[0].init_weights == f"../checkpoints/{STREETS[name]}.pt"
            assert rec.stages[0].dataset == "synthetic:kitti-like"
        else:
            assert [s.kind for s in rec.stages[:1]] == ["flow"]


def test_vinet_stage11_is_the_vinet_recipes_stage_11():
    """The street recipes start from vinet-stage11.pt: it must be what vinet.toml's stage 11
    makes (its card: that stage's length and training split; its hash: the file's)."""
    from vio_bench.learned.checkpoint import file_sha256

    card = json.loads((CHECKPOINT_DIR / "vinet-stage11.json").read_text())
    stage = {s.name: s for s in read_recipe("vinet").stages}["stage11"]
    assert file_sha256(CHECKPOINT_DIR / "vinet-stage11.pt") == card["weights_sha256"]
    assert card["progress"]["step"] == stage.steps
    assert len(card["data"]["train"]) == stage.train_sequences
    assert card["model"]["kind"] == "vinet" and not card["model"].get("far_gap")


def test_shared_stages_are_written_the_same_in_every_recipe():
    flow = read_recipe("flow-small").stages[0]
    stages = {name: read_recipe(name).stages for name in SHIPPED if name not in STREETS}
    for name, st in stages.items():
        assert st[0] == flow, name
    assert stages["vinet-aug"][1] == stages["vinet"][1]  # stage 1 is shared


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_the_last_stage_of_each_recipe_matches_its_shipped_card(name):
    last = read_recipe(name).stages[-1]
    card = json.loads((CHECKPOINT_DIR / f"{SHIPPED[name]}.json").read_text())
    training, data = card["training"], card["data"]
    assert last.kind == card["kind"] and last.preset == card["preset"]
    assert last.seed == card["seed"] and last.loss == training["loss"]
    assert last.stem == card["name"]
    assert len(data["train"]) == last.train_sequences and len(data["val"]) == last.val_sequences
    assert (data["train_duration_s"], data["val_duration_s"]) == (last.train_duration,
                                                                 last.val_duration)
    assert training["augment"] == last.augment
    assert data["dataset"] == last.dataset and data.get("mix", []) == list(last.mix)
    for key, value in last.options.items():
        assert training.get(key, value) == value, key
    for key in ("optimizer", "ratio_start", "beta", "ema_decay", "imu_bias", "threads",
                "val_every_steps"):
        assert last.options.get(key, _option_default(key)) == training.get(
            key, _option_default(key)), key
    for key, value in last.model.items():
        assert card["model"][key] == value, key
    # the run's length and the carried checkpoint are the shipped run's (its curve)
    with open(CURVES / card["curves"]) as f:
        rows = [r for r in csv.DictReader(f) if int(r["step"]) > 0]
    assert last.steps == training.get("steps") or training.get("steps") is None
    assert last.steps == int(rows[-1]["step"])
    kept = card["progress"]["step"]
    if last.carry == "last":
        assert kept == last.steps
    elif last.carry == "best":
        assert kept == int(min(rows, key=lambda r: float(r["val_ate_m"]))["step"])
    else:
        assert kept == int(last.carry.removeprefix("step"))
    alone = name in STREETS and len(read_recipe(name).stages) == 1
    start = f"../checkpoints/{STREETS[name]}.pt" if alone else "previous"
    assert (last.init_weights or last.init_encoder) == start


# the iteration each shipped stage's weights were kept at, as its card recorded it
KEPT = [("vinet", "stage1", "vinet-stage1", 1700), ("vinet", "stage2", "vinet-stage2", 1776),
        ("vinet", "stage3", "vinet-stage3", 1136), ("vinet", "stage4", "vinet-stage4", 800),
        ("vinet", "stage5", "vinet-stage5", 888), ("vinet", "stage7", "vinet-stage7", 900),
        ("vinet", "stage9", "vinet-stage9", 900), ("vinet", "stage10", "vinet-stage10", 900),
        ("vinet", "stage11", "vinet-stage11", 900), ("vinet", "stage12", "vinet-stage12", 600),
        ("vinet", "stage13", "vinet", 1200),
        ("vinet-aug", "stage2-aug", "vinet-aug-stage2", 2000),
        ("vinet-aug", "stage3-aug", "vinet-aug", 2700), ("vnet", "vnet", "vnet", 500),
        ("vinet-kitti", "kitti", "vinet-kitti-stage1", 800),
        ("vinet-kitti", "kitti2", "vinet-kitti-stage2", 1200),
        ("vinet-kitti", "kitti3", "vinet-kitti-stage3", 1000),
        ("vinet-kitti", "mixed", "vinet-kitti-stage4", 2400),
        ("vinet-kitti", "mixed2", "vinet-kitti", 432),
        ("vnet-kitti", "kitti", "vnet-kitti-stage1", 800),
        ("vnet-kitti", "kitti2", "vnet-kitti-stage2", 1200),
        ("vnet-kitti", "kitti3", "vnet-kitti-stage3", 100),
        ("vnet-kitti", "mixed", "vnet-kitti-stage4", 2400),
        ("vnet-kitti", "mixed2", "vnet-kitti", 864)]


@pytest.mark.parametrize(("name", "stage", "curve", "kept"), KEPT)
def test_each_stage_runs_as_long_as_its_shipped_curve_and_carries_its_kept_step(name, stage,
                                                                               curve, kept):
    st = {s.name: s for s in read_recipe(name).stages}[stage]
    with open(CURVES / f"{curve}-curves.csv") as f:
        rows = [r for r in csv.DictReader(f) if int(r["step"]) > 0]
    assert st.steps == int(rows[-1]["step"])
    if st.carry == "best":
        assert int(min(rows, key=lambda r: float(r["val_ate_m"]))["step"]) == kept
    elif st.carry == "last":
        assert st.steps == kept
    else:
        assert int(st.carry.removeprefix("step")) == kept


def _option_default(key: str):
    from vio_bench.learned.train_options import option_defaults

    return option_defaults()[key]


def _write(path, text: str):
    path.write_text(text, encoding="utf-8")
    return path




def _state(path):
    return torch.load(path, weights_only=True)


def _same(a, b) -> bool:
    sa, sb = _state(a), _state(b)
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def test_a_two_stage_recipe_runs_and_resumes_after_its_first_stage(tmp_path, monkeypatch,
                                                                   tiny_recipe):
    rec = read_recipe(_write(tmp_path / "tiny.toml", tiny_recipe))
    out = tmp_path / "run"
    first = run_recipe(rec, out)
    assert [o.name for o in first] == ["one", "two"] and not any(o.skipped for o in first)
    assert first[-1].carried == out / "two" / "vinet-last.pt"
    card = json.loads((out / "two" / "vinet-last.json").read_text())
    assert card["training"]["init_weights"] == "vinet.pt"  # stage one's best
    assert card["recipe"] == {"file": "tiny.toml", "stage": "two"}
    assert json.loads((out / "one" / STAGE_RECORD).read_text())["carried"] == "vinet.pt"
    kept = tmp_path / "kept.pt"
    kept.write_bytes(first[-1].carried.read_bytes())

    # killed during stage two: its record is gone, its checkpoints may be there
    (out / "two" / STAGE_RECORD).unlink()
    trained = []
    real = recipe_mod.train_stage
    monkeypatch.setattr(recipe_mod, "train_stage",
                        lambda stage, *a, **kw: trained.append(stage.name) or real(stage, *a, **kw))
    again = run_recipe(rec, out)
    assert trained == ["two"] and [o.skipped for o in again] == [True, False]
    assert _same(again[-1].carried, kept)  # the same run from the same start

    # a stale checkpoint of an unfinished run is not carried on: the rerun writes its own
    (out / "two" / STAGE_RECORD).unlink()
    stale = out / "two" / "vinet-step999.pt"
    stale.write_bytes(b"left over")
    run_recipe(rec, out)
    assert not stale.exists()

    # finished: nothing runs
    trained.clear()
    assert [o.skipped for o in run_recipe(rec, out)] == [True, True] and trained == []

    # stage one's outputs deleted: it runs again, and stage two (same start weights) does not
    for p in (out / "one").iterdir():
        p.unlink()
    trained.clear()
    assert [o.skipped for o in run_recipe(rec, out)] == [False, True]
    assert trained == ["one"]


def test_a_folder_made_by_other_settings_is_refused(tmp_path, tiny_recipe):
    path = _write(tmp_path / "a.toml", tiny_recipe)
    out = tmp_path / "run"
    one_stage = tiny_recipe.split("[[stage]]\nname = \"two\"")[0]
    run_recipe(read_recipe(_write(tmp_path / "one.toml", one_stage)), out)
    changed = one_stage.replace("steps = 4", "steps = 5")
    with pytest.raises(ConfigError, match="other settings .*steps"):
        run_recipe(read_recipe(_write(tmp_path / "b.toml", changed)), out)
    assert read_recipe(path).stages[0].steps == 4


@pytest.mark.parametrize(("edit", "message"), [
    (("steps = 4", "steps = \"four\""), "steps: expected an integer"),
    (("steps = 4", "stepz = 4"), "unknown key.*stepz"),
    (("keep_checkpoints = \"yes\"", "keep_checkpoint = true"), "unknown training option"),
    (("keep_checkpoints = \"yes\"", "keep_checkpoints = \"maybe\""), "keep_checkpoints"),
    (("threads = 1, val_every", "loss = \"f2f\", val_every"), "'loss' is not set here"),
    (("carry = \"best\"", "carry = \"step2\"\ninit_weights = \"previous\""),
     "no previous stage"),
    (("carry = \"last\"", "carry = \"step2\""), "needs the option keep_checkpoints"),
    (("carry = \"last\"", "carry = \"worst\""), "expected best, last or stepN"),
    (("name = \"two\"", "name = \"one\""), "a second stage of that name"),
    (("kind = \"vinet\"\npreset", "kind = \"flow\"\npreset"), "flow stage does not take"),
    (("carry = \"best\"", "carry = \"best\"\nmix = [\"\"]"), "'mix' must be a list"),
    (("carry = \"best\"", "carry = \"best\"\nmix = [1]"), "'mix' must be a list"),
    (("carry = \"best\"", "carry = \"best\"\ntrain_names = [1]"), "must be a list of sequence"),
    (("carry = \"best\"", "carry = \"best\"\nmix = [\"euroc:/data\"]"),
     "give the training and validation sequence names"),
    (("carry = \"best\"", "carry = \"best\"\nmix = [\"euroc:/data\"]\ntrain_names = \"a\""
      "\nval_names = \"b\""), "mix synthetic datasets with synthetic ones"),
    (("carry = \"best\"", "carry = \"best\"\nmix = [\"synthetic:kitti-like/train\"]"),
     "give no split"),
    (("carry = \"best\"", "carry = \"best\"\nmix = [\"synthetic:euroc-like\"]"),
     "given more than once"),
    (("preset = \"tiny\"", "preset = \"huge\""), "unknown model preset"),
    (("carry = \"best\"", "carry = \"step8\""), "lies past the stage's 4 steps"),
    (("carry = \"best\"", "carry = \"best\"\nfile_name = \"../elsewhere\""),
     "must be a plain file stem"),
])
def test_recipe_errors_name_the_stage_and_the_problem(tmp_path, tiny_recipe, edit, message):
    old, new = edit
    assert old in tiny_recipe
    path = _write(tmp_path / "bad.toml", tiny_recipe.replace(old, new, 1))
    with pytest.raises(ConfigError, match=message):
        read_recipe(path)


def test_a_stage_record_leaves_out_the_later_fields_while_empty(tmp_path, tiny_recipe):
    stage = read_recipe(_write(tmp_path / "r.toml", tiny_recipe)).stages[0]
    record = stage.to_dict()
    assert not set(LATER_FIELDS) & set(record)  # a record from before them still matches
    mixed = replace(stage, mix=("synthetic:kitti-like,traffic=1",), train_names=("a",))
    assert mixed.to_dict()["mix"] == ["synthetic:kitti-like,traffic=1"]
    assert mixed.to_dict()["train_names"] == ["a"] and "val_names" not in mixed.to_dict()


def test_recipe_file_errors(tmp_path, tiny_recipe):
    with pytest.raises(ConfigError, match="not valid TOML"):
        read_recipe(_write(tmp_path / "x.toml", "[[stage]\n"))
    with pytest.raises(ConfigError, match=r"one or more \[\[stage\]\]"):
        read_recipe(_write(tmp_path / "y.toml", "description = 'none'\n"))
    with pytest.raises(ConfigError, match=r"stage 1: expected a \[\[stage\]\] table"):
        read_recipe(_write(tmp_path / "w.toml", "stage = [1, 2]\n"))
    shipped = "shipped: flow-small, vinet, vinet-aug, vinet-kitti, vnet, vnet-kitti"
    with pytest.raises(ConfigError, match=shipped):
        read_recipe(tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match="start file not found"):
        run_recipe(read_recipe(_write(tmp_path / "z.toml", tiny_recipe.replace(
            'name = "one"', 'name = "one"\ninit_weights = "nowhere.pt"'))), tmp_path / "o")


class _Stop(Exception):
    """Stands in for the end of a session."""


def test_a_stage_stopped_part_way_continues_from_its_last_validation(tmp_path, monkeypatch,
                                                                     tiny_recipe):
    from vio_bench.learned import train_loop

    rec = read_recipe(_write(tmp_path / "tiny.toml", tiny_recipe))
    run_recipe(rec, tmp_path / "whole")
    out = tmp_path / "run"
    real, calls = train_loop.train_step, {"n": 0}

    def step(*args, **kwargs):
        if calls["n"] == 3:  # stage one validated at step 2 and is in its fourth step
            raise _Stop
        calls["n"] += 1
        return real(*args, **kwargs)

    with monkeypatch.context() as m:
        m.setattr(train_loop, "train_step", step)
        with pytest.raises(_Stop):
            run_recipe(rec, out)
    assert (out / "one" / "vinet-resume.pt").is_file()
    again = run_recipe(rec, out)
    assert json.loads((out / "one" / "vinet-last.json").read_text())["resumed_at_steps"] == [2]
    for name in ("one/vinet.pt", "one/vinet-step4.pt", "two/vinet-last.pt"):
        assert _same(out / name, tmp_path / "whole" / name), name
    assert again[-1].carried == out / "two" / "vinet-last.pt"
