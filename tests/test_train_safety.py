"""Issue 18 items 4-6: config validation, diverging training, atomic resume state, stale export folders."""

from __future__ import annotations

import fcntl
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from flapinv.atomic import atomic_dir, temp_dir_pattern
from flapinv.cli.main import main as flapinv_main
from flapinv.data.npz_format import save_dataset
from flapinv.errors import FlapinvError
from flapinv.export.cli import main as export_main
from flapinv.train import run_dir as run_files
from flapinv.train.config import TrainConfig, config_from_dict, load_config
from flapinv.train.trainer import TrainingDiverged, train

SMALL_MODEL = {
    "enc_embedding_size": 6,
    "enc_hidden_size": 8,
    "dec_embedding_size": 6,
    "dec_hidden_size": 8,
    "asl": {"freq_threshold": 100.0},
}


def small(**over) -> TrainConfig:
    base = dict(
        dataset="toy",
        feature_win=24,
        target_win=1,
        stride=4,
        eval_stride=4,
        batch_size=32,
        n_epochs=4,
        patience=10,
        model_args=SMALL_MODEL,
        learning_rate=0.01,
    )
    base.update(over)
    return config_from_dict(base)


def weights(path: Path) -> dict[str, np.ndarray]:
    return {k: v.numpy() for k, v in load_file(str(path)).items()}


def assert_same_weights(a: Path, b: Path) -> None:
    wa, wb = weights(a), weights(b)
    assert wa.keys() == wb.keys()
    for key in wa:
        assert np.array_equal(wa[key], wb[key]), key


def one_line(err: BaseException | str) -> str:
    text = str(err)
    assert text and "\n" not in text, text
    return text


class Crash(RuntimeError):
    pass


# --- item 4: every config field is validated --------------------------------------------------------------


@pytest.mark.parametrize(
    ("raw", "needle"),
    [
        ({"learning_rate": math.inf}, "learning_rate = inf must be a finite number"),
        ({"learning_rate": math.nan}, "learning_rate = nan"),
        ({"learning_rate": -math.inf}, "learning_rate"),
        ({"learning_rate": 0.0}, "learning_rate = 0.0 must be > 0"),
        ({"learning_rate": 10**400}, "learning_rate"),
        ({"regularization_factor": math.nan}, "regularization_factor = nan"),
        ({"patience_tolerance": math.inf}, "patience_tolerance = inf"),
        ({"train_percent": math.nan}, "train_percent"),
        ({"train_percent": 0.0}, "train_percent = 0.0 must be between 0 and 1"),
        ({"train_percent": 1.0}, "train_percent = 1.0"),
        ({"val_percent": 0}, "val_percent = 0.0"),
        ({"val_percent": -0.1}, "val_percent"),
        ({"train_percent": 0.9, "val_percent": 0.1}, "train_percent + val_percent = 1 leaves no test events"),
        ({"seed": -1}, "seed = -1 must be between 0 and 4294967295"),
        ({"data_seed": 2**40}, "data_seed"),
        ({"intersect": -1}, "intersect"),
        ({"dataset": " "}, "dataset is empty"),
        ({"model_name": ""}, "model_name is empty"),
        ({"reverse_input": 1}, "'reverse_input' = 1 has type int, expected bool"),
        ({"model_args": [1]}, "'model_args' = [1] has type list, expected table"),
        ({"presets": "quick"}, "presets = 'quick' must be a table"),
        ({"presets": {"quick": 3}}, "presets.quick = 3 must be a table"),
        ({"presets": {"quick": {"model_args": 1}}}, "presets.quick.model_args = 1 must be a table"),
        ({"presets": {"quick": {"n_epoch": 1}}}, "unknown key 'presets.quick.n_epoch'"),
        ({"presets": {"quick": {"presets": {}}}}, "unknown key 'presets.quick.presets'"),
        ({"presets": {"quick": {"stride": "2"}}}, "'presets.quick.stride' = '2' has type str"),
    ],
)
def test_bad_config_values_are_one_line_errors(raw: dict, needle: str) -> None:
    with pytest.raises(FlapinvError) as err:
        config_from_dict({"dataset": "toy", **raw})
    assert needle in one_line(err.value)


def test_bad_value_in_the_applied_preset_is_an_error() -> None:
    with pytest.raises(FlapinvError, match="learning_rate = inf"):
        config_from_dict({"dataset": "toy", "presets": {"quick": {"learning_rate": math.inf}}}, preset="quick")


def test_config_that_is_not_a_table_is_an_error() -> None:
    with pytest.raises(FlapinvError, match="must be a table of settings, not list"):
        config_from_dict([1, 2], source="run/config.json")


def test_programmatic_config_is_validated_before_training(toy_dataset, tmp_path: Path) -> None:
    cfg = small()
    cfg.regularization_factor = math.nan
    with pytest.raises(FlapinvError, match="regularization_factor = nan"):
        train(cfg, toy_dataset, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("", "config file is empty; a config needs at least dataset"),
        ("# only a comment\n", "config file is empty"),
        ("[model_args]\nenc_hidden_size = 8\n", "missing dataset"),
        ('dataset = "toy"\nlearning_rate = inf\n', "learning_rate = inf must be a finite number"),
        ('dataset = "toy"\nregularization_factor = nan\n', "regularization_factor = nan"),
        ('dataset = "toy"\npresets = 3\n', "presets = 3 must be a table"),
        ('dataset = "toy"\nval_percent = 1.5\n', "val_percent = 1.5"),
    ],
    ids=["empty", "comment_only", "no_dataset", "lr_inf", "reg_nan", "presets_not_table", "val_percent"],
)
def test_cli_train_rejects_bad_toml_before_any_work(tmp_path: Path, capsys, text: str, needle: str) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    run = tmp_path / "run"
    missing = str(tmp_path / "missing.npz")  # so that a config that slips through fails fast, not a full run
    assert flapinv_main(["train", str(cfg), "--data", missing, "--out", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("flapinv: error: ") and err.count("\n") == 1 and needle in err, err
    assert str(cfg) in err and sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_non_utf8_toml_is_a_one_line_error(tmp_path: Path) -> None:
    cfg = tmp_path / "latin1.toml"
    cfg.write_bytes('dataset = "caf\u00e9"\n'.encode("latin-1"))
    with pytest.raises(FlapinvError, match="not UTF-8"):
        load_config(cfg)


def test_shipped_configs_all_still_load() -> None:
    paths = sorted(Path(__file__).parents[1].glob("configs/*.toml"))
    assert paths
    for path in paths:
        load_config(path)
        load_config(path, preset="quick")


# --- item 4: a loss that goes non-finite stops the run -----------------------------------------------------


@pytest.fixture
def poison(monkeypatch):
    """``poison(epoch, batch)``: an ``on_batch`` hook that sets every weight of the trained model to NaN there."""
    import flapinv.train.trainer as trainer

    models: list[torch.nn.Module] = []
    real_build = trainer.build_for_config

    def build(cfg: TrainConfig, ds) -> torch.nn.Module:
        models.append(real_build(cfg, ds))
        return models[-1]

    monkeypatch.setattr(trainer, "build_for_config", build)

    def make(at_epoch: int, at_batch: int):
        def hook(epoch: int, batch: int) -> None:
            if (epoch, batch) == (at_epoch, at_batch):
                with torch.no_grad():
                    for param in models[-1].parameters():
                        param.fill_(math.nan)

        return hook

    return make


@pytest.mark.slow
def test_nan_training_loss_stops_with_one_line_error_and_resumable_run_dir(toy_dataset, tmp_path: Path, poison) -> None:
    cfg = small(n_epochs=3)
    train(cfg, toy_dataset, tmp_path / "straight", progress=False)
    run = tmp_path / "diverged"
    with pytest.raises(TrainingDiverged) as err:
        train(cfg, toy_dataset, run, progress=False, on_batch=poison(2, 0))
    msg = one_line(err.value)
    assert "training diverged in epoch 2: batch 2/" in msg and "loss is nan" in msg and "learning_rate" in msg
    assert "keeps epoch 1" in msg and isinstance(err.value, FlapinvError)
    meta = json.loads((run / "state" / "trainer.json").read_text())
    assert meta["epoch"] == 1 and not meta["finished"]
    assert len(run_files.read_metrics(run)) == 1
    assert all(np.isfinite(w).all() for w in weights(run / "model.safetensors").values())
    train(cfg, toy_dataset, run, resume=True, progress=False)
    assert_same_weights(tmp_path / "straight" / "model.safetensors", run / "model.safetensors")


def test_nan_validation_loss_in_first_epoch_writes_no_weights(toy_dataset, tmp_path: Path, poison) -> None:
    cfg = small(n_epochs=2, batch_size=10**6)  # one batch per epoch: poisoned after its loss was taken
    with pytest.raises(TrainingDiverged) as err:
        train(cfg, toy_dataset, tmp_path / "run", progress=False, on_batch=poison(1, 0))
    msg = one_line(err.value)
    assert "epoch 1: validation loss is nan" in msg and "no epoch finished" in msg
    assert not (tmp_path / "run" / "model.safetensors").exists() and not (tmp_path / "run" / "state").exists()


def test_overflowing_regularizer_stops_at_the_first_batch(toy_dataset, tmp_path: Path) -> None:
    cfg = small(regularizer="l2", regularization_factor=1e300)
    with pytest.raises(TrainingDiverged, match=r"epoch 1: batch 1/\d+ training loss is inf"):
        train(cfg, toy_dataset, tmp_path / "run", progress=False)
    assert not (tmp_path / "run" / "model.safetensors").exists()


# --- item 5: the resume state is one atomic unit -----------------------------------------------------------


@pytest.mark.slow
def test_crash_between_state_tensors_and_trainer_json_resumes_exactly(toy_dataset, tmp_path: Path, monkeypatch) -> None:
    cfg = small(n_epochs=4)
    train(cfg, toy_dataset, tmp_path / "straight", progress=False)
    real_write_json = run_files.write_json

    def crash_on_epoch_3_record(path: Path, obj) -> None:
        if path.name == "trainer.json" and obj["epoch"] == 3:
            raise Crash("killed after the tensors, before trainer.json")
        real_write_json(path, obj)

    monkeypatch.setattr(run_files, "write_json", crash_on_epoch_3_record)
    with pytest.raises(Crash):
        train(cfg, toy_dataset, tmp_path / "killed", progress=False)
    monkeypatch.undo()
    state = tmp_path / "killed" / "state"
    assert json.loads((state / "trainer.json").read_text())["epoch"] == 2
    leftovers = [".state.0123456789abcdef.safetensors.k1ll3d_x.tmp", ".trainer.json.k1ll3d_x.tmp"]
    for name in leftovers:  # what writes killed mid-way leave
        (state / name).write_bytes(b"partial")
    (state / "notes.txt").write_text("not the trainer's")
    train(cfg, toy_dataset, tmp_path / "killed", resume=True, progress=False)
    assert_same_weights(tmp_path / "straight" / "model.safetensors", tmp_path / "killed" / "model.safetensors")
    assert [r["epoch"] for r in run_files.read_metrics(tmp_path / "killed")] == [1, 2, 3, 4]
    meta = json.loads((state / "trainer.json").read_text())
    assert meta["finished"]
    assert sorted(p.name for p in state.iterdir()) == sorted(["trainer.json", meta["tensors"], "notes.txt"])


@pytest.fixture
def stopped_run(toy_dataset, tmp_path: Path) -> tuple[TrainConfig, Path]:
    cfg = small(n_epochs=2)

    def crash(epoch: int, batch: int) -> None:
        if epoch == 2:
            raise Crash

    with pytest.raises(Crash):
        train(cfg, toy_dataset, tmp_path / "run", progress=False, on_batch=crash)
    return cfg, tmp_path / "run"


@pytest.mark.parametrize(
    "damage",
    [
        "tensors_changed",
        "tensors_missing",
        "other_name",
        "path_escape",
        "not_an_object",
        "no_param_groups",
        "epoch_is_text",
    ],
)
def test_damaged_resume_state_is_a_one_line_error(toy_dataset, stopped_run, damage: str) -> None:
    cfg, run = stopped_run
    meta_path = run / "state" / "trainer.json"
    meta = json.loads(meta_path.read_text())
    tensors = run / "state" / meta["tensors"]
    if damage == "tensors_changed":
        data = bytearray(tensors.read_bytes())
        data[-1] ^= 1
        tensors.write_bytes(bytes(data))
    elif damage == "tensors_missing":
        tensors.unlink()
    elif damage == "other_name":
        meta["tensors"] = "state.0000000000000000.safetensors"
    elif damage == "path_escape":
        meta["tensors"] = "../model.safetensors"
    elif damage == "not_an_object":
        meta = [meta]
    elif damage == "no_param_groups":
        del meta["param_groups"]
    elif damage == "epoch_is_text":
        meta["epoch"] = "1"
    if damage not in ("tensors_changed", "tensors_missing"):
        meta_path.write_text(json.dumps(meta))
    with pytest.raises(FlapinvError) as err:
        train(cfg, toy_dataset, run, resume=True, progress=False)
    msg = one_line(err.value)
    assert "resume state" in msg and "delete" in msg and "new --out" in msg, msg


# --- item 6: stale temporary folders of killed exports are removed -----------------------------------------


def _killed_export_leftover(out: Path) -> Path:
    """What a SIGKILL-ed atomic_dir run leaves: a temp folder named as atomic_dir names them."""
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    (tmp / "model_fp32.onnx").write_bytes(b"partial")
    (tmp / "c").mkdir()
    (tmp / "c" / "flapinv.h").write_text("/* partial */")
    return tmp


def test_atomic_dir_removes_only_its_own_unlocked_stale_folders(tmp_path: Path) -> None:
    out = tmp_path / "x"
    stale = [_killed_export_leftover(out) for _ in range(2)]
    live = _killed_export_leftover(out)
    fd = os.open(live, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # a concurrent export still building there
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "keep.txt").write_text("keep")
    keep_dirs = [
        ".x.short.tmp",
        ".x.abcdefghi.tmp",
        ".y.abcdefgh.tmp",
        "x.abcdefgh.tmp",
        ".x.abcdefghi.old",
        ".x.abcdefgh.tmp.d",
        ".xx.abcdefgh.tmp",
        ".y.abcdefgh.old",
    ]
    for name in keep_dirs:
        (tmp_path / name).mkdir()
        (tmp_path / name / "f").write_text("keep")
    (tmp_path / ".x.filefile.tmp").write_text("a file with the pattern's name")
    (tmp_path / ".x.linklink.tmp").symlink_to(elsewhere, target_is_directory=True)
    try:
        with atomic_dir(out) as tmp:
            assert temp_dir_pattern(out).fullmatch(tmp.name)
            (tmp / "new.txt").write_text("new")
    finally:
        os.close(fd)
    assert not any(p.exists() for p in stale)
    assert (live / "model_fp32.onnx").read_bytes() == b"partial"
    assert all((tmp_path / name / "f").read_text() == "keep" for name in keep_dirs)
    assert (tmp_path / ".x.filefile.tmp").is_file() and (elsewhere / "keep.txt").read_text() == "keep"
    assert (tmp_path / ".x.linklink.tmp").is_symlink() and (out / "new.txt").read_text() == "new"


def test_atomic_dir_failure_keeps_the_old_folder(tmp_path: Path) -> None:
    out = tmp_path / "x"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(Crash):
        with atomic_dir(out) as tmp:
            (tmp / "new.txt").write_text("new")
            raise Crash
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x"] and (out / "old.txt").read_text() == "old"


@pytest.mark.slow
def test_export_removes_temp_folders_left_by_killed_exports(toy_dataset, tmp_path: Path) -> None:
    data = tmp_path / "toy.npz"
    save_dataset(toy_dataset, data)
    run = tmp_path / "run"
    train(small(dataset=str(data), n_epochs=1, stride=8, eval_stride=16), toy_dataset, run, progress=False)
    outs = tmp_path / "outs"
    outs.mkdir()
    out = outs / "export"
    leftovers = [_killed_export_leftover(out) for _ in range(2)]
    other = _killed_export_leftover(outs / "other-export")
    (outs / "notes.txt").write_text("mine")
    assert export_main([str(run), "-o", str(out)]) == 0
    assert not any(p.exists() for p in leftovers)
    assert sorted(p.name for p in outs.iterdir()) == sorted(["export", other.name, "notes.txt"])
    assert (out / "report.json").is_file() and (other / "model_fp32.onnx").is_file()
