"""The demo report: ``report/index.md`` with its PNGs, and a self-contained ``report/index.html``.

Built from what the stages wrote (dataset summaries and plots, the run's metrics and evaluation,
the export report, the firmware report, the closed-loop metrics and plots, the HIL replay
summary), as a list of blocks rendered twice: Markdown (images as files next to it) and HTML
(images inlined as base64 data URIs, so the one file renders anywhere). Every figure and table
names the command that reproduces it. The HTML sets ``data-images`` / ``data-images-loaded`` on
``<body>`` after loading, which the test reads from headless Chromium.
"""

from __future__ import annotations

import base64
import html
import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flapinv.atomic import atomic_path, write_text_atomic
from flapinv.demo.pipeline import CONTROL_CONFIG, DATASETS, FIRMWARE_TARGET, FIXTURE, SCENARIOS, YAW_CONFIG, Paths
from flapinv.errors import FlapinvError
from flapinv.studies.tables import fmt
from flapinv.train.control import in_the_loop

CONTROLLER_ROWS = ("learned", "learned-calibrated", "qs-inversion", "lookup")
"""The closed-loop rows of the report (then the control), in this order."""
CONTROLLER_LABELS = {
    "learned": "learned (the model's own answer)",
    "learned-calibrated": "learned, sweep-calibrated",
    "control": "control (1 epoch on 1/256 of the windows)",
}

PARITY_ORDER = (
    "pytorch_fp32",
    "pytorch_deploy_form",
    "onnx_fp32",
    "c_fp32",
    "onnx_int8",
    "golden_int8",
    "c_int8",
    "c_int8_fast",
)


def _rel(path: Path) -> str:
    """``path`` relative to the working directory when inside it (commands to paste from there)."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


@dataclass
class Block:
    """``kind`` heading | text | table | image | code, with ``data``."""

    kind: str
    data: Any


def _read(path: Path) -> dict[str, Any]:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise FlapinvError(f"report: cannot read {path} ({exc}); rerun the stage that writes it") from None


def _f(v: Any, spec: str = ".4f") -> str:
    return fmt(v, spec)


def _command(text: str) -> Block:
    return Block("code", text)


def training_curve(run: Path, out: Path) -> Path:
    """Train and validation loss per epoch of a run (``metrics.jsonl``) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines() if line.strip()]
    fig, ax = plt.subplots(figsize=(6, 3.2), dpi=110)
    ax.plot([r["epoch"] for r in rows], [r["train_loss"] for r in rows], "o-", label="train")
    ax.plot([r["epoch"] for r in rows], [r["val_loss"] for r in rows], "s-", label="validation")
    ax.set_xlabel("epoch")
    ax.set_ylabel("L1 loss (normalized targets)")
    ax.set_title(f"{run.name}: training curve")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    with atomic_path(out, suffix=".png") as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return out


def build(p: Paths) -> tuple[list[Block], list[Path]]:
    """The report's blocks and the image files it refers to (copied into ``p.report``)."""
    b: list[Block] = []
    images: list[Path] = []
    rep = p.report

    def image(src: Path, name: str, caption: str, command: str | None) -> None:
        dst = rep / name
        if Path(src) != dst:
            shutil.copyfile(src, dst)
        images.append(dst)
        b.append(Block("image", (name, caption)))
        if command:
            b.append(_command(command))

    b.append(Block("heading", (1, "flapinv end-to-end report")))
    b.append(
        Block(
            "text",
            "Every stage of `flapinv demo` on the embedded default data (simulated datasets; see "
            "the README for real recordings). Each figure and table gives the command that "
            "reproduces it; `flapinv demo` reruns only stages whose inputs changed.",
        )
    )
    b.append(Block("heading", (2, "Datasets")))
    for ds in DATASETS:
        b.append(Block("code", (p.data / f"{ds}.txt").read_text().strip()))
        image(
            p.data / f"{ds}.png",
            f"dataset-{ds}.png",
            f"{ds}, event 0: forces and kinematics",
            f"flapinv data info {ds}; flapinv data plot {ds} --event 0 -o dataset-{ds}.png",
        )

    b.append(Block("heading", (2, "Training: Seq2Seq + ASL, bench-air, quick preset")))
    image(
        training_curve(p.run, rep / "training-curve.png"),
        "training-curve.png",
        "train and validation loss",
        f"flapinv train configs/bench-air-seq2seq-asl.toml --preset quick --out {_rel(p.run)}",
    )

    ev = _read(p.run / "eval" / "test.json")
    base = ev["baseline_train_mean"]
    pa_mean, pa_med = ev["mae_per_angle_mean"], ev["mae_per_angle_median"]
    b.append(Block("heading", (2, "Test MAE")))
    rows = [
        [
            "Seq2Seq+ASL (quick)",
            _f(ev["mae_mean"]),
            _f(ev["mae_median"]),
            _f(pa_mean["stroke"]),
            _f(pa_mean["elevation"]),
            _f(pa_mean["pitch"]),
            f"{ev['n_parameters']:,}",
        ],
        ["training-mean baseline", _f(base["mae_mean"]), _f(base["mae_median"]), "", "", "", "0"],
    ]
    for name, path in (
        ("Seq2Seq+ASL embedded, same instants", p.embedded_run),
        ("Seq2Seq+ASL (quick), same instants", p.run),
    ):
        com = _read(path / "eval" / "test-common.json")
        rows.insert(
            len(rows) - 1,
            [
                name,
                _f(com["mae_mean"]),
                _f(com["mae_median"]),
                _f(com["mae_per_angle_mean"]["stroke"]),
                _f(com["mae_per_angle_mean"]["elevation"]),
                _f(com["mae_per_angle_mean"]["pitch"]),
                f"{com['n_parameters']:,}",
            ],
        )
    b.append(
        Block(
            "table", (["model", "mean MAE [rad]", "median MAE [rad]", "φ mean", "θ mean", "ψ mean", "parameters"], rows)
        )
    )
    b.append(
        Block(
            "text",
            f"{ev['events']} test events; batch-1 latency p50 {ev['latency_batch1']['p50_ms']:.2f} ms, "
            f"p99 {ev['latency_batch1']['p99_ms']:.2f} ms (PyTorch, one thread). Per-angle medians "
            f"φ {_f(pa_med['stroke'])}, θ {_f(pa_med['elevation'])}, ψ {_f(pa_med['pitch'])} rad.",
        )
    )
    b.append(
        Block(
            "text",
            "The embedded model sees the same raw window through its decimating front end but "
            "predicts the kinematics at a later lag (intersect); the 'same instants' rows score both "
            "models at the test instants where each has a window (`--common-with`).",
        )
    )
    b.append(
        _command(
            f"flapinv evaluate {_rel(p.run)}; flapinv evaluate {_rel(p.embedded_run)} --common-with "
            f"{_rel(p.run)}; flapinv evaluate {_rel(p.run)} --common-with {_rel(p.embedded_run)}"
        )
    )
    image(
        p.run / "eval" / "test_prediction.png",
        "prediction.png",
        "predicted vs true kinematics, test events",
        f"flapinv evaluate {_rel(p.run)}",
    )

    b.append(Block("heading", (2, "Export: ONNX and C")))
    for name, path in (("quick", p.export), ("embedded", p.embedded_export)):
        er = _read(path / "report.json")
        par = er["parity"]
        rows = [
            [
                k,
                _f(par[k].get("max_abs_err"), ".3g"),
                _f(par[k].get("test_median_mae")),
                "bit-identical" if par[k].get("vs_golden", {}).get("all_identical") else "",
            ]
            for k in sorted(par, key=lambda k: PARITY_ORDER.index(k) if k in PARITY_ORDER else 99)
        ]
        b.append(
            Block(
                "text",
                f"**{name}** ({path.name}): {er['macs']['total']:,} MACs per window; int8 constants "
                f"{er['weights_bytes']['int8']['total']:,} B vs fp32 "
                f"{er['weights_bytes']['fp32_c_arrays']:,} B; "
                f"checks: {'all pass' if all(er['checks'].values()) else er['checks']}.",
            )
        )
        b.append(
            Block(
                "table", (["path", "max abs err vs PyTorch [rad]", "test median MAE [rad]", "C int8 vs golden"], rows)
            )
        )
        b.append(_command(f"flapinv-export --int8 {_rel(path.parent.parent / 'runs' / path.name)} -o {_rel(path)}"))

    fw = _read(p.firmware)
    t = fw["timing"]
    b.append(Block("heading", (2, f"Firmware: embedded model on {fw['device']}")))
    b.append(
        Block(
            "table",
            (
                ["budget", "need", "limit", "unit", "ok"],
                [
                    [it["name"], f"{it['need']:,.0f}", f"{it['limit']:,.0f}", it["unit"], "yes" if it["ok"] else "NO"]
                    for it in fw["budget"]
                ],
            ),
        )
    )
    b.append(
        Block(
            "text",
            f"{fw['windows']} test windows; {t['instructions_per_inference_max']:,} instructions per "
            f"inference (worst window, QEMU -icount) → {t['ms_per_inference_est']:.2f} ms at "
            f"{t['clock_hz'] / 1e6:.0f} MHz with CPI {t['cpi']}; deadline misses "
            f"{fw['deadline']['misses']}; parity vs golden: "
            f"{'bit-identical' if fw['parity_vs_golden']['ok'] else 'DIFFERS'}. Verdict: "
            f"**{'fits the budget' if fw['fits_budget'] else 'over budget'}**.",
        )
    )
    b.append(
        _command(
            f"flapinv firmware run {_rel(p.embedded_export)} --target {FIRMWARE_TARGET} --events test --check-budget"
        )
    )

    b.append(
        Block("heading", (2, "Controller: the MCU model on bench-air-control, closed loop against the physics plant"))
    )
    cev = _read(p.control_run / "eval" / "test.json")
    trip = cev["round_trip"]
    b.append(
        Block(
            "text",
            f"The MCU preset trained on bench-air-control (controller-grade data: long steady "
            f"segments near the vehicle's 12 Hz and K 0.5, offsets, manoeuvres): test median MAE "
            f"{_f(cev['mae_median'])} rad; force round trip (predicted kinematics through the "
            f"physics, {trip['wingbeats']} wingbeats) lift error "
            f"{trip['lift_error_mN']['mean']:.3f} mN, "
            f"force error {100 * trip['force_error_rel']['mean']:.0f} % of the wingbeat-mean force.",
        )
    )
    b.append(
        _command(
            f"flapinv train configs/{CONTROL_CONFIG.name} --preset quick --out {_rel(p.control_run)}; "
            f"flapinv evaluate {_rel(p.control_run)} --round-trip"
        )
    )
    rows = []
    ratios = []
    for sc in SCENARIOS:
        for ctl in (*CONTROLLER_ROWS, "control"):
            m = _read((p.sim_control / f"{sc}-learned" if ctl == "control" else p.sim / f"{sc}-{ctl}") / "metrics.json")
            if ctl == "learned":
                trained = m["wrench"]["tracking_error"]
            elif ctl == "control":
                ratios.append((sc, *in_the_loop(trained, m["wrench"]["tracking_error"])))
            rows.append(
                [
                    sc,
                    CONTROLLER_LABELS.get(ctl, ctl),
                    _f(m["wrench"]["tracking_error"], ".3f"),
                    _f(m["attitude"]["angle_rms_deg"], ".2f"),
                    _f(m["attitude"]["angle_max_deg"], ".2f"),
                    _f(m["settling_time_s"], ".2f"),
                    str(m["allocation"]["fallbacks"]),
                    str(m["policy"]["nan_fallbacks"]),
                    _f(m["speed"]["x_real_time"], ".1f"),
                ]
            )
    b.append(
        Block(
            "table",
            (
                [
                    "scenario",
                    "controller",
                    "wrench tracking error",
                    "attitude RMS [deg]",
                    "max [deg]",
                    "settling [s]",
                    "alloc fallbacks",
                    "policy NaN fallbacks",
                    "× real time",
                ],
                rows,
            ),
        )
    )
    cal = _read(p.sim / f"{SCENARIOS[0]}-learned-calibrated" / "metrics.json")["policy"].get("calibration")
    b.append(
        Block(
            "text",
            "The learned row is the model's own answer: its stroke predictions at 8 phases of each "
            "wingbeat decoded by the stroke formula, nothing fitted on the plant. Control: the same "
            "config trained 1 epoch on 1/256 of the windows, flown the same way; its wrench error is "
            + ", ".join(f"×{r:.1f} the learned row's in {sc} ({v})" for sc, r, v in ratios)
            + "."
            + (
                f" The sweep-calibrated row maps the answer through a calibration fitted on the plant's "
                f"steady templates (the raw answer ≈ {cal['slope']:.2f}·Φ + {cal['intercept_deg']:.1f}°, "
                f"largest correction {cal['max_correction_deg']:.1f}°): a correction of the plant's, not the "
                "model."
                if cal
                else ""
            )
            + " benchmarks/results/controller/ has the comparison over three seeds, with int8.",
        )
    )
    for sc in SCENARIOS:
        for fig in ("attitude", "wrench"):
            image(p.sim / f"{sc}-learned" / f"{fig}.png", f"sim-{sc}-{fig}.png", f"{sc}: {fig}", None)
    b.append(
        _command(
            f"flapinv simulate --scenario {','.join(SCENARIOS)} --controller all "
            f"--model {_rel(p.control_run)} --out {_rel(p.sim)}; "
            f"flapinv train configs/{CONTROL_CONFIG.name} --preset quick --control --out {_rel(p.control_model)}; "
            f"flapinv simulate --scenario {','.join(SCENARIOS)} --controller learned "
            f"--model {_rel(p.control_model)} --no-plots --out {_rel(p.sim_control)}"
        )
    )

    b.append(Block("heading", (2, "Yaw turn with split-cycle strokes: the MCU model on bench-air-split")))
    b.append(
        Block(
            "text",
            "The pair cannot yaw with symmetric strokes; a split-cycle stroke (one half-stroke faster "
            "than the other, δ) can. The same MCU preset trained on bench-air-split is asked for the "
            "kinematics of split-cycle force windows and decodes δ from its predictions "
            "(docs/learned-policy.md §8); the quasi-steady inversion and the lookup table fly symmetric "
            "strokes. benchmarks/results/controller/yaw/ has the comparison over three seeds.",
        )
    )
    yaw_rows = []
    yaw_rms = {}
    for ctl in (*CONTROLLER_ROWS, "control"):
        m = _read(
            p.yaw_sim_control / "metrics.json" if ctl == "control" else p.yaw_sim / f"yaw-turn-{ctl}" / "metrics.json"
        )
        att = m["attitude"]
        yaw_rms[ctl] = att["rms_deg"]["yaw"]
        split = m["policy"].get("split_cycle") or {}
        yaw_rows.append(
            [
                CONTROLLER_LABELS.get(ctl, ctl),
                _f(att["rms_deg"]["yaw"], ".2f"),
                _f(att["wingbeat_mean_rms_deg"]["yaw"], ".2f"),
                _f(att["rms_deg"]["roll"], ".2f"),
                _f(att["angle_rms_deg"], ".2f"),
                _f(split.get("flown_rms", 0.0), ".3f"),
            ]
        )
    b.append(
        Block(
            "table",
            (
                [
                    "controller",
                    "yaw RMS [deg]",
                    "wingbeat-mean yaw RMS [deg]",
                    "roll RMS [deg]",
                    "attitude RMS [deg]",
                    "flown split δ RMS",
                ],
                yaw_rows,
            ),
        )
    )
    yaw_ratio, yaw_verdict = in_the_loop(yaw_rms["learned"], yaw_rms["control"])
    b.append(
        Block(
            "text",
            f"The learned row flies the model's own split answer (δ from its predicted stroke's half-stroke "
            f"timing); the control's yaw RMS is ×{yaw_ratio:.1f} the learned row's ({yaw_verdict}).",
        )
    )
    image(p.yaw_sim / "yaw-turn-learned" / "attitude.png", "sim-yaw-turn-attitude.png", "yaw turn: attitude", None)
    b.append(
        _command(
            f"flapinv train configs/{YAW_CONFIG.name} --preset quick --out {_rel(p.yaw_run)}; "
            f"flapinv simulate --scenario yaw-turn --controller all --model {_rel(p.yaw_run)} --out {_rel(p.yaw_sim)}; "
            f"flapinv train configs/{YAW_CONFIG.name} --preset quick --control --out {_rel(p.yaw_control)}; "
            f"flapinv simulate --scenario yaw-turn --controller learned --model {_rel(p.yaw_control)} "
            f"--no-plots --out {_rel(p.yaw_sim_control)}"
        )
    )

    h = _read(p.hil)
    hb = h["bridge"]
    b.append(Block("heading", (2, f"HIL replay: {FIXTURE.name} fixture through the MAVLink bridge (lockstep)")))
    g = h.get("golden", {})
    b.append(
        Block(
            "table",
            (
                [
                    "simulated s",
                    "× real time",
                    "setpoints",
                    "wing commands",
                    "bad frames",
                    "failsafe entries",
                    "golden outputs compared",
                    "differences",
                    "verdict",
                ],
                [
                    [
                        _f(h["simulated_s"], ".2f"),
                        _f(h["x_real_time"], ".1f"),
                        str(hb["setpoints"]),
                        str(h["wing_commands"]),
                        str(hb["bad_frames"]),
                        str(hb["failsafe_events"]),
                        str(g.get("compared", "–")),
                        str(len(g.get("differences", []))),
                        "OK" if h["ok"] else "REGRESSION",
                    ]
                ],
            ),
        )
    )
    b.append(_command(f"flapinv hil replay {_rel(FIXTURE)} --lockstep"))
    return b, images


def stage_table(states: list[dict]) -> Block:
    return Block(
        "table",
        (
            ["stage", "seconds (when it last ran)", "log"],
            [[s["stage"], f"{s['seconds']:.0f}", _rel(Path(s.get("log", "")))] for s in states],
        ),
    )


def to_markdown(blocks: list[Block]) -> str:
    out: list[str] = []
    for blk in blocks:
        if blk.kind == "heading":
            out.append("#" * blk.data[0] + " " + blk.data[1])
        elif blk.kind == "text":
            out.append(blk.data)
        elif blk.kind == "code":
            out.append("```\n" + blk.data + "\n```")
        elif blk.kind == "image":
            out.append(f"![{blk.data[1]}]({blk.data[0]})")
        elif blk.kind == "table":
            head, rows = blk.data
            out.append(
                "\n".join(
                    ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
                    + ["| " + " | ".join(r) + " |" for r in rows]
                )
            )
    return "\n\n".join(out) + "\n"


def _inline(text: str) -> str:
    """HTML of one text line with ``code`` and **bold** spans."""
    parts = html.escape(text).split("`")
    s = "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))
    bold = s.split("**")
    return "".join(f"<b>{p}</b>" if i % 2 else p for i, p in enumerate(bold))


def to_html(blocks: list[Block], image_dir: Path) -> str:
    body: list[str] = []
    for blk in blocks:
        if blk.kind == "heading":
            body.append(f"<h{blk.data[0]}>{html.escape(blk.data[1])}</h{blk.data[0]}>")
        elif blk.kind == "text":
            body.append(f"<p>{_inline(blk.data)}</p>")
        elif blk.kind == "code":
            body.append(f"<pre>{html.escape(blk.data)}</pre>")
        elif blk.kind == "image":
            data = base64.b64encode((image_dir / blk.data[0]).read_bytes()).decode()
            body.append(
                f'<figure><img alt="{html.escape(blk.data[1])}" src="data:image/png;base64,{data}">'
                f"<figcaption>{html.escape(blk.data[1])}</figcaption></figure>"
            )
        elif blk.kind == "table":
            head, rows = blk.data
            body.append(
                "<table><tr>"
                + "".join(f"<th>{html.escape(h)}</th>" for h in head)
                + "</tr>"
                + "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in rows)
                + "</table>"
            )
    style = (
        "body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em;line-height:1.4}"
        "table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #bbb;padding:.2em .5em;"
        "text-align:right}th{background:#eee}pre{background:#f6f6f6;padding:.5em;overflow-x:auto}"
        "img{max-width:100%}figure{margin:1em 0}figcaption{color:#555;font-size:.9em}"
    )
    script = (
        "window.addEventListener('load',function(){var im=document.images,n=0;for(var i=0;i<im.length;i++)"
        "{if(im[i].complete&&im[i].naturalWidth>0)n++;}document.body.setAttribute('data-images',im.length);"
        "document.body.setAttribute('data-images-loaded',n);});"
    )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>flapinv report</title>'
        f"<style>{style}</style><script>{script}</script></head><body>\n" + "\n".join(body) + "\n</body></html>\n"
    )


def write_report(p: Paths, states: list[dict] | None = None) -> Path:
    """Write ``report/index.md`` (+ PNGs) and ``report/index.html``; returns the HTML path."""
    p.report.mkdir(parents=True, exist_ok=True)
    blocks, _ = build(p)
    state_dir = p.out / "demo" / "state"
    states = states or sorted(
        (json.loads(f.read_text()) for f in state_dir.glob("*.json")), key=lambda s: s.get("order", 0)
    )
    if states:
        blocks += [Block("heading", (2, "Stages")), stage_table(states)]
    write_text_atomic(p.report / "index.md", to_markdown(blocks))
    write_text_atomic(p.report / "index.html", to_html(blocks, p.report))
    return p.report / "index.html"
