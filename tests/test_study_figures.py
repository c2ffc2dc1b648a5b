"""The studies' figures as a paper takes them (el_analysis.study_figures): PNG at 300 dpi with
PDF and SVG beside it, tick labels on every log panel, and netsweep as heatmaps."""
from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pytest
from PIL import Image

from el_analysis.study_figures import gain_study_figure, netsweep_figure, readable_log


def _labels(axis):
    lo, hi = sorted(axis.get_view_interval())
    return [t.get_text() for t, loc in zip(axis.get_ticklabels(), axis.get_ticklocs())
            if t.get_text() and lo <= loc <= hi]


@pytest.mark.parametrize("low, high", [(0.02, 0.05), (0.02, 0.5), (1e-4, 1.0)], ids=["x2.5", "x25", "x1e4"])
def test_every_log_panel_has_tick_labels_whatever_its_span(low, high):
    fig, ax = plt.subplots()
    ax.loglog([1.0, 3.0], [low, high], "o-")
    plain = (fig.canvas.draw(), len(_labels(ax.yaxis)))[1]
    readable_log(ax)
    fig.canvas.draw()
    assert len(_labels(ax.yaxis)) >= 2 and len(_labels(ax.xaxis)) >= 2
    if (low, high) == (0.02, 0.05):
        assert plain < 2   # what the figures had before: no label on a narrow log axis
    plt.close(fig)


def _gain_rows():
    return [SimpleNamespace(gain=g, value=v, claims={1: v > 10, 2: True, 3: True}, boundary=12.0,
                            tail_err_q=0.02 + 0.001 * v, tail_err_rhat=0.01, outage_ball=0.3)
            for g in ("beta", "eta") for v in (5.0, 10.0, 20.0, 40.0)]


def test_a_study_figure_is_png_at_300_dpi_with_pdf_and_svg(tmp_path):
    gain_study_figure(_gain_rows(), tmp_path / "gains_study.png", "paper")
    assert {p.name for p in tmp_path.iterdir()} == {"gains_study.png", "gains_study.pdf", "gains_study.svg"}
    assert [round(x) for x in Image.open(tmp_path / "gains_study.png").info["dpi"]] == [300, 300]
    assert (tmp_path / "gains_study.pdf").read_bytes()[:5] == b"%PDF-"
    assert "<svg" in (tmp_path / "gains_study.svg").read_text()


def test_netsweep_draws_heatmaps_with_the_claims_per_cell(tmp_path):
    base = {"delay_ms": 0.0, "loss_percent": 0.0, "tail_rms_err_q": 0.01, "outage_max_err_q": 0.2,
            "claims_held": 3, "claims_checked": 3}
    cells = [{"delay_ms": d, "loss_percent": x, "compensated": c, "tail_rms_err_q": 0.01 * (1 + d + x),
              "outage_max_err_q": 0.2 + d / 10, "claims_held": 3 if d < 5 else 1, "claims_checked": 3}
             for d in (0.0, 2.0, 5.0) for x in (0.0, 5.0) for c in (False, True)]
    netsweep_figure([base, *cells], tmp_path / "netsweep.png", "paper_200hz")
    svg = (tmp_path / "netsweep.svg").read_text()
    # 2 settings x 2 losses x (2 | 1) delays, and the baseline's 3/3 in the title
    assert svg.count("3/3") == 8 + 1 and svg.count("1/3") == 4
