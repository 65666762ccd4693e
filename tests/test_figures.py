"""The report's figures have no drawing defects: every text inside its figure, no two tick labels on one
another, settings never broken inside a word, an all-zero variant's axis from 0 without an offset, no
label under the dashed mean line, CI wording and bands only where a variant has two rounds, and every
figure saying its n. Each check runs on every figure of two studies written into a real SQLite store: two
variants of three rounds with long names (one scoring nothing), and a single round."""

from __future__ import annotations

import matplotlib.pyplot as plt
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.text import Text
from mlflow.tracking import MlflowClient
from test_report import log_run

from analysis.report import figures_of
from analysis.runs import load_study
from analysis.study import analyse

LONG = "+experiment=cartpole optimizer.lr=0.000912 agent.gamma=0.98 replay.capacity=50000"
OTHERS = [
    "+experiment=cartpole optimizer.lr=0.00123 agent.gamma=0.99 replay.capacity=20000",
    "+experiment=cartpole optimizer.lr=0.00456 agent.gamma=0.97 replay.capacity=30000",
    "+experiment=cartpole optimizer.lr=0.0101 agent.gamma=0.995 replay.capacity=40000",
]
SHORT = {" ".join(v.split()[1:]) for v in [LONG, *OTHERS]}  # the legends' names: the shared word left out
RISING = [50.0 * (i % 11) for i in range(120)]


@pytest.fixture(scope="module")
def studies(tmp_path_factory):
    """study -> {figure key: Figure}: "four" (4 variants x 3 rounds, long names, LONG scoring nothing),
    "zero" (2 variants x 2 rounds, all scoring nothing), "high" (a mean near the axis's top, where a label
    beside the line was), "one" (a single round)."""
    root = tmp_path_factory.mktemp("figures")
    uri = f"sqlite:///{root / 'mlflow.db'}"
    client = MlflowClient(uri)
    experiment = client.create_experiment("cartpole", artifact_location=str(root / "art"))
    for seed in range(3):
        log_run(client, experiment, "four", LONG, seed, [0.0] * 120, 0.0)
        for k, variant in enumerate(OTHERS):
            log_run(client, experiment, "four", variant, seed, RISING, 300.0 + 50 * k + seed)
        log_run(client, experiment, "high", OTHERS[0], seed, [490.0 if seed == 0 else 500.0] * 60, 500.0)
    for seed in range(2):
        for variant in (LONG, OTHERS[0]):
            log_run(client, experiment, "zero", variant, seed, [0.0] * 50, 0.0)
    log_run(client, experiment, "one", OTHERS[0], 0, RISING, 450.0)
    names = ("four", "zero", "high", "one")
    drawn = {name: figures_of(analyse(load_study(client, name, tracking_uri=uri))) for name in names}
    yield {name: {key: fig for key, (fig, _) in found.items()} for name, found in drawn.items()}
    plt.close("all")


def _texts(fig) -> list[Text]:
    """The texts a reader sees: visible, not empty, and no label of a tick outside its axis's view (the
    pool of tick labels keeps some that are never drawn)."""
    fig.canvas.draw()
    undrawn = set()
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            low, high = sorted(axis.get_view_interval())
            span = (high - low) * 1e-9
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                if not low - span <= tick.get_loc() <= high + span:
                    undrawn.update({id(tick.label1), id(tick.label2)})
    return [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip() and id(t) not in undrawn]


def _every_figure(studies):
    return [(f"{name}:{key}", fig) for name, found in studies.items() for key, fig in found.items()]


def test_every_text_lies_inside_its_figure_and_every_figure_says_its_n(studies):
    for where, fig in _every_figure(studies):
        renderer = fig.canvas.get_renderer()
        box = fig.bbox
        for text in _texts(fig):
            extent = text.get_window_extent(renderer)
            inside = extent.x0 >= box.x0 - 1 and extent.x1 <= box.x1 + 1 and extent.y0 >= box.y0 - 1
            assert inside and extent.y1 <= box.y1 + 1, f"{where}: {text.get_text()!r} is cut off"
        said = " ".join(t.get_text() for t in _texts(fig))
        assert "n = " in said or "(n=" in said, f"{where} does not say its n"


def test_no_two_tick_labels_overlap_and_no_setting_is_cut_inside_a_word(studies):
    for where, fig in _every_figure(studies):
        renderer = fig.canvas.get_renderer()
        for ax in fig.axes:
            for ticks in (ax.get_xticklabels(), ax.get_yticklabels()):
                shown = [t for t in ticks if t.get_visible() and t.get_text().strip()]
                boxes = [t.get_window_extent(renderer) for t in shown]
                for i in range(len(boxes)):
                    for j in range(i + 1, len(boxes)):
                        assert not boxes[i].overlaps(boxes[j]), f"{where}: {shown[i].get_text()!r} overlaps"
    heatmap = studies["four"]["improvement"].axes[0]
    names = [t.get_text() for t in heatmap.get_xticklabels() + heatmap.get_yticklabels()]
    assert len(names) == 8
    for name in names:  # broken at spaces only: joined back with spaces, each is a variant's whole name
        assert name.replace("\n", " ").split(" (n=")[0] in SHORT, name


def test_an_all_zero_variant_has_an_axis_from_zero_and_no_label_under_the_mean_line(studies):
    for study, key in [(s, k) for s in ("four", "zero", "high") for k in ("success", "mean_score")]:
        fig = studies[study][key]
        fig.canvas.draw()  # its constrained layout done on this canvas, where the texts are measured
        renderer = fig.canvas.get_renderer()
        for ax in fig.axes:
            low, high = ax.get_ylim()
            assert low == 0 and high > 0, (key, low, high)
            assert ax.yaxis.get_offset_text().get_text() == "", key  # no "1e-17" above the axis
            if key == "success":
                assert (low, high) == (0, 100)
            (mean_line,) = [line for line in ax.get_lines() if line.get_linestyle() == "--"]
            y = ax.transData.transform((0, mean_line.get_ydata()[0]))[1]
            for text in _texts(fig):
                extent = text.get_window_extent(renderer)
                across = extent.x1 > ax.bbox.x0 and extent.x0 < ax.bbox.x1
                assert not (across and extent.y0 < y < extent.y1), (
                    f"{key}: {text.get_text()!r} struck through"
                )


def test_intervals_are_drawn_and_named_only_where_there_are_two_rounds(studies):
    def bands(fig) -> int:
        return sum(
            isinstance(c, PolyCollection) and len(c.get_paths()) > 0
            for ax in fig.axes
            for c in ax.collections
        )

    def titles(fig) -> str:
        return " ".join([fig.get_suptitle()] + [ax.get_title() for ax in fig.axes])

    for key in ("mean_curve", "step_curve", "profile", "aggregates"):
        single, several = studies["one"][key], studies["four"][key]
        assert "CI" not in titles(single) and "band" not in titles(single), key
        assert "95%" in titles(several), key
        if key != "aggregates":
            assert bands(single) == 0 and bands(several) > 0, key
    assert "one round: no interval" in titles(studies["one"]["aggregates"])
