"""``flapinv sweep``: Optuna hyperparameter search over the paper's space, shareable by many workers.

The study lives in an Optuna storage: by default the SQLite file ``out/sweep/optuna.db``
(several local processes may share it), or any SQLAlchemy URL (e.g. PostgreSQL) so workers
on several machines share one study. ``--trials N`` is the study's total: every worker
stops once N trials have completed or been pruned, so interrupted sweeps resume by running
the same command again. Trials are reproducible from their parameters and the config seed
(the trial config is saved in its run directory). Workers send heartbeats; a trial whose
worker died is failed after the grace period and retried with the same parameters,
resuming its run directory. Pruning uses the validation loss of every finished epoch.
The best trial is exported as a ready TOML config.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import json
import math
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from flapinv.atomic import write_text_atomic
from flapinv.data.sources import open_dataset
from flapinv.errors import FlapinvError
from flapinv.models.registry import MODEL_REGISTRY
from flapinv.studies.benchmark import Log
from flapinv.train import run_dir as run_files
from flapinv.train.config import NORM_METHODS, TrainConfig, config_from_dict, read_toml
from flapinv.train.trainer import train

HEARTBEAT_S = 5
GRACE_S = 20
POLL_S = 1.0
MAX_INVALID = 5
MAX_REJECTED_PER_TRIAL = 50
SEQ2SEQ = ("seq2seq",)
TRANSFORMERS = ("transformer", "autoformer", "fedformer", "informer")

Space = dict[str, list[Any]]


class OverBudget(Exception):
    """This trial would exceed the study's trial count; it is failed without training."""


def default_space(model_name: str) -> Space:
    """The paper's search space for ``model_name``.

    ``{param: ["int", lo, hi, step] | ["float", lo, hi] | ["cat", choices]}``."""
    space: Space = {
        "batch_size": ["cat", [64, 128, 256, 512]],
        "feature_win": ["int", 128, 512, 64],
        "features_norm_method": ["cat", list(NORM_METHODS)],
        "targets_norm_method": ["cat", list(NORM_METHODS)],
    }
    if model_name in SEQ2SEQ:
        space.update(
            {
                "embedding": ["int", 5, 50, 1],
                "hidden_size": ["int", 10, 200, 10],
                "num_layers": ["int", 1, 3, 1],
                "attention_heads": ["int", 1, 10, 1],
            }
        )
    elif model_name in TRANSFORMERS:
        space.update(
            {
                "n_heads": ["int", 1, 8, 1],
                "head_dim": ["int", 2, 16, 2],
                "d_ff": ["int", 8, 128, 8],
                "e_layers": ["int", 1, 3, 1],
                "d_layers": ["int", 1, 3, 1],
                "dropout": ["float", 0.0, 0.3],
            }
        )
    elif model_name in ("linear", "nlinear"):
        space["individual"] = ["cat", [False, True]]
    return space


def optional_space(model_name: str) -> Space:
    """Parameters searched only when the config's ``[sweep]`` table names them (the embedded
    search: decimation factor, ASL cut-off and target lag); the value here is the default choice."""
    if model_name not in SEQ2SEQ:
        return {}
    return {"decimate": ["cat", [1]], "freq_threshold": ["cat", [210.0]], "intersect": ["cat", [1]]}


def resolve_space(model_name: str, overrides: dict[str, Any], source: str) -> Space:
    """Default space with ``[sweep]`` overrides: ``param = [lo, hi]`` or ``[lo, hi, step]`` for ranges
    (integer step 1 unless given), a list of choices for categorical parameters; parameters of
    :func:`optional_space` join the space only when named."""
    space = default_space(model_name)
    optional = optional_space(model_name)
    for key, value in overrides.items():
        if key in optional and key not in space:
            space[key] = optional[key]
        if key not in space:
            raise FlapinvError(
                f"{source}: [sweep] {key!r} is not a search parameter of {model_name}; "
                f"choose from {', '.join([*space, *optional])}"
            )
        kind = space[key][0]
        if not isinstance(value, list) or not value:
            raise FlapinvError(f"{source}: [sweep] {key} must be a non-empty list")
        if kind == "cat":
            space[key] = ["cat", value]
        elif len(value) not in (2, 3) or value[0] > value[1] or (len(value) == 3 and kind == "float"):
            raise FlapinvError(
                f"{source}: [sweep] {key} = {value!r} must be [low, high]"
                f"{' or [low, high, step]' if kind == 'int' else ''} with low <= high"
            )
        elif kind == "int":
            space[key] = ["int", value[0], value[1], value[2] if len(value) == 3 else 1]
        else:
            space[key] = ["float", value[0], value[1]]
    return space


def sample(trial: Any, space: Space) -> dict[str, Any]:
    """Draw every parameter of ``space`` from an Optuna trial."""
    params: dict[str, Any] = {}
    for name, spec in space.items():
        if spec[0] == "int":
            params[name] = trial.suggest_int(name, spec[1], spec[2], step=spec[3])
        elif spec[0] == "float":
            params[name] = trial.suggest_float(name, spec[1], spec[2])
        else:
            params[name] = trial.suggest_categorical(name, spec[1])
    return params


def trial_config(base: TrainConfig, params: dict[str, Any]) -> TrainConfig:
    """``base`` with a trial's parameters applied (the whole run is then fixed by it and the seed)."""
    top = {
        k: params[k]
        for k in ("batch_size", "feature_win", "features_norm_method", "targets_norm_method", "intersect")
        if k in params
    }
    args = dict(base.model_args)
    if "decimate" in params:
        args["decimation"] = {**args.get("decimation", {}), "factor": params["decimate"], "taps": 0}
    if "freq_threshold" in params:
        args["asl"] = {**args.get("asl", {}), "freq_threshold": params["freq_threshold"]}
    if "embedding" in params:
        args["enc_embedding_size"] = args["dec_embedding_size"] = params["embedding"]
    if "hidden_size" in params:
        args["enc_hidden_size"] = args["dec_hidden_size"] = params["hidden_size"]
    if "num_layers" in params:
        args["enc_num_layers"] = params["num_layers"]
    for key in ("attention_heads", "n_heads", "d_ff", "e_layers", "d_layers", "dropout", "individual"):
        if key in params:
            args[key] = params[key]
    if "head_dim" in params:
        args["d_model"] = params["head_dim"] * params.get("n_heads", args.get("n_heads", 1))
    return dataclasses.replace(base, **top, model_args=args)


def toml_dumps(cfg: dict[str, Any]) -> str:
    """A config dict as TOML (top-level scalars, then nested tables)."""

    def value(v: Any, where: str) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            if isinstance(v, float) and not math.isfinite(v):
                raise FlapinvError(f"export: {where} = {v} has no TOML form")
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x, where) for x in v) + "]"
        raise FlapinvError(f"export: {where} = {v!r} has no TOML form")

    def table(d: dict[str, Any], prefix: str) -> list[str]:
        lines = [f"{k} = {value(v, prefix + k)}" for k, v in d.items() if not isinstance(v, dict)]
        for k, v in d.items():
            if isinstance(v, dict):
                lines += ["", f"[{prefix}{k}]", *table(v, f"{prefix}{k}.")]
        return lines

    return "\n".join(table(cfg, "")) + "\n"


def _sqlite_path(url: str) -> Path | None:
    return Path(url[len("sqlite:///") :]) if url.startswith("sqlite:///") and url != "sqlite:///:memory:" else None


@contextlib.contextmanager
def _creation_lock(url: str) -> Iterator[None]:
    """Serialize schema/study creation of a local SQLite file among processes (``FILE.lock``, removed
    again when the attempt that created it fails)."""
    path = _sqlite_path(url)
    if path is None:
        yield
        return
    lock = Path(str(path) + ".lock")
    new = not lock.exists()
    with open(lock, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        except BaseException:
            if new:  # nothing was there before this failed attempt: leave nothing behind
                lock.unlink(missing_ok=True)
            raise
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def open_storage(url: str) -> Any:
    """An Optuna RDB storage with heartbeats and retry of trials whose worker died."""
    import optuna

    kwargs: dict[str, Any] = {}
    if url.startswith("sqlite"):
        kwargs["engine_kwargs"] = {"connect_args": {"timeout": 120}}
    return optuna.storages.RDBStorage(
        url,
        heartbeat_interval=HEARTBEAT_S,
        grace_period=GRACE_S,
        heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=3),
        **kwargs,
    )


def open_study(url: str, name: str, signature: dict[str, Any], sampler: Any = None, prune: bool = True) -> Any:
    """Create or load study ``name``; a study of the same name with another space is an error.

    ``prune`` stops unpromising trials early by their validation loss (median rule); a budgeted
    sweep turns it off, since the accuracy–latency front needs every trial trained to the end."""
    import optuna

    try:
        with _creation_lock(url):
            storage = open_storage(url)
            study = optuna.create_study(
                storage=storage,
                study_name=name,
                direction="minimize",
                load_if_exists=True,
                sampler=sampler,
                pruner=(
                    optuna.pruners.MedianPruner(n_startup_trials=3, n_warmup_steps=1)
                    if prune
                    else optuna.pruners.NopPruner()
                ),
            )
            saved = study.user_attrs.get("flapinv")
            if saved is None:
                study.set_user_attr("flapinv", signature)
    except FlapinvError:
        raise
    except Exception as exc:  # SQLAlchemy, driver and Optuna errors alike: the storage cannot be used
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise FlapinvError(
            f"--storage {url}: cannot open the study storage ({type(exc).__name__}: {first}); "
            "give a writable file or a reachable SQLAlchemy URL"
        ) from None
    if saved is not None and saved != signature:
        differs = (
            "search space"
            if saved.get("space") != signature["space"]
            else "base config"
            if saved.get("base") != signature["base"]
            else "dataset"
        )
        raise FlapinvError(
            f"--study {name}: a study of that name already exists with a different {differs}; "
            "choose another --study name or the same config"
        )
    return study


def _counted(trial: Any) -> bool:
    """Completed and pruned trials count towards ``--trials``; configs rejected by the budget do not."""
    import optuna

    return (
        trial.state in (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
        and "over_budget_ms" not in trial.user_attrs
    )


def grid_sampler(space: Space, source: str) -> Any:
    """An Optuna grid over choices and integer ranges (each combination once, in a seeded order)."""
    import optuna

    bad = [k for k, spec in space.items() if spec[0] == "float"]
    if bad:
        raise FlapinvError(f"{source}: --grid needs choices or integer ranges; give lists for {', '.join(bad)}")
    grid = {k: spec[1] if spec[0] == "cat" else list(range(spec[1], spec[2] + 1, spec[3])) for k, spec in space.items()}
    return optuna.samplers.GridSampler(grid, seed=0)


def run_sweep(
    config: Path,
    trials: int,
    storage: str | None = None,
    study_name: str | None = None,
    preset: str | None = None,
    data: str | None = None,
    out: Path = Path("out/sweep"),
    log: Log = print,
    target: str | None = None,
    latency_ms: float | None = None,
    common_with: list[Path] | None = None,
    grid: bool = False,
    command: str = "",
) -> dict[str, Any]:
    """Run trials until the study has ``trials`` completed or pruned ones; export the best config.

    With ``target`` and ``latency_ms`` every sampled config is costed first and rejected
    without training when its predicted int8 inference is slower; trained trials are scored
    on the test split and the accuracy–latency front is written (:mod:`flapinv.studies.front`).
    """
    import optuna
    from optuna.trial import TrialState

    from flapinv.studies import front as fr

    if trials < 1:
        raise FlapinvError("--trials must be at least 1")
    if (target is None) != (latency_ms is None):
        raise FlapinvError("--target and --latency-ms go together: give both or neither")
    if latency_ms is not None and not (math.isfinite(latency_ms) and latency_ms > 0):
        raise FlapinvError(f"--latency-ms {latency_ms}: must be a positive number of milliseconds")
    config = Path(config)
    raw = read_toml(config)
    overrides = raw.pop("sweep", {})
    base = config_from_dict(raw, source=str(config), preset=preset)
    if data is not None:
        base.dataset = data
    if base.model_name not in MODEL_REGISTRY:
        raise FlapinvError(
            f"{config}: unknown model {base.model_name!r}; available: {', '.join(sorted(MODEL_REGISTRY))}"
        )
    space = resolve_space(base.model_name, overrides, str(config))
    name = study_name or config.stem + (f"-{preset}" if preset else "")
    out = Path(out)
    if storage is None:
        out.mkdir(parents=True, exist_ok=True)
        storage = f"sqlite:///{(out / 'optuna.db').resolve()}"
    elif "://" not in storage:
        storage = f"sqlite:///{Path(storage).resolve()}"
    ds = open_dataset(base.dataset, seed=base.data_seed)
    base_sig = {k: v for k, v in base.to_dict().items() if k != "dataset"}
    signature = json.loads(
        json.dumps(
            {
                "space": space,
                "base": base_sig,
                "data": run_files.dataset_fingerprint(ds),
                "target": target,
                "latency_ms": latency_ms,
            }
        )
    )
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    study = open_study(
        storage, name, signature, grid_sampler(space, str(config)) if grid else None, prune=target is None
    )
    runs = out / name

    def objective(trial: optuna.Trial) -> float:
        before = [t for t in study.get_trials(deepcopy=False) if t.number < trial.number and t.state != TrialState.FAIL]
        if len(before) >= trials:
            study.stop()
            raise OverBudget(f"trial {trial.number}: the study already has {trials} trials")
        params = sample(trial, space)
        cfg = trial_config(base, params)
        if target is not None and latency_ms is not None:  # given together (checked above)
            try:
                cost = fr.predicted_ms(cfg, ds.n_force_channels, ds.fs, target)
            except FlapinvError as exc:
                trial.set_user_attr("error", str(exc))
                log(f"trial {trial.number}: invalid ({exc})")
                return math.nan
            trial.set_user_attr("predicted", cost)
            if cost["ms"] > latency_ms:
                trial.set_user_attr("over_budget_ms", cost["ms"])
                raise optuna.TrialPruned(f"predicted {cost['ms']:.2f} ms on {target} > {latency_ms:g} ms")
        frozen = next(t for t in study.get_trials(deepcopy=False) if t.number == trial.number)
        origin = frozen.system_attrs.get("failed_trial")
        run = runs / f"trial-{trial.number if origin is None else origin:04d}"
        trial.set_user_attr("run_dir", str(run))
        trial.set_user_attr("seed", cfg.seed)
        if target is not None:  # the front's "reproduce this point" command trains from it
            write_text_atomic(run.with_suffix(".toml"), toml_dumps(cfg.to_dict()))
        reported: set[int] = set()

        def report(check: bool) -> None:
            for row in run_files.read_metrics(run):
                if row["epoch"] not in reported:
                    reported.add(row["epoch"])
                    trial.report(row["val_loss"], row["epoch"])
                    if check and trial.should_prune():
                        raise optuna.TrialPruned(f"epoch {row['epoch']}: val loss {row['val_loss']:.5f}")

        def on_batch(epoch: int, batch: int) -> None:
            if batch == 0 and epoch > 1:
                report(check=True)

        try:
            res = train(cfg, ds, run, resume=True, progress=False, on_batch=on_batch)
        except FlapinvError as exc:
            trial.set_user_attr("error", str(exc))
            log(f"trial {trial.number}: invalid ({exc})")
            return math.nan
        report(check=False)
        if target is not None:
            from flapinv.train.evaluate import evaluate_run

            res_test = evaluate_run(run, ds, split="test", latency_repeats=5, common_with=common_with or [])
            trial.set_user_attr("test_mae_median", res_test["mae_median"])
            trial.set_user_attr("test_mae_mean", res_test["mae_mean"])
            trial.set_user_attr("instants", res_test["instants"])
        return res.best_val_loss

    def finished(_: optuna.Study, frozen: optuna.trial.FrozenTrial) -> None:
        if "over_budget_ms" in frozen.user_attrs:
            log(
                f"trial {frozen.number}: rejected before training, predicted "
                f"{frozen.user_attrs['over_budget_ms']:.2f} ms > {latency_ms:g} ms, "
                f"params {json.dumps(frozen.params, sort_keys=True)}"
            )
        elif frozen.state != TrialState.FAIL:
            what = "last reported val loss" if frozen.state == TrialState.PRUNED else "best val loss"
            log(
                f"trial {frozen.number}: {frozen.state.name.lower()}"
                + (f", {what} {frozen.value:.5f}" if frozen.value is not None else "")
                + f", params {json.dumps(frozen.params, sort_keys=True)}"
            )

    while True:
        optuna.storages.fail_stale_trials(study)
        frozen = study.get_trials(deepcopy=False)
        invalid = [t for t in frozen if t.state == TrialState.FAIL and "error" in t.user_attrs]
        if len(invalid) >= max(MAX_INVALID, trials):
            raise FlapinvError(
                f"sweep: {len(invalid)} trials had invalid configs "
                f"(last: {invalid[-1].user_attrs['error']}); "
                "narrow the space in the config's [sweep] table"
            )
        states = [t.state for t in frozen]
        done = sum(_counted(t) for t in frozen)
        if done >= trials:
            break
        rejected = sum("over_budget_ms" in t.user_attrs for t in frozen)
        if rejected >= MAX_REJECTED_PER_TRIAL * trials:
            raise FlapinvError(
                f"sweep: {rejected} sampled configs were over the {latency_ms:g} ms budget on "
                f"{target}; narrow the [sweep] space to smaller models or raise --latency-ms"
            )
        if grid and study.sampler.is_exhausted(study):
            break
        running = states.count(TrialState.RUNNING)
        if TrialState.WAITING not in states and done + running >= trials:
            time.sleep(POLL_S)
            continue
        study.optimize(objective, n_trials=1, catch=(OverBudget,), callbacks=[finished])
    summary = export_best(study, base, out / f"{name}-best.toml", log)
    if target is not None and latency_ms is not None:
        summary["front"] = write_front(study, target, latency_ms, out / f"{name}-front", command, log)
    return summary


def write_front(study: Any, target: str, latency_ms: float, stem: Path, command: str, log: Log) -> dict[str, Any]:
    """The accuracy–latency front of a budgeted study: measured on QEMU, written as md/json/png."""
    from optuna.trial import TrialState

    from flapinv.studies import front as fr

    frozen = study.get_trials(deepcopy=False)
    points = []
    for t in frozen:
        if t.state == TrialState.COMPLETE and "test_mae_median" in t.user_attrs:
            run = Path(t.user_attrs["run_dir"])
            points.append(
                {
                    "trial": t.number,
                    "params": t.params,
                    "mae": t.user_attrs["test_mae_median"],
                    "mae_mean": t.user_attrs["test_mae_mean"],
                    "instants": t.user_attrs["instants"],
                    "ms": t.user_attrs["predicted"]["ms"],
                    "macs": t.user_attrs["predicted"]["macs"],
                    "predicted_instructions": t.user_attrs["predicted"]["instructions"],
                    "run_dir": str(run),
                    "val_loss": t.value,
                    "train_command": f"flapinv train {run.with_suffix('.toml')} --out {run}",
                }
            )
    front = fr.pareto(points)
    for p in front:
        log(f"front: trial {p['trial']} ({p['ms']:.2f} ms predicted, median MAE {p['mae']:.4f}): export and QEMU")
        p["measured"] = fr.measure_point(Path(p["run_dir"]), Path(p["run_dir"] + "-export"), target)
    rejected = sum("over_budget_ms" in t.user_attrs for t in frozen)
    report = fr.front_report(points, front, target, latency_ms, rejected, command, stem)
    log(f"front: {len(front)} of {len(points)} trials -> {stem}.md/.json/.png")
    return report


def export_best(study: Any, base: TrainConfig, path: Path, log: Log) -> dict[str, Any]:
    """Write the best completed trial as a ready config; returns a summary."""
    from optuna.trial import TrialState

    frozen = study.get_trials(deepcopy=False)
    complete = [t for t in frozen if t.state == TrialState.COMPLETE and t.value is not None and math.isfinite(t.value)]
    summary: dict[str, Any] = {
        "study": study.study_name,
        "trials": {s.name.lower(): sum(t.state == s for t in frozen) for s in TrialState},
        "best": None,
    }
    if not complete:
        log("no completed trial to export")
        return summary
    best = min(complete, key=lambda t: t.value)
    space = study.user_attrs["flapinv"]["space"]
    cfg = trial_config(base, {k: v for k, v in best.params.items() if k in space})
    header = (
        f"# Best trial {best.number} of Optuna study {study.study_name!r}: validation loss {best.value:.6f}\n"
        f"# params: {json.dumps(best.params, sort_keys=True)}\n"
    )
    write_text_atomic(path, header + toml_dumps(cfg.to_dict()))
    summary["best"] = {"number": best.number, "value": best.value, "params": best.params, "config": str(path)}
    log(f"best trial {best.number}: val loss {best.value:.5f} -> {path}")
    return summary
