"""Paired statistics, paper-style tables, ablation overrides and sweep helpers (no training)."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from scipy import stats

from flapinv.errors import FlapinvError
from flapinv.studies.ablate import apply_variant, resolved_model_args, variants
from flapinv.studies.benchmark import compare_to_reference, scaled_config
from flapinv.studies.stats import paired, share_won, wilcoxon_p
from flapinv.studies.sweep import default_space, resolve_space, toml_dumps, trial_config
from flapinv.studies.tables import benchmark_table, mark, rank_marks
from flapinv.train.config import config_from_dict, load_config


def test_wilcoxon_matches_scipy_on_per_event_arrays() -> None:
    rng = np.random.default_rng(1)
    for n in (6, 12, 40):
        a = rng.gamma(2.0, 0.02, n)
        b = a + rng.normal(0.004, 0.01, n)
        assert wilcoxon_p(a, b) == pytest.approx(float(stats.wilcoxon(a, b).pvalue), rel=1e-12)
        assert share_won(a, b) == pytest.approx(float(np.mean(a < b)))
    assert wilcoxon_p([0.1, 0.2], [0.1, 0.2]) == 1.0
    assert math.isnan(wilcoxon_p([], []))


def test_benchmark_comparison_pairs_events_by_id() -> None:
    rng = np.random.default_rng(2)
    ref, other = rng.uniform(0.01, 0.1, 9), rng.uniform(0.01, 0.1, 9)
    models = [
        {"model": "seq2seq-asl", "per_event": [{"event": i, "mae": float(v)} for i, v in enumerate(ref)]},
        {"model": "linear", "per_event": [{"event": i, "mae": float(v)} for i, v in reversed(list(enumerate(other)))]},
    ]
    compare_to_reference(models, "seq2seq-asl")
    vs = models[1]["vs_reference"]
    assert vs["wilcoxon_p"] == pytest.approx(float(stats.wilcoxon(ref, other).pvalue))
    assert vs["share_won"] == pytest.approx(float(np.mean(ref < other)))
    a, b = paired({1: 1.0, 2: 2.0, 3: 3.0}, {3: 30.0, 1: 10.0})
    assert a.tolist() == [1.0, 3.0] and b.tolist() == [10.0, 30.0]


def test_ranks_bold_best_underline_second() -> None:
    assert rank_marks([0.3, 0.1, 0.2, float("nan")]) == ["", "best", "second", ""]
    assert rank_marks([0.1, 0.1, 0.2]) == ["best", "best", "second"]
    assert mark("0.1", "best") == "**0.1**" and mark("0.2", "second") == "<u>0.2</u>" and mark("x", "") == "x"

    def model(name: str, mean: float, median: float) -> dict:
        return {
            "model": name,
            "mae_mean": mean,
            "mae_median": median,
            "mae_per_angle_mean": {"stroke": mean, "elevation": mean, "pitch": mean},
            "n_parameters": 1234,
            "latency_batch1": {"p50_ms": 0.5, "p99_ms": 0.9},
            "vs_reference": {"wilcoxon_p": 0.031, "share_won": 0.75},
        }

    table = benchmark_table([model("a", 0.2, 0.15), model("b", 0.1, 0.3), model("c", 0.3, 0.2)], "a")
    rows = {line.split(" | ")[0].strip("| "): line for line in table.splitlines()[2:]}
    assert "| **0.1000** | 0.3000 |" in rows["b"]
    assert "| <u>0.2000</u> | **0.1500** |" in rows["a"]
    assert "| 0.3000 | <u>0.2000</u> |" in rows["c"]
    assert "1,234" in rows["a"] and "0.031" in rows["a"] and "75 %" in rows["a"]


def test_ablation_variants_override_asl_flags_and_scale_cutoffs() -> None:
    cfg = load_config("configs/oil-bayiz-seq2seq-asl.toml", preset="quick")
    by_name = {name: over for name, _, over in variants()}
    cut = apply_variant(cfg, by_name["cutoff-210"], fs=25.0)
    assert cut.model_args["asl"]["freq_threshold"] == pytest.approx(210 * 25 / 5000)
    assert cut.model_args["asl"]["gate"] is True and cfg.model_args["asl"]["freq_threshold"] == 0.977
    assert apply_variant(cfg, by_name["gate-off"], 25.0).model_args["asl"]["gate"] is False
    assert apply_variant(cfg, by_name["phase-angle"], 25.0).model_args["asl"]["phase_encoding"] == "angle"
    assert apply_variant(cfg, by_name["asl-off"], 25.0).model_args["use_asl"] is False
    same = apply_variant(cfg, by_name["phase-sincos"], 25.0)
    assert resolved_model_args(same) == resolved_model_args(cfg)


def test_sweep_space_trial_config_and_toml_export() -> None:
    base = load_config("configs/bench-air-transformer.toml")
    space = default_space("transformer")
    assert {"n_heads", "head_dim", "e_layers", "d_layers", "feature_win", "batch_size"} <= set(space)
    s2s = default_space("seq2seq")
    assert s2s["embedding"][1:3] == [5, 50] and s2s["num_layers"][1:3] == [1, 3]
    assert s2s["attention_heads"][1:3] == [1, 10] and s2s["feature_win"][1:3] == [128, 512]
    cfg = trial_config(base, {"n_heads": 3, "head_dim": 4, "feature_win": 256, "targets_norm_method": "zscore"})
    assert cfg.model_args["d_model"] == 12 and cfg.feature_win == 256 and cfg.targets_norm_method == "zscore"
    again = config_from_dict(tomllib.loads(toml_dumps(cfg.to_dict())))
    assert again == cfg
    assert resolve_space("seq2seq", {"feature_win": [16, 32]}, "c")["feature_win"] == ["int", 16, 32, 1]
    with pytest.raises(FlapinvError, match="not a search parameter"):
        resolve_space("linear", {"embedding": [5, 6]}, "c")


def test_scaled_config_widens_seq2seq_and_transformer() -> None:
    s2s = scaled_config(load_config("configs/bench-air-seq2seq-asl.toml"), 2.0)
    assert s2s.model_args["enc_hidden_size"] == 220 and s2s.model_args["dec_embedding_size"] == 20
    tr = scaled_config(load_config("configs/oil-bayiz-transformer.toml"), 0.5)
    assert tr.model_args["d_model"] == 8 and tr.model_args["d_model"] % tr.model_args["n_heads"] == 0
