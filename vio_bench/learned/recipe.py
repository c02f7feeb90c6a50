"""Training recipes: the stages of a checkpoint in one TOML file, run in order and resumable.

``vio-bench train --recipe FILE --out DIR`` reads ``FILE`` (``tomllib``)::

    description = "what the recipe makes"

    [[stage]]
    name = "flow"               # the stage's folder: DIR/flow/
    kind = "flow"
    epochs = 52

    [[stage]]
    name = "stage1"
    kind = "vinet"
    init_encoder = "previous"   # the previous stage's carried checkpoint
    steps = 1877
    train_sequences = 96
    carry = "best"              # or "last", or "stepN"
    options = { optimizer = "adam", val_every_steps = 100 }
    model = { gyro_align = "gravity" }

A stage holds exactly what one ``vio-bench train`` call takes
(:class:`~vio_bench.learned.stage.Stage`): its flags as keys (``--train-sequences`` as
``train_sequences``, ``--name`` as ``file_name``), ``--option`` as the ``options`` table and
``--model`` as the ``model`` table; values convert by the one ``KEY=VALUE`` grammar. A start
file other than ``previous`` is a path relative to the recipe's folder.

Each stage runs into ``DIR/NAME/`` and, once it has finished, writes ``DIR/NAME/stage.json``
(the stage's settings, the SHA-256 of the file it started from and of its carried
checkpoint). A stage whose record, carried checkpoint and card are all there and agree is
skipped, so a run that was killed continues with the stage it was in; a ``vinet``/``vnet``
stage continues from its last validation (its saved state, :mod:`~vio_bench.learned.resume`)
when that has the stage's settings. A stage whose start
file changed (the previous stage ran again) runs again. A folder made from other settings is
refused, not overwritten.

The shipped checkpoints' recipes are in ``vio_bench/learned/recipes/`` (:data:`RECIPE_DIR`);
``--recipe NAME`` finds them by name.
"""

from __future__ import annotations

import json
import logging
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vio_bench.core.errors import ConfigError
from vio_bench.learned.checkpoint import atomic_write, card_path, file_sha256
from vio_bench.learned.resume import resume_path
from vio_bench.learned.stage import PREVIOUS, Stage, make_stage, train_stage

log = logging.getLogger(__name__)

RECIPE_DIR = Path(__file__).resolve().parent / "recipes"
#: The file a finished stage writes into its folder.
STAGE_RECORD = "stage.json"
RECORD_FORMAT = 1
_TOP_KEYS = ("description", "stage")


@dataclass(frozen=True)
class Recipe:
    """A recipe file, read and checked.

    Attributes:
        path: the file.
        description: its ``description`` (``""`` when it has none).
        stages: the stages in order.
    """

    path: Path
    description: str
    stages: tuple[Stage, ...]


@dataclass(frozen=True)
class StageOutcome:
    """What one stage of a recipe run did.

    Attributes:
        name: the stage.
        skipped: ``True`` if it had finished in an earlier run.
        carried: its carried checkpoint.
        summary: one line on its result.
    """

    name: str
    skipped: bool
    carried: Path
    summary: str


def shipped_recipes() -> list[str]:
    """Names of the recipes in :data:`RECIPE_DIR`."""
    return sorted(p.stem for p in RECIPE_DIR.glob("*.toml"))


def recipe_path(given: str | Path) -> Path:
    """The recipe file ``given`` names: a path, or the name of a shipped recipe (``vinet``).

    Raises:
        ConfigError: neither exists.
    """
    path = Path(given)
    if path.is_file():
        return path
    shipped = RECIPE_DIR / f"{given}.toml"
    if shipped.is_file():
        return shipped
    raise ConfigError(f"recipe '{given}': no such file, and no shipped recipe of that name "
                      f"(shipped: {', '.join(shipped_recipes())})")


def read_recipe(given: str | Path) -> Recipe:
    """Read and check a recipe (see the module docstring) without running it.

    Raises:
        ConfigError: not TOML, an unknown key, a value of the wrong type, a stage that
            cannot run as written (its options, model, budget or start).
    """
    path = recipe_path(given)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"recipe {path}: not valid TOML ({exc})") from None
    unknown = set(doc) - set(_TOP_KEYS)
    if unknown:
        raise ConfigError(f"recipe {path}: unknown key(s) {', '.join(sorted(unknown))} "
                          f"(known: {', '.join(_TOP_KEYS)})")
    tables = doc.get("stage")
    if not isinstance(tables, list) or not tables:
        raise ConfigError(f"recipe {path}: expected one or more [[stage]] tables")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"recipe {path}: description must be text")
    stages: list[Stage] = []
    for i, table in enumerate(tables, 1):
        where = f"recipe {path.name}, stage {i}"
        if not isinstance(table, dict):
            raise ConfigError(f"{where}: expected a [[stage]] table, got {table!r}")
        if not isinstance(table.get("name"), str) or not table["name"]:
            raise ConfigError(f"{where}: give the stage a name (its folder)")
        where = f"{where} ('{table['name']}')"
        stage = make_stage(table, where)
        if stage.name in {s.name for s in stages}:
            raise ConfigError(f"{where}: a second stage of that name")
        if not stages and PREVIOUS in (stage.init_encoder, stage.init_weights):
            raise ConfigError(f"{where}: the first stage has no previous stage to start from")
        stages.append(stage)
    return Recipe(path, description, tuple(stages))


def run_recipe(recipe: Recipe, out: Path | str,
               on_stage: Callable[[StageOutcome], None] | None = None) -> list[StageOutcome]:
    """Run the stages of ``recipe`` in order into ``out/NAME/``, skipping finished ones.

    Args:
        recipe: from :func:`read_recipe`.
        out: the run's folder.
        on_stage: called with each stage's outcome as it ends.

    Returns:
        every stage's outcome; the last one's ``carried`` is the recipe's result.

    Raises:
        ConfigError: a start file that is missing, a folder made from other settings, a
            ``stepN`` checkpoint that the run did not write.
    """
    out = Path(out)
    outcomes: list[StageOutcome] = []
    previous: Path | None = None
    for stage in recipe.stages:
        folder = out / stage.name
        starts = {key: _start_file(getattr(stage, key), previous, recipe.path)
                  for key in ("init_encoder", "init_weights")}
        start = starts["init_encoder"] or starts["init_weights"]
        start_sha = file_sha256(start) if start else None
        carried = stage.carried_file(folder)
        if _finished(folder, stage, start_sha, carried):
            outcome = StageOutcome(stage.name, True, carried, "finished in an earlier run")
        else:
            (folder / STAGE_RECORD).unlink(missing_ok=True)
            # a stage stopped part-way continues from its saved state when that has the
            # stage's settings (its start file's hash included); otherwise no stale
            # checkpoint may pass for this run's
            saved = stage.kind != "flow" and resume_path(folder, stage.stem).is_file()
            if not saved:
                _remove_outputs(folder, stage)
            log.info("stage %s: training into %s", stage.name, folder)
            card = {"recipe": {"file": recipe.path.name, "stage": stage.name}}
            result = train_stage(stage, folder, extra_card=card,
                                 resume="auto" if saved else "no",
                                 **{k: str(v) for k, v in starts.items() if v})
            if not carried.is_file():
                raise ConfigError(f"stage '{stage.name}': the run wrote no {carried.name} "
                                  f"(carry = '{stage.carry}'; see {folder})")
            _write_record(folder, stage, start_sha, carried)
            outcome = StageOutcome(stage.name, False, carried, _summary(result))
        outcomes.append(outcome)
        if on_stage is not None:
            on_stage(outcome)
        previous = carried
    return outcomes


def _remove_outputs(folder: Path, stage: Stage) -> None:
    """Delete what an earlier, unfinished or outdated run of ``stage`` left in ``folder``:
    its checkpoints and cards (``STEM.pt``, ``STEM-last.pt``, ``STEM-stepN.pt`` and their
    ``.json``), so that only files this run writes can be carried on."""
    if not folder.is_dir():
        return
    for pattern in (f"{stage.stem}.pt", f"{stage.stem}.json", f"{stage.stem}-*.pt",
                    f"{stage.stem}-*.json"):
        for path in folder.glob(pattern):
            path.unlink(missing_ok=True)


def _start_file(value: str | None, previous: Path | None, recipe: Path) -> Path | None:
    if not value:
        return None
    path = previous if value == PREVIOUS else Path(value)
    if value != PREVIOUS and not path.is_absolute():
        path = recipe.parent / path
    if path is None or not path.is_file():
        raise ConfigError(f"recipe {recipe.name}: start file not found: {path}")
    return path


def _as_json(stage: Stage) -> dict[str, Any]:
    return json.loads(json.dumps(stage.to_dict()))


def _finished(folder: Path, stage: Stage, start_sha: str | None, carried: Path) -> bool:
    """Whether ``folder`` holds ``stage`` finished from the start file ``start_sha``.

    Raises:
        ConfigError: the folder's record is of a stage with other settings.
    """
    path = folder / STAGE_RECORD
    if not path.is_file():
        return False
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return False
    made = record.get("stage", {})
    want = _as_json(stage)
    if made != want:
        differ = sorted(k for k in set(made) | set(want) if made.get(k) != want.get(k))
        raise ConfigError(f"{folder} holds a stage made with other settings (they differ in "
                          f"{', '.join(differ)}); remove the folder or use another --out")
    if record.get("start_sha256") != start_sha:
        log.info("stage %s: its start file changed since it ran; it runs again", stage.name)
        return False
    if not (carried.is_file() and card_path(carried).is_file()):
        return False
    sha = file_sha256(carried)
    try:
        card = json.loads(card_path(carried).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return False
    return record.get("carried_sha256") == sha == card.get("weights_sha256")


def _write_record(folder: Path, stage: Stage, start_sha: str | None, carried: Path) -> None:
    record = {"format": RECORD_FORMAT, "stage": _as_json(stage), "start_sha256": start_sha,
              "carried": carried.name, "carried_sha256": file_sha256(carried)}
    text = json.dumps(record, indent=2, sort_keys=True)
    atomic_write(folder / STAGE_RECORD, lambda f: f.write(text.encode("utf-8")))


def _summary(result) -> str:
    if hasattr(result, "best_val_epe_px"):
        return f"validation EPE {result.best_val_epe_px:.3f} px, {result.steps} iterations"
    return (f"best validation ATE {result.best_val_ate_m:.3f} m, {result.steps} iterations, "
            f"{result.elapsed_s / 60:.1f} min")
