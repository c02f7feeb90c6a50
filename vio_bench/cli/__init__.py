"""The ``vio-bench`` command line: parse arguments, call one library function, print.

Heavy modules (numpy, the runner, estimators, Dask) are imported inside the commands, so
``vio-bench --help`` starts instantly. A :class:`~vio_bench.core.errors.VioBenchError` (bad
input) is printed as one ``error:`` line and exits with status 2, without a traceback.

Exit status (:data:`EXIT_CODES_HELP`, also in ``docs/cli.md``): 0 done (failed estimator runs
are results), 1 some job's input failed (``run``) or a folder has errors (``data check``),
2 bad usage or bad input, 130 interrupted.

Options with a fixed set of values are ``StrEnum`` choices (:mod:`vio_bench.cli.choices`);
what the commands print is shaped in :mod:`vio_bench.cli.output`.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

from vio_bench.cli.choices import (
    AlignChoice,
    DeltaUnitChoice,
    ExportFormat,
    MakeKind,
    ModelPreset,
    OutputFormat,
    SyntheticPreset,
    TableFormat,
    TableKind,
    TrainKind,
    TrainLoss,
)
from vio_bench.cli.output import (
    ProgressPrinter,
    elsewhere_note,
    estimator_info,
    json_text,
    run_summary_line,
)

# Defaults repeated here (not imported) to keep start-up light; tests check they match
# vio_bench.runner.DEFAULT_DATASET / DEFAULT_RESULTS / DEFAULT_TIMEOUT_S.
DEFAULT_DATASET = "synthetic:euroc-like"
DEFAULT_RESULTS = Path("vio-bench-results")
DEFAULT_TIMEOUT_S = 3600.0
EXIT_OK = 0
EXIT_INPUT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130

EXIT_CODES_HELP = (
    "Exit status:\n\n"
    f"{EXIT_OK}: done. A run whose estimators failed on some jobs is done: failures are "
    "results.\n\n"
    f"{EXIT_INPUT_FAILED}: run: some job's input failed (fix it and run again). data check: "
    "the folder has errors.\n\n"
    f"{EXIT_BAD_INPUT}: bad usage or bad input; the message says what is wrong. run: also "
    "when the results folder cannot be written (a full disk).\n\n"
    f"{EXIT_INTERRUPTED}: interrupted (Ctrl-C). A run resumes when started again."
)


app = typer.Typer(
    name="vio-bench",
    help="Benchmark visual-inertial odometry under calibration and synchronisation "
    "perturbations.",
    epilog=EXIT_CODES_HELP,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
data_app = typer.Typer(help="Make and inspect datasets.", no_args_is_help=True,
                       epilog=EXIT_CODES_HELP)
app.add_typer(data_app, name="data")


def _print_version(value: bool) -> None:
    if value:
        from importlib.metadata import version

        typer.echo(f"vio-bench {version('vio-bench')}")
        raise typer.Exit(EXIT_OK)


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", callback=_print_version,
                                          is_eager=True,
                                          help="Print the installed version and exit.")]
    = False,
) -> None:
    """Benchmark visual-inertial odometry under calibration and synchronisation perturbations."""


@contextmanager
def _bad_input() -> Iterator[None]:
    """Turn the library's input errors into one line on stderr and exit status 2."""
    from vio_bench.core.errors import VioBenchError

    try:
        yield
    except VioBenchError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT) from None


def _setup_logging(verbose: bool) -> None:
    from rich.logging import RichHandler

    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING,
        format="%(message)s",
        handlers=[RichHandler(show_time=False, show_path=False, markup=False)],
    )


def _names(text: str | None) -> list[str] | None:
    if text is None:
        return None
    names = [s.strip() for s in text.split(",") if s.strip()]
    return names or None


@app.command()
def run(
    dataset: Annotated[str, typer.Option(help="Dataset spec NAME[:ARG], e.g. "
                                         "synthetic:euroc-like or euroc:/data/euroc.")]
    = DEFAULT_DATASET,
    sequences: Annotated[str | None, typer.Option(help="Comma-separated sequence names.",
                                                  show_default="all of the dataset")] = None,
    estimators: Annotated[str | None, typer.Option(
        help="Comma-separated estimator names (see vio-bench estimators).",
        show_default="every registered one that runs by default")] = None,
    perturb: Annotated[str | None, typer.Option(help="Fixed perturbation, e.g. rot=10deg,dt=5ms"
                                                " (combined with every sweep value).",
                                                show_default="none")] = None,
    sweep: Annotated[list[str] | None, typer.Option(
        help="KEY=V1,V2,..UNIT, e.g. rot=0,5,10,15deg. Repeat for a grid (cartesian "
        "product); run again into the same results for separate sweeps.",
        show_default="none")] = None,
    seeds: Annotated[int, typer.Option(help="Seeds 0..N-1 per setting.", min=1)] = 1,
    seed_list: Annotated[str | None, typer.Option(help="Explicit seeds, e.g. 0,3,7 "
                                                  "(instead of --seeds).",
                                                  show_default="from --seeds")] = None,
    jobs: Annotated[int | None, typer.Option(help="Concurrent jobs.", min=1,
                                             show_default="CPU cores")] = None,
    executor: Annotated[str, typer.Option(help="local, dask (a local cluster) or "
                                          "dask://HOST:PORT.")] = "local",
    results: Annotated[Path, typer.Option(help="Results folder.")] = DEFAULT_RESULTS,
    timeout: Annotated[float, typer.Option(help="Per-job time-out in seconds.")]
    = DEFAULT_TIMEOUT_S,
    param: Annotated[list[str] | None, typer.Option(
        help="Estimator parameter EST.KEY=VALUE (or KEY=VALUE for every estimator that has "
        "it); repeatable.", show_default="the estimators' defaults")] = None,
    rerun_failed: Annotated[bool, typer.Option(help="Run failed jobs again.")] = False,
    keep_stale: Annotated[bool, typer.Option(
        help="Keep stored rows made by another version of an estimator (or other weights of "
        "a learned one), on other simulated data, or by another version of the metric or "
        "perturbation code instead of running those jobs again (or, for a metric change "
        "alone, evaluating their trajectories again).")] = False,
    diverge_fraction: Annotated[float, typer.Option(
        help="Divergence: failed when ate_posyaw > max(F x path length, --diverge-floor).")]
    = 0.1,
    diverge_floor: Annotated[float, typer.Option(help="Divergence floor in metres.")] = 10.0,
    frame_cache: Annotated[bool, typer.Option(
        help="Render each simulated sequence's frames once into the on-disk cache before the "
        "jobs run (instead of in every job).")] = True,
    max_memory: Annotated[str | None, typer.Option(
        help="Per-job memory limit, e.g. 4G or 512M (binary units), or none. A job whose "
        "processes use more resident memory is killed and fails with 'out of memory'.",
        show_default="90% of the machine's memory / the jobs at once")] = None,
    wait: Annotated[bool, typer.Option(
        "--wait", help="Wait for the jobs another sweeper on the same results is running, "
        "instead of leaving them to it.", show_default="off")] = False,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Log more.",
                                          show_default="off")] = False,
) -> None:
    """Run estimators x sequences x perturbations x seeds into the results store."""
    _setup_logging(verbose)
    with _bad_input():
        from vio_bench.core.errors import ConfigError
        from vio_bench.runner import run_sweep
        from vio_bench.runner.grid import parse_seed_list
        from vio_bench.runner.memory import parse_memory

        max_memory_mb = parse_memory(max_memory) if max_memory is not None else None
        if seed_list and seeds != 1:
            raise ConfigError(f"give either --seeds ({seeds}) or --seed-list ({seed_list}), "
                              "not both")
        seed_arg: int | list[int] = parse_seed_list(seed_list) if seed_list else seeds
        printer = ProgressPrinter()
        try:
            summary = run_sweep(
                dataset=dataset, sequences=_names(sequences), estimators=_names(estimators),
                perturb=perturb, sweeps=sweep or [], seeds=seed_arg, params=param or [],
                results=results, jobs=jobs, executor=executor, timeout_s=timeout,
                rerun_failed=rerun_failed, keep_stale=keep_stale,
                divergence_fraction=diverge_fraction,
                divergence_floor_m=diverge_floor, frame_cache=frame_cache,
                max_memory_mb=max_memory_mb, wait=wait, progress=printer,
            )
        except KeyboardInterrupt:
            printer.close()  # the bar first, then the message
            typer.echo("interrupted; run the same command again to resume", err=True)
            raise typer.Exit(EXIT_INTERRUPTED) from None
        finally:
            printer.close()
    typer.echo(run_summary_line(summary))
    if summary.n_elsewhere_running:
        typer.echo(elsewhere_note(summary))
    if summary.n_reevaluated:
        typer.echo(f"{summary.n_reevaluated} stored row(s) evaluated again from their "
                   "trajectories: the metric code changed since they were made")
    if summary.n_input_failed:
        typer.echo(
            f"{summary.n_input_failed} job(s) did not run: their input failed (the sequence "
            "did not load, a frame could not be read, the perturbation could not be made, or "
            "the estimator could not be created or refused a parameter; reasons above); fix it "
            "and run the same command again, they are retried", err=True)
        raise typer.Exit(1)


@app.command()
def table(
    kind: Annotated[TableKind, typer.Argument(
        help="The metric against camera-IMU rotation error (calibration), time offset "
        "(sync) or extrinsic translation error (translation); or the mean NEES per "
        "estimator and perturbation with its 95 % bounds (consistency); or the KITTI "
        "protocol's segment errors per estimator and length (kitti). --metric applies to "
        "the first three.")],
    results: Annotated[Path, typer.Option(help="Results folder or .sqlite file.")]
    = DEFAULT_RESULTS,
    format: Annotated[TableFormat, typer.Option("--format", "-f", help="Output format; "
                                                "csv-num has numeric mean/std/n columns.")]
    = TableFormat.MD,
    metric: Annotated[str, typer.Option(help="Metric key, e.g. ate_posyaw, ate_se3, "
                                        "are_posyaw_deg.")] = "ate_posyaw",
    dataset: Annotated[str | None, typer.Option(
        help="Only this dataset spec (needed when the store holds several).",
        show_default="the one dataset with runs for this table")] = None,
    precision: Annotated[int, typer.Option(help="Decimals.", min=0, max=9)] = 2,
    output: Annotated[Path | None, typer.Option("--output", "-o", help="Write to a file.",
                                                show_default="stdout")] = None,
    by_sequence: Annotated[bool, typer.Option(
        "--by-sequence", help="kitti: a row per sequence as well.")] = False,
) -> None:
    """Print a robustness table (mean ± std over seeds and sequences, FAILS), the
    consistency table or the KITTI table from the store."""
    with _bad_input():
        from vio_bench.core.errors import ConfigError
        from vio_bench.reports.tables import (
            build_consistency_table,
            build_kitti_table,
            build_table,
            render,
            render_consistency,
            render_kitti,
        )

        if by_sequence and kind is not TableKind.KITTI:
            raise ConfigError("--by-sequence is for the kitti table")
        if kind is TableKind.KITTI:
            text = render_kitti(build_kitti_table(results, dataset, by_sequence=by_sequence),
                                format.value, precision)
        elif kind is TableKind.CONSISTENCY:
            text = render_consistency(build_consistency_table(results, dataset),
                                      format.value, precision)
        else:
            text = render(build_table(results, kind.value, metric, dataset), format.value,
                          precision)
    if output is not None:
        output.write_text(text, encoding="utf-8")
        typer.echo(f"wrote {output}")
    else:
        typer.echo(text, nl=False)


@app.command(name="estimators")
def list_estimators(
    name: Annotated[str | None, typer.Option("--name", help="Show only this estimator.",
                                             show_default="all")] = None,
    format: Annotated[OutputFormat, typer.Option("--format", "-f", help="Output format.")]
    = OutputFormat.TEXT,
) -> None:
    """List the registered estimators: version, source, parameters with defaults and meaning."""
    with _bad_input():
        from vio_bench.core.errors import ConfigError
        from vio_bench.registry import default_estimators

        reg = default_estimators()
        if name is not None and name not in reg:
            raise ConfigError(f"unknown estimator '{name}'; known: "
                              f"{', '.join(reg.names()) or 'none'}")
        by_default = set(reg.default_names())
        info = [estimator_info(reg, n, n in by_default)
                for n in ([name] if name is not None else reg.names())]
    if format is OutputFormat.JSON:
        typer.echo(json_text(info))
        return
    if not info:
        typer.echo("no estimators registered")
    for e in info:
        if "error" in e:
            typer.echo(f"{e['name']}  (cannot load: {e['error']})")
            continue
        default = "" if e["run_by_default"] else "  (runs only when named)"
        typer.echo(f"{e['name']} {e['version']}  [{e['source']}]{default}")
        pairs = [(f"{k} = {v!r}", e["descriptions"].get(k, "")) for k, v in e["params"].items()]
        width = max((len(kv) for kv, d in pairs if d), default=0)
        for kv, desc in pairs:
            typer.echo(f"    {kv:<{width}}  {desc}" if desc else f"    {kv}")


@app.command(name="eval")
def eval_files(
    ref_arg: Annotated[Path | None, typer.Argument(
        metavar="REF", help="Reference trajectory (TUM, EuRoC csv, KITTI), or --ref.",
        show_default=False)] = None,
    est_arg: Annotated[Path | None, typer.Argument(
        metavar="EST", help="Estimated trajectory (TUM, EuRoC csv, KITTI), or --est.",
        show_default=False)] = None,
    ref: Annotated[Path | None, typer.Option("--ref", help="Reference trajectory, instead of "
                                             "REF.", show_default=False)] = None,
    est: Annotated[Path | None, typer.Option("--est", help="Estimated trajectory, instead of "
                                             "EST.", show_default=False)] = None,
    align: Annotated[AlignChoice, typer.Option(help="Alignment of the estimate.")]
    = AlignChoice.POSYAW,
    delta: Annotated[float | None, typer.Option(
        help="Also the RPE over consecutive pairs DELTA apart (evo_rpe --delta).",
        show_default="no delta RPE")] = None,
    delta_unit: Annotated[DeltaUnitChoice | None, typer.Option(
        help="Unit of --delta: frames or m of the estimate's path (evo_rpe --delta_unit f|m).",
        show_default="frames")] = None,
    format: Annotated[OutputFormat, typer.Option("--format", "-f", help="Output format; json "
                                                 "writes null for an undefined metric.")]
    = OutputFormat.TEXT,
) -> None:
    """Evaluate one estimated trajectory file against a reference file (vio-bench eval REF EST)."""
    ref_path, est_path = _eval_paths(ref_arg, est_arg, ref, est)
    if delta_unit is not None and delta is None:
        raise typer.BadParameter("--delta-unit needs --delta", param_hint="'--delta-unit'")
    if delta is not None and not delta > 0:
        raise typer.BadParameter(f"{delta:g}: expected a step > 0", param_hint="'--delta'")
    with _bad_input():
        from vio_bench.runner.trajio import evaluate_files

        unit = "meters" if delta_unit is DeltaUnitChoice.M else "frames"
        out = evaluate_files(ref_path, est_path, align.value, rpe_delta=delta,
                             rpe_delta_unit=unit)
    if format is OutputFormat.JSON:
        typer.echo(json_text(out))
        return
    r, e = out["reference"], out["estimate"]
    typer.echo(f"reference {r['path']} ({r['format']}, {r['poses']} poses)")
    typer.echo(f"estimate  {e['path']} ({e['format']}, {e['poses']} poses)")
    if e.get("pose_covariance"):
        typer.echo(f"pose covariances {e['pose_covariance']}")
    typer.echo(f"alignment {out['alignment']}")
    width = max(len(k) for k in out["metrics"])
    for k, v in out["metrics"].items():
        typer.echo(f"{k:<{width}}  {v:.6g}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    rpe = out.get("rpe_delta")
    if rpe is not None:
        typer.echo(f"RPE over delta = {rpe['delta']:g} {rpe['unit']} ({rpe['pairs']} pairs)")
        for key, label in (("trans_m", "translation, m"), ("rot_deg", "rotation, deg")):
            stats = "  ".join(f"{k} {v:.6g}" for k, v in rpe[key].items())
            typer.echo(f"  {label:<15} {stats}")


def _eval_paths(ref_arg: Path | None, est_arg: Path | None, ref: Path | None,
                est: Path | None) -> tuple[Path, Path]:
    """The reference and estimate files: ``--ref``/``--est``, and the positional files fill
    the ones not given as options, in order (``eval REF EST``, ``eval --ref REF EST``)."""
    files: dict[str, Path | None] = {"--ref": ref, "--est": est}
    free = [flag for flag, path in files.items() if path is None]
    positional = [p for p in (ref_arg, est_arg) if p is not None]
    if len(positional) > len(free):
        taken = ", ".join(f"{flag} {path}" for flag, path in files.items() if path is not None)
        raise typer.BadParameter(
            f"{' '.join(map(str, positional))}: too many files with {taken}; give the "
            "reference and the estimate once each, as REF EST or as --ref/--est",
            param_hint="'REF EST'")
    files.update(zip(free, positional, strict=False))
    missing = [flag for flag, path in files.items() if path is None]
    if missing:
        what = " and ".join({"--ref": "the reference", "--est": "the estimate"}[m]
                            for m in missing)
        raise typer.BadParameter(f"missing {what}; give REF EST or --ref/--est",
                                 param_hint="'REF EST'")
    return files["--ref"], files["--est"]  # type: ignore[return-value]


@app.command()
def train(
    ctx: typer.Context,
    kind: Annotated[TrainKind | None, typer.Argument(
        help="vinet, vnet, or flow (encoder pretraining on the simulator's exact optical "
        "flow). Not with --recipe.", show_default=False)] = None,
    out: Annotated[Path, typer.Option(help="Output folder (checkpoint, model card, curves; "
                                      "with --recipe one folder per stage).")]
    = Path("vio-bench-train"),
    recipe: Annotated[str | None, typer.Option(
        help="Run the stage tables of a recipe file (TOML) in order into OUT/STAGE/; run "
        "again to resume. A shipped recipe by name: vinet, vinet-aug, vnet, vinet-kitti, "
        "vnet-kitti, flow-small.")]
    = None,
    preset: Annotated[ModelPreset, typer.Option(help="Model preset.")] = ModelPreset.SMALL,
    dataset: Annotated[str, typer.Option(help="Dataset spec without a split.")]
    = "synthetic:euroc-like",
    mix: Annotated[list[str] | None, typer.Option(
        "--mix", help="Another dataset spec without a split (repeatable): its sequences of "
        "the same names are trained and validated on too, e.g. "
        "synthetic:kitti-like,traffic=1 beside --dataset synthetic:kitti-like (vinet/vnet).",
        show_default="none")] = None,
    name: Annotated[str | None, typer.Option(
        help="File stem of the outputs.",
        show_default="vinet or vnet, plus -aug with --augment; flow-PRESET")] = None,
    loss: Annotated[TrainLoss, typer.Option(
        help="joint (Algorithm 1), f2f (frame-to-frame se(3)) or se3 (full SE(3) pose); "
        "vinet/vnet.")] = TrainLoss.JOINT,
    augment: Annotated[str, typer.Option(help="Calibration augmentation ranges, e.g. "
                                         "rot=0:20deg,dt=0:50ms.")] = "none",
    epochs: Annotated[int | None, typer.Option(help="Stop after this many epochs.",
                                               show_default="no limit")] = None,
    minutes: Annotated[float | None, typer.Option(
        help="Stop after this many minutes of training.",
        show_default="40 for vinet/vnet, none with --steps; 15 for flow")] = None,
    steps: Annotated[int | None, typer.Option(
        help="Stop after this many iterations (vinet/vnet; a budget that reproduces on any "
        "machine).", show_default="no limit")] = None,
    seed: Annotated[int, typer.Option(help="Training seed.")] = 0,
    train_sequences: Annotated[int, typer.Option(help="Number of synthetic training "
                                                 "sequences (train-0 ...; vinet/vnet).")] = 48,
    val_sequences: Annotated[int, typer.Option(help="Number of synthetic validation "
                                               "sequences (val-0 ...; vinet/vnet).")] = 4,
    train_duration: Annotated[float, typer.Option(help="Seconds of each synthetic training "
                                                  "sequence (vinet/vnet).")] = 30.0,
    train_names: Annotated[str | None, typer.Option(
        help="Training sequences by name, comma-separated (needed for a dataset other than "
        "synthetic, e.g. euroc:PATH; vinet/vnet).", show_default="train-0 ...")] = None,
    val_names: Annotated[str | None, typer.Option(
        help="Validation sequences by name, comma-separated (as --train-names).",
        show_default="val-0 ...")] = None,
    val_duration: Annotated[float, typer.Option(help="Seconds of each synthetic validation "
                                                "sequence (vinet/vnet; longer ones pick the "
                                                "kept checkpoint more reliably).")] = 30.0,
    init_encoder: Annotated[Path | None, typer.Option(help="Encoder weights: a `train flow` "
                                                      "checkpoint or a FlowNetS file.",
                                                      show_default="random")] = None,
    init_weights: Annotated[Path | None, typer.Option(help="Start from a whole checkpoint of "
                                                      "the same model (continue or "
                                                      "fine-tune).", show_default="none")]
    = None,
    option: Annotated[list[str] | None, typer.Option(
        "--option", help="Training option KEY=VALUE, e.g. batch_size=8 or "
        "keep_checkpoints=yes (flow: its own options, e.g. n_pairs=1000); values as "
        "run --param reads them.")] = None,
    model: Annotated[list[str] | None, typer.Option(
        "--model", help="Model option KEY=VALUE, e.g. gyro_residual=false.")] = None,
    resume: Annotated[Path | None, typer.Option(
        help="Continue the vinet/vnet run in this folder from its last validation (the same "
        "flags as the run it continues; instead of --out). A recipe continues when run "
        "again.", show_default="start afresh")] = None,
) -> None:
    """Train the learned model (vinet, vnet), pretrain its encoder on optical flow (flow),
    or run a training recipe (--recipe)."""
    _setup_logging(True)
    with _bad_input():
        from vio_bench.core.errors import ConfigError

        if resume is not None:
            if getattr(ctx.get_parameter_source("out"), "name", "") != "DEFAULT" \
                    and Path(out) != Path(resume):
                raise ConfigError("--resume DIR is the run's folder: drop --out")
            out = resume
        if recipe is not None:
            extra = [("KIND" if key == "kind" else "--" + key.replace("_", "-"))
                     for key in ctx.params if key not in ("out", "recipe")
                     and getattr(ctx.get_parameter_source(key), "name", "") != "DEFAULT"]
            if extra:
                raise ConfigError(f"--recipe sets every stage itself; drop "
                                  f"{', '.join(extra)}")
            from vio_bench.learned.recipe import read_recipe, run_recipe

            def report_stage(outcome) -> None:
                what = "skipped" if outcome.skipped else "done"
                typer.echo(f"stage {outcome.name}: {what}, {outcome.summary}; carries "
                           f"{outcome.carried}")

            outcomes = run_recipe(read_recipe(recipe), out, report_stage)
            typer.echo(f"recipe done: {outcomes[-1].carried}")
            return
        if kind is None:
            raise ConfigError("give KIND (vinet, vnet or flow) or --recipe FILE")
        from vio_bench.learned.stage import command_stage, train_stage

        stage = command_stage(
            kind.value, minutes, steps, _key_values(option or [], "--option"),
            _key_values(model or [], "--model"), preset=preset.value, dataset=dataset,
            mix=mix or None,
            file_name=name, loss=loss.value, augment=augment, epochs=epochs, seed=seed,
            train_sequences=train_sequences, val_sequences=val_sequences,
            train_duration=train_duration, val_duration=val_duration,
            train_names=train_names, val_names=val_names,
            init_encoder=None if init_encoder is None else str(init_encoder),
            init_weights=None if init_weights is None else str(init_weights))
        result = train_stage(stage, out, resume="no" if resume is None else "yes")
    if stage.kind == "flow":
        typer.echo(f"wrote {result.checkpoint} (validation EPE {result.best_val_epe_px:.3f} px)")
        return
    typer.echo(f"wrote {result.checkpoint} (validation ATE {result.best_val_ate_m:.3f} m, "
               f"{result.epochs} epochs, {result.elapsed_s / 60:.1f} min); curves {result.curves}")


def _key_values(items: list[str], flag: str) -> dict[str, str]:
    """``KEY=VALUE`` strings to ``{key: text}`` (a later key wins). The text is converted
    later, by the one grammar (``vio_bench.core.keyvalue``), to the type of the key's
    default, so ``--option`` and ``--model`` read values as ``run --param`` does."""
    from vio_bench.core.keyvalue import split_key_value

    return dict(split_key_value(item, flag) for item in items)


@data_app.command("make")
def data_make(
    kind: Annotated[MakeKind, typer.Argument(help="What to make: a simulated sequence.")],
    out: Annotated[Path, typer.Option(help="Sequence folder to write (EuRoC ASL layout).")],
    preset: Annotated[SyntheticPreset, typer.Option(help="Simulator preset.")]
    = SyntheticPreset.EUROC_LIKE,
    seed: Annotated[int, typer.Option(help="Simulator seed.")] = 0,
    duration: Annotated[float | None, typer.Option(help="Duration in seconds.",
                                                   show_default="the preset's test split's")]
    = None,
    traffic: Annotated[bool, typer.Option(
        help="kitti-like only: the same route in stop-and-go traffic.")] = False,
    appearance: Annotated[bool, typer.Option(
        help="The camera's photometry drawn for the sequence (gamma, contrast, vignetting, "
        "blur, noise...).")] = False,
    imu: Annotated[str, typer.Option(
        help="IMU grade: preset, or mems (noise and biases drawn for the sequence).")]
    = "preset",
    lens: Annotated[bool, typer.Option(
        help="The camera's focal length, principal point and distortion drawn for the "
        "sequence (and written to its calibration).")] = False,
    texture: Annotated[bool, typer.Option(
        help="euroc-like only: the room's texture families, scale and contrast drawn for "
        "the sequence.")] = False,
    overwrite: Annotated[bool, typer.Option(help="Write into an existing folder.")] = False,
) -> None:
    """Simulate a sequence and write it in the EuRoC ASL layout."""
    with _bad_input():
        from vio_bench.datasets.euroc import write_euroc
        from vio_bench.datasets.synthetic import get_preset, simulate

        if duration is None:
            duration = get_preset(preset.value).splits["test"].duration_s
        path = write_euroc(simulate(preset.value, seed=seed, duration_s=duration,
                                    traffic=traffic, appearance=appearance, imu=imu, lens=lens,
                                    texture=texture), out, overwrite=overwrite)
    typer.echo(f"wrote {path}")


@data_app.command("info")
def data_info(
    target: Annotated[str, typer.Argument(help="An EuRoC folder, or a dataset spec with a "
                                          "sequence: NAME[:ARG]/SEQUENCE.")],
    format: Annotated[OutputFormat, typer.Option("--format", "-f", help="Output format.")]
    = OutputFormat.TEXT,
) -> None:
    """Describe a sequence: rates, gaps, calibration, time sync, ground-truth coverage."""
    with _bad_input():
        from vio_bench.datasets.info import format_info, sequence_info
        from vio_bench.datasets.resolve import load_sequence

        info = sequence_info(load_sequence(target))
    if format is OutputFormat.JSON:
        typer.echo(json_text(info))
    else:
        typer.echo(format_info(info))


@app.command()
def report(
    results: Annotated[Path, typer.Option(help="Results folder or .sqlite file.")]
    = DEFAULT_RESULTS,
    out: Annotated[Path, typer.Option(help="Report folder to write.")] = Path("report"),
    training_logs: Annotated[Path | None, typer.Option(help="Folder of training-curve CSVs "
                                                       "(f2f/se3/joint).",
                                                       show_default="none")] = None,
    metric: Annotated[str, typer.Option(help="Metric key of the tables.")] = "ate_posyaw",
    svg: Annotated[bool, typer.Option(help="Also write SVG figures.")] = False,
    check: Annotated[bool, typer.Option(help="Render index.html in headless Chromium, save "
                                        "a screenshot and fail on a missing table or "
                                        "image.")] = False,
) -> None:
    """Write tables, figures and provenance as index.html + README.md (+ CSV/LaTeX)."""
    with _bad_input():
        from vio_bench.reports.report import report as write_report

        index = write_report(results, out, training_logs=training_logs, metric=metric, svg=svg)
        if check:
            from vio_bench.reports.pagecheck import check_page

            check_page(index, screenshot=Path(out) / "screenshot.png").raise_for_problems()
    typer.echo(f"wrote {index}")


@data_app.command("export")
def data_export(
    source: Annotated[str, typer.Argument(help="An EuRoC folder, or NAME[:ARG]/SEQUENCE, "
                                          "e.g. synthetic:euroc-like/test-0.")],
    out: Annotated[Path, typer.Option(help="Folder to write.")],
    format: Annotated[ExportFormat, typer.Option("--format", "-f", help="Layout to write.")]
    = ExportFormat.EUROC,
    perturb: Annotated[str | None, typer.Option(help="Perturbation applied before writing, "
                                                "e.g. rot=10deg,dt=5ms.",
                                                show_default="none")] = None,
    seed: Annotated[int, typer.Option(help="Seed of the perturbation draws.")] = 0,
    overwrite: Annotated[bool, typer.Option(help="Write into an existing folder.")] = False,
) -> None:
    """Write a (perturbed) sequence for external VIO systems, with its nominal calibration."""
    with _bad_input():
        from vio_bench.datasets.export import export_sequence, read_export_meta

        path = export_sequence(source, out, fmt=format.value, perturb=perturb, seed=seed,
                               overwrite=overwrite)
        result_at = read_export_meta(path).get("external_result")
    typer.echo(f"wrote {path}")
    if result_at:
        typer.echo(f"an external system's result for it goes to DIR/{result_at} "
                   "(read with --estimators external --param external.dir=DIR)")


@data_app.command("check")
def data_check(
    path: Annotated[Path, typer.Argument(help="An ASL/EuRoC sequence folder (or the "
                                         "dataset spec euroc:PATH / tumvi:PATH).")],
) -> None:
    """Lint a sequence folder: rates, gaps, stamps, overlap, units, calibration.

    Exits with status 1 when a finding is an error (warnings alone: 0).
    """
    with _bad_input():
        from vio_bench.datasets.check import check_sequence_folder, format_findings

        text = str(path)
        for prefix in ("euroc:", "tumvi:"):  # the spec --dataset takes, for the same folder
            if text.startswith(prefix):
                path = Path(text[len(prefix):].split("?", 1)[0])

        findings = check_sequence_folder(path)
    typer.echo(format_findings(findings))
    if any(f.severity == "error" for f in findings):
        raise typer.Exit(1)


@data_app.command("cache")
def data_cache(
    prune: Annotated[bool, typer.Option(help="Delete the stale files: those another version "
                                        "of vio-bench wrote, unreadable ones, and leftovers "
                                        "of interrupted writes.")] = False,
    clear: Annotated[bool, typer.Option(help="Delete every file of the cache (it is rebuilt "
                                        "on demand).")] = False,
) -> None:
    """Show what the simulator cache ($VIO_BENCH_CACHE_DIR) holds; prune or clear it."""
    from vio_bench.datasets.synthetic.cache_admin import format_scan, remove, scan

    found = scan()
    typer.echo(format_scan(found))
    if clear or prune:
        n, freed = remove(found.files if clear else found.select(current=False))
        typer.echo(f"removed {n} file(s), {freed / 1e6:.1f} MB")


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point (``vio-bench``)."""
    app(args=argv if argv is not None else sys.argv[1:], prog_name="vio-bench")

