"""bag plot and bag compare: PNG with the four histories, side-by-side metrics."""
import json

import matplotlib.image
import numpy as np
import pytest

from flutter_controller.cli.main import main
from flutter_sim.bag import plot as bag_plot
from flutter_sim.bag.compare import compare_bags
from flutter_sim.bag.loop import read_loop
from flutter_sim.errors import InputError
from test_bag_writers import decaying_history, write_rosbag2_like


@pytest.fixture(scope="module")
def open_and_closed(tmp_path_factory):
    root = tmp_path_factory.mktemp("plot")
    closed = decaying_history(n_steps=600, decay_per_s=10.0)
    opened = decaying_history(n_steps=600, decay_per_s=-2.0, scenario={"controller": "none"})
    write_rosbag2_like(str(root / "closed"), closed)
    write_rosbag2_like(str(root / "open"), opened)
    return str(root / "open"), str(root / "closed"), opened, closed


@pytest.fixture
def drawn(monkeypatch):
    """What the next saved figure drew, axis by axis: its lines' y data, labels and titles."""
    captured = {}
    savefig = bag_plot.plt.Figure.savefig

    def capture(figure, path, **kwargs):
        captured["lines"] = [[line.get_ydata() for line in axis.get_lines()] for axis in figure.axes]
        captured["ylabels"] = [axis.get_ylabel() for axis in figure.axes]
        captured["titles"] = [axis.get_title() for axis in figure.axes]
        return savefig(figure, path, **kwargs)

    monkeypatch.setattr(bag_plot.plt.Figure, "savefig", capture)
    return captured


def test_plot_draws_the_recorded_histories(open_and_closed, tmp_path, drawn):
    open_path, closed_path, opened, closed = open_and_closed
    out = str(tmp_path / "fig" / "overlay.png")
    series = [read_loop(open_path), read_loop(closed_path)]
    assert bag_plot.plot_histories(series, out, labels=["open", "closed"]) == out
    image = matplotlib.image.imread(out)
    assert image.ndim == 3 and image.shape[0] > 400
    assert len(drawn["lines"]) == 4 and all(len(lines) == 2 for lines in drawn["lines"])
    np.testing.assert_allclose(drawn["lines"][0][1], closed.plunge)
    np.testing.assert_allclose(drawn["lines"][1][0], np.degrees(opened.pitch))
    np.testing.assert_allclose(drawn["lines"][3][1], np.degrees(closed.flap_command))
    assert drawn["ylabels"][1] == r"$\alpha$ [deg]"


def test_plot_side_by_side_gives_each_run_its_own_column(open_and_closed, tmp_path, drawn):
    open_path, closed_path, opened, closed = open_and_closed
    series = [read_loop(open_path), read_loop(closed_path)]
    bag_plot.plot_histories(series, str(tmp_path / "sbs.png"), labels=["open", "closed"],
                            side_by_side=True)
    # Axes are row-major: (plunge open, plunge closed, pitch open, pitch closed, ...).
    assert len(drawn["lines"]) == 8 and all(len(lines) == 1 for lines in drawn["lines"])
    assert drawn["titles"][:2] == ["open", "closed"]
    np.testing.assert_allclose(drawn["lines"][2][0], np.degrees(opened.pitch))
    np.testing.assert_allclose(drawn["lines"][7][0], np.degrees(closed.flap_command))


def test_plot_of_a_run_leaving_the_linear_range_ends_there_and_marks_it(tmp_path, drawn):
    # 0.02 rad e^{4 t} sin(60 t): |alpha| passes 10 deg near t = 0.54 s of the 1 s record.
    history = decaying_history(n_steps=1000, decay_per_s=-4.0)
    write_rosbag2_like(str(tmp_path / "open"), history)
    run = read_loop(str(tmp_path / "open"))
    bag_plot.plot_histories([run], str(tmp_path / "open.png"))
    pitch_deg = np.degrees(history.pitch)
    first_outside = np.flatnonzero(np.abs(pitch_deg) > 10.0)[0]
    assert 0.4 < history.steps[first_outside] * 1e-3 < 0.6
    history_line, marker = drawn["lines"][1]
    np.testing.assert_allclose(history_line, pitch_deg[:first_outside + 1])
    assert np.all(np.isin(marker, [0.0, 1.0]))  # axvline: axes-fraction y from 0 to 1


def test_plot_rejects_non_png(open_and_closed, tmp_path):
    with pytest.raises(InputError, match="png"):
        bag_plot.plot_histories([read_loop(open_and_closed[0])], str(tmp_path / "x.pdf"))


def test_compare_table_and_plot(open_and_closed, tmp_path, capsys):
    open_path, closed_path, _, _ = open_and_closed
    result = compare_bags([open_path, closed_path], plot_path=str(tmp_path / "cmp.png"))
    assert [m["bag"] for m in result["bags"]] == ["open", "closed"]
    assert [m["diverging"] for m in result["bags"]] == [True, False]
    assert result["bags"][0]["growth_rate_per_s"] == pytest.approx(2.0, rel=2e-2)
    assert result["bags"][1]["growth_rate_per_s"] == pytest.approx(-10.0, rel=2e-2)
    header, *rows = result["table"].splitlines()
    assert header.split() == ["open", "closed"]
    assert any(r.startswith("diverging") and r.split()[1:] == ["True", "False"] for r in rows)
    assert main(["bag", "compare", "--json", open_path, closed_path]) == 0
    parsed = json.loads(capsys.readouterr().out)
    assert [m["scenario"] for m in parsed["bags"]][0] == {"controller": "none"}


def test_bag_metrics_psd_plot_draws_the_welch_psd_of_each_signal(open_and_closed, tmp_path, drawn, capsys):
    from flutter_sim.metrics import response_psd

    open_path, closed_path, _, _ = open_and_closed
    png = tmp_path / "psd.png"
    assert main(["bag", "metrics", open_path, closed_path, "--psd", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "rms alpha [deg]" in capsys.readouterr().out
    series = read_loop(closed_path)
    _, psd = response_psd(series.time_s, {"pitch": np.degrees(series.pitch)})
    np.testing.assert_allclose(drawn["lines"][1][1], psd["pitch"][1:], rtol=1e-12)  # closed run, pitch panel
