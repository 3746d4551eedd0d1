"""``benchmark``, ``ablate`` and ``sweep`` end to end on the toy dataset with tiny models."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from flapinv.data.npz_format import save_dataset
from flapinv.data.sources import open_dataset
from flapinv.studies.cli import main
from flapinv.train.config import load_config
from flapinv.train.trainer import train

from conftest import make_toy_dataset

COMMON = """
dataset = "toy"
feature_win = 32
stride = 4
eval_stride = 4
batch_size = 32
n_epochs = 2
learning_rate = 0.01
[presets.quick]
n_epochs = 2
"""
SEQ2SEQ = """
model_name = "seq2seq"
[model_args]
enc_embedding_size = 6
enc_hidden_size = 12
dec_embedding_size = 6
dec_hidden_size = 12
[model_args.asl]
freq_threshold = 100.0
"""
SWEEP = """
[sweep]
feature_win = [16, 32, 8]
embedding = [4, 8]
hidden_size = [8, 16]
num_layers = [1, 1]
attention_heads = [1, 2]
batch_size = [32, 64]
"""


# benchmark of the two toy configs on the toy data, results in res/
TOY_BENCHMARK = ["benchmark", "--dataset", "toy", "--preset", "quick", "--data", "toy.npz", "--configs", "cfg",
                 "--models", "seq2seq-asl", "linear", "--results", "res"]  # fmt: skip


def bench(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "flapinv.studies.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=300
    )


def in_process(
    capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch, cwd: Path, *args: str
) -> tuple[int, str]:
    """Run the commands in this process (no interpreter start-up); returns (exit code, stderr)."""
    monkeypatch.chdir(cwd)
    capsys.readouterr()
    code = main(list(args))
    return code, capsys.readouterr().err


def assert_one_line_error(result: tuple[int, str], *needles: str) -> None:
    code, err = result
    assert code == 2, err
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("flapinv: error: "), err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], lines[0]


def write_config(path: Path, body: str) -> Path:
    """A toy config: the common keys, then ``body`` (top-level keys before its tables), then the preset."""
    top_common, preset = COMMON.split("[presets.quick]")
    first_table = body.find("\n[")
    body_top, body_tables = (body, "") if first_table < 0 else (body[:first_table], body[first_table:])
    path.write_text(top_common + body_top + body_tables + "\n[presets.quick]" + preset, encoding="utf-8")
    return path


@pytest.fixture()
def workdir(tmp_path: Path) -> Path:
    save_dataset(make_toy_dataset(), tmp_path / "toy.npz")
    (tmp_path / "cfg").mkdir()
    write_config(tmp_path / "cfg" / "toy-seq2seq-asl.toml", SEQ2SEQ)
    write_config(tmp_path / "cfg" / "toy-linear.toml", 'model_name = "linear"\n')
    return tmp_path


@pytest.mark.slow
def test_benchmark_end_to_end_and_resumes(workdir: Path, capsys, monkeypatch) -> None:
    args = [*TOY_BENCHMARK, "--latency-repeats", "5"]
    proc = bench(*args, cwd=workdir)
    assert proc.returncode == 0, proc.stderr
    res = json.loads((workdir / "res" / "toy-quick.json").read_text())
    assert [m["model"] for m in res["models"]] == ["seq2seq-asl", "linear"]
    assert all(m["training"] == "trained" for m in res["models"])
    events = [[e["event"] for e in m["per_event"]] for m in res["models"]]
    assert events[0] == events[1] and res["test_events"] == len(events[0])
    vs = res["models"][1]["vs_reference"]
    assert 0 <= vs["share_won"] <= 1 and vs["events"] == len(events[0])
    md = (workdir / "res" / "toy-quick.md").read_text()
    assert "**" in md and "<u>" in md and "Wilcoxon" in md
    assert (workdir / "res" / "toy-quick-box.png").stat().st_size > 1000
    assert (workdir / "res" / "toy-quick-scaling.png").stat().st_size > 1000
    assert (workdir / "out" / "benchmark" / "toy-quick" / "linear" / "model.safetensors").exists()

    again = bench(*args, cwd=workdir)
    assert again.returncode == 0, again.stderr
    res2 = json.loads((workdir / "res" / "toy-quick.json").read_text())
    assert all(m["training"] == "reused" for m in res2["models"])
    assert [m["mae_mean"] for m in res2["models"]] == [m["mae_mean"] for m in res["models"]]
    # a reused run still reports the time its training epochs took
    assert [m["epoch_seconds"] for m in res2["models"]] == [m["epoch_seconds"] for m in res["models"]]
    assert all(m["epoch_seconds"] > 0 for m in res2["models"])

    unknown = in_process(capsys, monkeypatch, workdir, *args[:-7], "--models", "nosuchmodel")
    assert_one_line_error(unknown, "nosuchmodel")


@pytest.mark.slow
def test_ablate_subset_writes_one_table(workdir: Path, capsys, monkeypatch) -> None:
    proc = bench(
        "ablate",
        "--dataset",
        "toy",
        "--data",
        "toy.npz",
        "--configs",
        "cfg",
        "--results",
        "res",
        "--variants",
        "gate-off",
        "phase-sincos",
        cwd=workdir,
    )
    assert proc.returncode == 0, proc.stderr
    md = (workdir / "res" / "toy-quick-ablations.md").read_text()
    assert "gate-off" in md and "phase-sincos (sin/cos phase) = config" in md and "median MAE" in md
    rows = json.loads((workdir / "res" / "toy-quick-ablations.json").read_text())["variants"]
    assert [r["name"] for r in rows] == ["config", "phase-sincos", "gate-off"]
    assert rows[2]["model_args"]["asl"]["gate"] is False
    assert_one_line_error(
        in_process(
            capsys,
            monkeypatch,
            workdir,
            "ablate",
            "--dataset",
            "toy",
            "--data",
            "toy.npz",
            "--configs",
            "cfg",
            "--variants",
            "bogus",
        ),
        "bogus",
    )


@pytest.mark.slow
def test_two_sweep_workers_share_the_default_storage(workdir: Path, capsys, monkeypatch) -> None:
    import optuna

    write_config(workdir / "sweep.toml", SEQ2SEQ + SWEEP)
    cmd = [sys.executable, "-m", "flapinv.studies.cli", "sweep", "sweep.toml", "--trials", "6", "--data", "toy.npz"]
    workers = [
        subprocess.Popen(cmd, cwd=workdir, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)
    ]
    outs = [w.communicate(timeout=300) for w in workers]
    for w, (_, err) in zip(workers, outs):
        assert w.returncode == 0, err
    storage = f"sqlite:///{workdir / 'out' / 'sweep' / 'optuna.db'}"
    study = optuna.load_study(study_name="sweep", storage=storage)
    counted = [t for t in study.trials if t.state in (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)]
    assert len(counted) == 6
    assert not [t for t in study.trials if t.state == optuna.trial.TrialState.RUNNING]
    run_dirs = [t.user_attrs["run_dir"] for t in counted]
    assert len(set(run_dirs)) == 6
    assert len(list((workdir / "out" / "sweep" / "sweep").glob("trial-*"))) == 6
    logged = [line for _, err in outs for line in err.splitlines() + _.splitlines() if line.startswith("trial ")]
    assert len(logged) == 6 and len({line.split(":")[0] for line in logged}) == 6

    best = load_config(workdir / "out" / "sweep" / "sweep-best.toml")
    best_trial = min((t for t in counted if t.state == optuna.trial.TrialState.COMPLETE), key=lambda t: t.value)
    ds = open_dataset(workdir / "toy.npz")
    again = train(best, ds, workdir / "replay", progress=False)
    assert again.best_val_loss == pytest.approx(best_trial.value, rel=1e-6)

    code, _ = in_process(capsys, monkeypatch, workdir, *cmd[3:])
    assert code == 0 and len(optuna.load_study(study_name="sweep", storage=storage).trials) == len(study.trials)


def test_sweep_bad_input_is_a_one_line_error(workdir: Path, capsys, monkeypatch) -> None:
    write_config(workdir / "sweep.toml", SEQ2SEQ + SWEEP)
    write_config(workdir / "bad.toml", 'model_name = "nosuchnet"\n')
    # the default space draws feature_win up to 512, longer than the toy events: narrow it
    write_config(workdir / "lin.toml", 'model_name = "linear"\n[sweep]\nfeature_win = [16, 32, 8]\n')

    def run(*args: str) -> tuple[int, str]:
        return in_process(capsys, monkeypatch, workdir, "sweep", *args, "--trials", "1", "--data", "toy.npz")

    assert_one_line_error(run("bad.toml"), "nosuchnet")
    assert_one_line_error(run("sweep.toml", "--storage", f"sqlite:///{workdir}/no/such/dir/x.db"), "--storage")
    assert_one_line_error(run("sweep.toml", "--storage", "nosuchdialect://x"), "--storage")
    code, err = run("lin.toml", "--study", "shared")
    assert code == 0, err
    assert_one_line_error(run("sweep.toml", "--study", "shared"), "shared", "search space")


BUDGET_SWEEP = """
[sweep]
feature_win = [64, 64]
embedding = [6, 6]
hidden_size = [8, 96, 88]
num_layers = [1, 1]
attention_heads = [1, 1]
batch_size = [32]
decimate = [1, 4]
"""


@pytest.mark.slow
def test_budgeted_sweep_rejects_before_training_and_writes_the_measured_front(
    workdir: Path, capsys, monkeypatch
) -> None:
    from flapinv.firmware_sim.build import have_arm_toolchain, have_qemu
    from flapinv.studies.front import dominated

    if not (have_arm_toolchain() and have_qemu()):
        pytest.skip("arm-none-eabi-gcc and qemu-system-arm measure the front")
    write_config(workdir / "budget.toml", SEQ2SEQ + BUDGET_SWEEP)
    code, err = in_process(
        capsys,
        monkeypatch,
        workdir,
        "sweep",
        "budget.toml",
        "--trials",
        "4",
        "--data",
        "toy.npz",
        "--grid",
        "--target",
        "cortex-m4",
        "--latency-ms",
        "4",
    )
    assert code == 0, err
    rep = json.loads((workdir / "out" / "sweep" / "budget-front.json").read_text())
    trained = {p["trial"]: p for p in rep["trials"]}
    # hidden 96 without decimation is ~60 ms on the M4F: costed and rejected, never trained
    assert rep["rejected_before_training"] >= 1
    assert all(p["ms"] <= 4 for p in trained.values())
    assert not any(p["params"]["hidden_size"] == 96 and p["params"]["decimate"] == 1 for p in trained.values())
    runs = sorted((workdir / "out" / "sweep" / "budget").glob("trial-????"))
    assert len(runs) == len(trained) and all((r.with_suffix(".toml")).exists() for r in runs)
    front = [trained[n] for n in rep["front"]]
    assert front and all(not dominated(p, q) for p in front for q in trained.values())
    for p in front:
        m = p["measured"]
        # the cost model's prediction within its stated tolerance of QEMU's exact count
        assert abs(m["measured_instructions"] - p["predicted_instructions"]) <= 0.1 * m["measured_instructions"]
        assert m["int8_test_mae_median"] > 0 and p["train_command"].startswith("flapinv train ")
    md = (workdir / "out" / "sweep" / "budget-front.md").read_text()
    assert "rejected before training" in md and (workdir / "out" / "sweep" / "budget-front.png").stat().st_size > 1000


def test_benchmark_closed_loop_flies_vehicle_models_and_names_why_others_cannot(
    tmp_path: Path, capsys, monkeypatch
) -> None:
    save_dataset(make_toy_dataset(n_events=12, seed=1, fs=5000.0), tmp_path / "toy5k.npz")
    save_dataset(make_toy_dataset(), tmp_path / "toy1k.npz")
    (tmp_path / "cfg").mkdir()
    write_config(tmp_path / "cfg" / "toy-seq2seq-asl.toml", SEQ2SEQ)
    for data, flies in (("toy5k.npz", True), ("toy1k.npz", False)):
        code, err = in_process(
            capsys,
            monkeypatch,
            tmp_path,
            "benchmark",
            "--dataset",
            "toy",
            "--preset",
            "quick",
            "--data",
            data,
            "--configs",
            "cfg",
            "--models",
            "seq2seq-asl",
            "--results",
            f"res-{data}",
            "--out",
            f"out-{data}",
            "--latency-repeats",
            "2",
            "--closed-loop",
        )
        assert code == 0, err
        res = json.loads((tmp_path / f"res-{data}" / "toy-quick.json").read_text())
        rec = res["models"][0]
        assert rec["round_trip"] is None  # the toy data carries no simulator physics
        md = (tmp_path / f"res-{data}" / "toy-quick.md").read_text()
        assert "pair hover: wrench error / attitude RMS" in md
        if flies:
            for name in ("hover", "step-roll"):
                s = rec["closed_loop"]["scenarios"][name]
                assert s["wrench_error"] > 0 and 0 < s["attitude_rms_deg"] < 90
        else:
            assert "5000 Hz" in rec["closed_loop"]["error"] and "cannot fly" in md


@pytest.mark.slow
def test_benchmark_over_seeds_reports_spread_and_workers_share_the_grid(workdir: Path, capsys, monkeypatch) -> None:
    args = [*TOY_BENCHMARK, "--seeds", "2"]
    code, err = in_process(capsys, monkeypatch, workdir, *args)
    assert code == 0, err
    res = json.loads((workdir / "res" / "toy-quick-seeds.json").read_text())
    seeds = res["seeds"]
    assert len(seeds) == 2 and seeds[1] == seeds[0] + 1
    for m in res["models"]:
        per_seed = [m["per_seed"][str(s)]["mae_median"] for s in seeds]
        assert m["mae_median"]["mean"] == pytest.approx(sum(per_seed) / 2)
        assert m["mae_median"]["min"] == min(per_seed) and m["mae_median"]["max"] == max(per_seed)
    assert len({tuple(j["per_event"][0]) for j in res["jobs"] if j["model"] == "linear"}) == 2  # seeds differ
    vs = res["models"][1]["vs_reference"]
    test_events = {j["seed"]: len(j["per_event"]) for j in res["jobs"] if j["model"] == "linear"}
    assert vs["pairs"] == sum(test_events.values()) and 0 <= vs["seeds_won"] <= 2
    assert (workdir / "res" / "toy-quick-seeds.png").stat().st_size > 1000
    assert "± " in (workdir / "res" / "toy-quick-seeds.md").read_text()

    # Two workers on one Optuna storage: the grid is run once, the report is the same.
    cmd = [
        sys.executable,
        "-m",
        "flapinv.studies.cli",
        *args[:-4],
        "--results",
        "res2",
        "--seeds",
        "2",
        "--storage",
        "grid.db",
        "--out",
        "shared",
    ]
    workers = [
        subprocess.Popen(cmd, cwd=workdir, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)
    ]
    outs = [w.communicate(timeout=300) for w in workers]
    assert all(w.returncode == 0 for w in workers), outs
    runs = sorted(p.name for p in (workdir / "shared" / "toy-quick-seeds").iterdir() if p.is_dir())
    assert runs == [f"{m}-s{s}" for m in ("linear", "seq2seq-asl") for s in seeds]
    shared = json.loads((workdir / "res2" / "toy-quick-seeds.json").read_text())
    assert [m["mae_median"] for m in shared["models"]] == [m["mae_median"] for m in res["models"]]
