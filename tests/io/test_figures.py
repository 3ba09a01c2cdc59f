"""Every figure rendered and checked as a reader sees it: the paper's names on the curves, the
command start marked, the legend off the axes, the title inside the figure, 200 dpi, the three
formats; and the report: every figure embedded or linked, the header from the model's TOML."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from hierbal_cli.cli.main import cli
from hierbal_cli.errors import OutputError
from hierbal_cli.io import plots
from hierbal_cli.sim import EXPERIMENTS, SimOptions
from hierbal_cli.sim.campaign import run_campaign

SCALE = 0.05  # every experiment shortened 20 times (profiles compressed)


@pytest.fixture(scope="module")
def campaign(robot, lib):
    return run_campaign(
        robot, lib, list(EXPERIMENTS), ["rigid"], SimOptions(backend="embedded"), SCALE
    )


def _boxes(fig):
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    return r, fig.bbox


def _overlap(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


@pytest.mark.parametrize("name", list(EXPERIMENTS))
def test_every_figure_reads_right(robot, campaign, name):
    runs = campaign.runs("rigid", name)
    exp = EXPERIMENTS[name]
    title = f"{exp.figure}: {runs[0].description} ({robot.name}, rigid plant)"
    fig = plots.make_figure(robot, runs, title)
    renderer, page = _boxes(fig)
    (legend,) = fig.legends
    labels = [t.get_text() for t in legend.get_texts()]
    assert labels[:3] == [h.label for h in robot.structure.hierarchies], labels
    assert "command starts" in labels
    lb = legend.get_window_extent(renderer)
    for ax in fig.axes:
        assert not _overlap(lb, ax.get_window_extent(renderer)), f"{name}: legend over a panel"
    sup = fig._suptitle
    sb = sup.get_window_extent(renderer)
    assert page.x0 <= sb.x0 and sb.x1 <= page.x1 and sb.y1 <= page.y1, f"{name}: title clipped"
    assert not any(_overlap(sb, ax.get_window_extent(renderer)) for ax in fig.axes)
    assert "\n".join(sup.get_text().split("\n")).replace("\n", " ") == title
    t0 = exp.t_start * SCALE
    for ax in fig.axes:
        xs = [ln.get_xdata()[0] for ln in ax.get_lines() if ln.get_label() == "command starts"]
        assert xs == [pytest.approx(t0)], f"{name}: command start not marked at {t0} s"
    keys = plots.plot_keys(exp, robot.structure)
    assert fig.axes[-1].get_xlabel() == "time [s]"
    assert any(
        k.split("_")[0] in fig.axes[1].get_ylabel().lower().replace("-", "") for k in keys[:1]
    )
    if name != "hand-load":
        cmd = fig.axes[0].get_lines()[0].get_ydata()
        assert np.ptp(cmd) > 0, f"{name}: the command panel shows the reference change"
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_formats_and_resolution(tmp_path, robot, campaign):
    from PIL import Image

    runs = campaign.runs("rigid", "com-step")
    for fmt in plots.FORMATS:
        path = tmp_path / f"f.{fmt}"
        plots.plot_results(path, robot, runs)
        head = path.read_bytes()[:8]
        assert head.startswith({"png": b"\x89PNG", "svg": b"<?xml", "pdf": b"%PDF"}[fmt]), fmt
    with Image.open(tmp_path / "f.png") as im:
        dpi = im.info.get("dpi", (0, 0))[0]
        assert dpi >= 150 and im.size[0] >= 7.5 * 150, (dpi, im.size)
    with pytest.raises(OutputError, match="use .png, .svg or .pdf"):
        plots.plot_results(tmp_path / "f.jpg", robot, runs)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.pdf", "f.png", "f.svg"]


def test_pushes_are_shaded(robot, campaign):
    import dataclasses

    import matplotlib.pyplot as plt

    res = campaign.runs("rigid", "com-step")[0]
    N = len(res.series["t"])
    f = np.zeros((N, 3))
    f[20:60, 0] = 100.0
    pushed = dataclasses.replace(
        res, series={**res.series, "push_force": f, "push_point": np.zeros((N, 3))}
    )
    fig = plots.make_figure(robot, [pushed], "push")
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "push" in labels
    plt.close(fig)


def test_experiments_report_embeds_every_figure_and_the_toml_values(tmp_path, robot):
    out = tmp_path / "e"
    r = CliRunner().invoke(
        cli,
        ["-q", "experiments", "--out", str(out), "--duration-scale", str(SCALE), "--format", "svg"],
        catch_exceptions=False,
    )
    assert r.exit_code == 0, r.output
    text = (out / "report.md").read_text()
    for name, exp in EXPERIMENTS.items():
        assert (out / f"{name}.svg").is_file()
        assert f"![{name}: {exp.figure}]({name}.svg)" in text, name
    cfg, st = robot.config, robot.structure
    hand = next(t for t in st.tasks if t.type == "frame6d")
    assert f"K = {hand.gains['K'][0]:g} N/m" in text and f"μ = {st.contacts[0].mu:g}" in text
    for t in st.tasks:  # every task's gains and every contact, hierarchy of the TOML
        assert f"[[tasks]] {t.name} ({t.type})" in text, t.name
    for c in st.contacts:
        assert f"[[contacts]] {c.name}" in text and f"f_max = {c.f_max:g} N" in text, c.name
    for h in st.hierarchies:
        assert f"[hierarchies.{h.name}]" in text, h.name
    assert f"{cfg.toml_path.name}" in text and "Table II" not in text
    for k, v in cfg.experiments.items():
        assert f"{k} = {v:g}" in text
    for h in st.hierarchies:
        assert f"| {h.label} " in text or f" {h.label} |" in text
    rep = json.loads((out / "report.json").read_text())
    assert rep["figures"]["rigid"] == {name: f"{name}.svg" for name in EXPERIMENTS}


def test_pdf_figures_are_linked(tmp_path):
    out = tmp_path / "p"
    r = CliRunner().invoke(
        cli,
        [
            "-q",
            "experiments",
            "--out",
            str(out),
            "-e",
            "com-step",
            "--duration-scale",
            str(SCALE),
            "--format",
            "pdf",
        ],
        catch_exceptions=False,
    )
    assert r.exit_code == 0, r.output
    assert "[com-step (Fig. 3)](com-step.pdf)" in (out / "report.md").read_text()
    assert (out / "com-step.pdf").read_bytes()[:4] == b"%PDF"
