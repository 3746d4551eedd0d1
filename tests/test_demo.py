"""``flapinv demo`` machinery: cached stages, --from, failures that name stage, cause and log; the
HTML report renders in headless Chromium with every image loaded."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from flapinv.demo import browser
from flapinv.demo.report import Block, to_html, to_markdown
from flapinv.demo.stages import Command, Runner, Stage
from flapinv.errors import FlapinvError

pytestmark = pytest.mark.slow  # stages run in subprocesses; one renders the report in Chromium


def _writer(path: Path, text: str) -> Command:
    return Command((sys.executable, "-c", f"import pathlib; pathlib.Path({str(path)!r}).write_text({text!r})"))


def _stages(tmp: Path, inp: Path, fail: bool = False) -> list[Stage]:
    second = (
        (Command((sys.executable, "-c", "import sys; print('boom: the cause'); sys.exit(3)")),)
        if fail
        else (_writer(tmp / "b.txt", "b"),)
    )
    return [
        Stage("first", "writes a", (_writer(tmp / "a.txt", "a"),), inputs=(inp,), outputs=(tmp / "a.txt",)),
        Stage("second", "writes b", second, outputs=(tmp / "b.txt",)),
        Stage("third", "writes c", (_writer(tmp / "c.txt", "c"),), outputs=(tmp / "c.txt",)),
    ]


def test_stages_are_cached_and_rerun_when_inputs_change(tmp_path: Path) -> None:
    inp = tmp_path / "config.toml"
    inp.write_text("x = 1")
    lines: list[str] = []
    run = Runner(_stages(tmp_path, inp), tmp_path / "out", log=lines.append)
    run.run()
    assert all("done in" in ln for ln in lines if "done" in ln) and sum("running" in ln for ln in lines) == 3
    lines.clear()
    run.run()
    assert sum("cached" in ln for ln in lines) == 3
    lines.clear()
    run.run("second")
    stages = [ln for ln in lines if "[" in ln and ("cached" in ln or "running" in ln)]
    assert [("cached" in ln) for ln in stages] == [True, False, False]
    lines.clear()
    inp.write_text("x = 2")  # an input changes: that stage and everything after it rerun
    run.run()
    assert sum("running" in ln for ln in lines) == 3
    lines.clear()
    (tmp_path / "c.txt").unlink()  # a missing output reruns its stage
    run.run()
    assert sum("running" in ln for ln in lines) == 1


def test_a_failed_stage_names_itself_the_cause_and_the_log_and_keeps_earlier_results(tmp_path: Path) -> None:
    inp = tmp_path / "config.toml"
    inp.write_text("x = 1")
    out = tmp_path / "out"
    with pytest.raises(FlapinvError) as err:
        Runner(_stages(tmp_path, inp, fail=True), out, log=lambda s: None).run()
    msg = str(err.value)
    assert "'second'" in msg and "boom: the cause" in msg and str(out / "demo" / "logs" / "second.log") in msg
    assert json.loads((out / "demo" / "state" / "first.json").read_text())["stage"] == "first"
    assert not (out / "demo" / "state" / "second.json").exists() and (tmp_path / "a.txt").exists()
    lines: list[str] = []
    Runner(_stages(tmp_path, inp), out, log=lines.append).run()
    assert "cached" in lines[0] and sum("running" in ln for ln in lines) == 2
    with pytest.raises(FlapinvError, match="unknown stage"):
        Runner(_stages(tmp_path, inp), out).run("nope")


def _png(path: Path, seed: int) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot(np.random.default_rng(seed).standard_normal(50))
    fig.savefig(path)
    plt.close(fig)
    return path


def test_report_html_is_self_contained_and_every_image_loads_in_chromium(tmp_path: Path) -> None:
    for i in range(3):
        _png(tmp_path / f"f{i}.png", i)
    blocks = [
        Block("heading", (1, "report")),
        Block("text", "a `code` and **bold** line"),
        Block("table", (["a", "b"], [["1", "2"]])),
    ]
    blocks += [Block("image", (f"f{i}.png", f"figure {i}")) for i in range(3)]
    md = to_markdown(blocks)
    assert "![figure 2](f2.png)" in md and "| a | b |" in md
    page = tmp_path / "sub" / "index.html"
    page.parent.mkdir()
    page.write_text(to_html(blocks, tmp_path))  # no file references: images are inlined
    assert browser.images_loaded(page) == (3, 3)
    shot = browser.screenshot(page, tmp_path / "shot.png", height=900)
    assert shot.stat().st_size > 5000
    broken = tmp_path / "broken.html"
    broken.write_text(page.read_text().replace("base64,", "base64,AAAA", 1))
    assert browser.images_loaded(broken) == (3, 2)


def test_a_killed_stage_resumes_and_changed_inputs_start_over(tmp_path: Path) -> None:
    inp = tmp_path / "config.toml"
    inp.write_text("x = 1")
    owned = tmp_path / "run"
    flag = tmp_path / "fail-once"
    script = (
        "import pathlib, sys; r = pathlib.Path(sys.argv[1]); r.mkdir(exist_ok=True); "
        "(r / 'argv.txt').write_text(' '.join(sys.argv[3:])); flag = pathlib.Path(sys.argv[2]); "
        "sys.exit(0) if not flag.exists() else (flag.unlink(), sys.exit(1))"
    )
    stage = [
        Stage(
            "train",
            "resumable",
            (Command((sys.executable, "-c", script, str(owned), str(flag)), resumable=True),),
            inputs=(inp,),
            outputs=(owned / "argv.txt",),
            clean=(owned,),
        )
    ]
    owned.mkdir()
    flag.write_text("")
    (owned / "old-epoch").write_text("")
    with pytest.raises(FlapinvError):
        Runner(stage, tmp_path / "out", log=lambda s: None).run()
    assert (owned / "argv.txt").read_text() == ""  # fresh start: no --resume, old folder cleared
    assert not (owned / "old-epoch").exists()
    (owned / "partial-epoch").write_text("")
    Runner(stage, tmp_path / "out", log=lambda s: None).run()
    assert (owned / "argv.txt").read_text() == "--resume" and (owned / "partial-epoch").exists()
    inp.write_text("x = 2")
    Runner(stage, tmp_path / "out", log=lambda s: None).run()
    assert (owned / "argv.txt").read_text() == "" and not (owned / "partial-epoch").exists()
